"""The README's commands: every ``warpcage ...`` command it shows parses with the command line's
own parser (an option renamed or dropped fails here), and the quick start's main job runs and
writes a cage the independent audit passes."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from warpcage.cli import build_parser

README = Path(__file__).resolve().parents[1] / "README.md"


def _commands() -> list[str]:
    """``warpcage`` commands in the README: inline code and lines of fenced blocks, without the
    synopses (``[OPTION]``, ``a|b``) and without what follows a shell operator."""
    text = README.read_text()
    prose, blocks, block = [], [], None
    for line in text.splitlines():
        if line.startswith("```"):
            block = [] if block is None else blocks.append(block)  # opening fence, or closing (then None)
        elif block is not None:
            block.append(line)
        else:
            prose.append(line)
    lines = [" ".join(s.split()) for s in re.findall(r"`([^`]+)`", "\n".join(prose))]
    lines += [line.split(" #")[0] for line in "\n".join(sum(blocks, [])).replace("\\\n", " ").splitlines()]
    spans = []
    for line in lines:
        for part in re.split(r"&&|\|\||;", line):
            part = part.strip().removeprefix("$ ")
            if part.startswith("warpcage ") and (len(part.split()) > 2 or part.split()[1].startswith("-")):
                spans.append(part)  # a command, not the name of one
    return sorted({s for s in spans if not re.search(r"[\[\]|<>…]|\.\.\.", s)})


COMMANDS = _commands()


def test_the_readme_shows_commands():
    assert any(c.startswith("warpcage generate") for c in COMMANDS)
    assert len(COMMANDS) >= 5


@pytest.mark.parametrize("command", COMMANDS)
def test_every_readme_command_parses(command):
    args = shlex.split(command)[1:]
    try:
        build_parser().parse_args(args)
    except SystemExit as exc:
        assert exc.code == 0 and args in (["--version"], ["--help"]), f"README command does not parse: {command}"


def test_the_quick_start_writes_a_cage(tmp_path):
    """``warpcage generate -o spot_cage.obj``, as the quick start runs it (after ``pip install .``)."""
    pytest.importorskip("pymeshlab")
    block = re.search(r"## Quick start.*?```bash\n(.*?)```", README.read_text(), re.S).group(1)
    command = block.split("&&")[-1].split()
    assert command[:2] == ["warpcage", "generate"]
    done = subprocess.run([sys.executable, "-m", "warpcage.cli", *command[1:]], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    import warpcage
    from warpcage.audit import audit_cage
    from warpcage.data import bundled_model

    cage_V, cage_F = warpcage.load_mesh(tmp_path / command[command.index("-o") + 1])
    assert audit_cage(cage_V, cage_F, *warpcage.load_mesh(bundled_model()))["valid"]
