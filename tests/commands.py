"""Running ``warpcage`` commands in the test process."""

from __future__ import annotations

from warpcage import cli


def run_command(capsys, *argv: str) -> tuple[int, str, str]:
    """Run ``warpcage ARGV`` in this process.

    Returns
    -------
    code : int
        The exit code, from the return value or from argparse's ``SystemExit``.
    out, err : str
        What was printed on stdout and stderr.
    """
    capsys.readouterr()
    try:
        code = cli.main(list(argv))
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err
