"""Running ``warpcage`` commands in the test process, and reading the one error line they print."""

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


def error_line(err: str) -> str:
    """The single error line of ``err``, after checking that there is exactly one and no traceback.

    argparse prints its usage before the error; the pipeline's errors are the only line printed
    under ``-q``.
    """
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert lines, "nothing printed on stderr"
    errors = [line for line in lines if "error:" in line]
    assert len(errors) == 1, err
    assert lines[-1] == errors[0], err
    if lines[-1].startswith(("warpcage generate: error:", "warpcage render: error:")):  # argparse: usage, error
        assert lines[0].startswith("usage:") and all(line.startswith(" ") for line in lines[1:-1]), err
    else:
        assert lines[-1].startswith("warpcage: error: ") and len(lines) == 1, err
    return lines[-1]
