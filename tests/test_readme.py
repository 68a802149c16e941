"""The commands of the README and of the documentation pages (``docs/*.md``): every ``warpcage ...``
command they show parses with the command line's own parser (an option renamed or dropped fails
here); the quick start's main job runs and writes a cage the independent audit passes; the README's
Python example runs as pasted; ``.ci/run`` runs the README's test command as written."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from warpcage.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]  # the benchmark records below docs/ are not pages


def _commands(page: Path) -> list[str]:
    """``warpcage`` commands in a page: inline code and lines of fenced blocks, without the
    synopses (``[OPTION]``, ``a|b``) and without what follows a shell operator."""
    text = page.read_text()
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
            words = part.split()
            if (part.startswith("warpcage ") and re.fullmatch(r"-{0,2}[a-z][a-z-]*", words[1])
                    and (len(words) > 2 or words[1].startswith("-"))):
                spans.append(part)  # a command: not the name of one, a placeholder or a message it prints
    return sorted({s for s in spans if not re.search(r"[\[\]|<>…]|\.\.\.", s)})


COMMANDS = sorted({(page.relative_to(ROOT).as_posix(), c) for page in PAGES for c in _commands(page)})


def test_the_pages_show_commands():
    readme = [c for page, c in COMMANDS if page == "README.md"]
    assert any(c.startswith("warpcage generate") for c in readme) and len(readme) >= 3
    assert len({page for page, _ in COMMANDS}) >= 6  # the command line's page, batch, nested, USD, ...
    assert len(COMMANDS) >= 15


@pytest.mark.parametrize("page, command", COMMANDS, ids=[f"{p}: {c}" for p, c in COMMANDS])
def test_every_command_of_the_pages_parses(page, command):
    args = shlex.split(command)[1:]
    try:
        build_parser().parse_args(args)
    except SystemExit as exc:
        assert exc.code == 0 and args in (["--version"], ["--help"]), f"{page}: command does not parse: {command}"


def test_ci_runs_the_readme_test_command_as_written():
    block = re.search(r"The test suite:\s*```bash\n(.*?)```", README.read_text(), re.S).group(1).strip()
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert block in ci, f"the README's test command {block!r} is not a line of .ci/run"
    assert "mkdocs build --strict --site-dir site" in ci  # the documentation site, warnings as errors


def test_the_readme_python_example_runs(tmp_path, monkeypatch):
    """The README's Python example, as pasted: it names no device, so it runs on a CPU-only machine too."""
    pytest.importorskip("pymeshlab")
    code = re.search(r"## From Python\s*```python\n(.*?)```", README.read_text(), re.S).group(1)
    assert "device=" not in code
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102
    assert namespace["result"].valid and (tmp_path / "cage.obj").exists()
    assert namespace["moved_V"].shape == namespace["V"].shape


def test_the_quick_start_writes_a_cage(tmp_path):
    """``warpcage generate -o out/spot_cage.obj``, as the quick start runs it (after ``pip install .``): the
    folder is made, nothing lands in the checkout's root."""
    pytest.importorskip("pymeshlab")
    block = re.search(r"## Quick start.*?```bash\n(.*?)```", README.read_text(), re.S).group(1)
    command = block.split("&&")[-1].split()
    assert command[:2] == ["warpcage", "generate"]
    output = command[command.index("-o") + 1]
    assert "/" in output and output.split("/")[0] == "out"  # git-ignored (/out/), not the checkout's root
    done = subprocess.run([sys.executable, "-m", "warpcage.cli", *command[1:]], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    import warpcage
    from warpcage.audit import audit_cage
    from warpcage.data import bundled_model

    cage_V, cage_F = warpcage.load_mesh(tmp_path / command[command.index("-o") + 1])
    assert audit_cage(cage_V, cage_F, *warpcage.load_mesh(bundled_model()))["valid"]


def test_the_deformation_example_runs(tmp_path, monkeypatch):
    """The first example of docs/deformation.md, as pasted."""
    pytest.importorskip("pymeshlab")
    page = (ROOT / "docs" / "deformation.md").read_text()
    code = re.search(r"<!-- deformation example -->\s*```python\n(.*?)```", page, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, "docs/deformation.md", "exec"), namespace)  # noqa: S102
    assert namespace["moved_V"].shape == namespace["V"].shape and (tmp_path / "model.npz").exists()
    assert isinstance(namespace["check"].ok, bool)


def test_the_readmes_links_lead_somewhere():
    """Every relative link and picture of the README names a file or folder of the checkout (the
    documentation pages' own links are checked by ``mkdocs build --strict``)."""
    text = README.read_text()
    targets = [t.split("#")[0] for t in re.findall(r"\]\(([^)\s]+)\)", text) if "://" not in t]
    assert len(targets) >= 10
    missing = [t for t in targets if t and not (ROOT / t).exists()]
    assert not missing, missing
