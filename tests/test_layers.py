"""The import rules of docs/architecture.md, read from the sources (no module is imported)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _module_name(path: Path) -> str:
    """``warpcage.x.y`` of a file of ``warpcage/`` or ``kernels/`` (installed as ``warpcage.kernels``)."""
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[0] == "kernels":
        parts = ["warpcage", *parts]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> tuple[set[str], set[str], set[str]]:
    """The ``warpcage`` modules a file imports at module level and inside functions, and the
    top-level names of every other package it imports."""
    name = _module_name(path)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    tree = ast.parse(path.read_text())
    top, inner, external = set(), set(), set()
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.ImportFrom) and node.level:
            base = ".".join(package[: len(package) - node.level + 1])
            module = f"{base}.{node.module}" if node.module else base
            targets = [module] if node.module else [f"{module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            targets = [node.module]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        for target in targets:
            if target.split(".")[0] == "warpcage":
                (top if node in tree.body else inner).add(target)
            else:
                external.add(target.split(".")[0])
    return top, inner, external


FILES = sorted([*ROOT.glob("warpcage/**/*.py"), *ROOT.glob("kernels/*.py")])
GRAPH = {_module_name(p): _imports(p) for p in FILES}


def _known(targets: set[str]) -> set[str]:
    """Imported names reduced to modules of the package (``warpcage.mesh.InputError`` -> ``warpcage.mesh``)."""
    out = set()
    for target in targets:
        while target not in GRAPH and "." in target:
            target = target.rsplit(".", 1)[0]
        out.add(target)
    return out


def _uses(name: str, inner: bool = True) -> set[str]:
    top, lazy, _ = GRAPH[name]
    return _known(top | lazy if inner else top) - {name}


def test_the_sources_are_found():
    assert {"warpcage", "warpcage.pipeline", "warpcage.kernels.intersect", "warpcage.render.raster"} <= set(GRAPH)


def test_no_import_cycles():
    def visit(name, path):
        if name in path:
            pytest.fail("import cycle: " + " -> ".join(path[path.index(name):] + [name]))
        for used in _uses(name):
            if used != "warpcage" and used in GRAPH:  # the facade's __version__ is no cycle
                visit(used, path + [name])

    for name in GRAPH:
        visit(name, [])


def test_kernels_import_only_kernels():
    for name in GRAPH:
        if name.startswith("warpcage.kernels"):
            assert all(u.startswith("warpcage.kernels") for u in _uses(name)), (name, _uses(name))


@pytest.mark.parametrize("name", ["geometry", "topology", "transfers", "launch", "locks"])
def test_bottom_modules_import_no_other_module(name):
    assert _uses(f"warpcage.{name}") == set()


def test_the_audit_imports_only_the_locks():
    assert _uses("warpcage.audit") == {"warpcage.locks"}


# calls into dependencies that are not thread-safe, and the lock of warpcage.locks each must be under
UNSAFE_CALLS = {"MeshSet": "PYMESHLAB", "simplify": "FAST_SIMPLIFICATION"}


def _unlocked_calls(tree: ast.AST) -> list[tuple[str, int]]:
    """``(name, line)`` of each call of :data:`UNSAFE_CALLS` not inside ``with LOCK:`` of its lock."""
    found = []

    def visit(node, held: frozenset):
        if isinstance(node, ast.With):
            held = held | {item.context_expr.id for item in node.items if isinstance(item.context_expr, ast.Name)}
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in UNSAFE_CALLS:
            if UNSAFE_CALLS[node.func.attr] not in held:
                found.append((node.func.attr, node.lineno))
        for child in ast.iter_child_nodes(node):
            visit(child, held)

    visit(tree, frozenset())
    return found


def test_every_call_into_pymeshlab_and_fast_simplification_holds_its_lock():
    """``warpcage.locks``: two threads inside pymeshlab's filters crash the process. A MeshSet made
    outside ``with PYMESHLAB:`` (and a collapse outside ``with FAST_SIMPLIFICATION:``) fails here."""
    calls = {p.name: _unlocked_calls(ast.parse(p.read_text())) for p in FILES}
    assert not {name: found for name, found in calls.items() if found}
    assert _unlocked_calls(ast.parse("import pymeshlab\npymeshlab.MeshSet()")) == [("MeshSet", 2)]


def test_only_tools_import_the_pipeline():
    importers = {name for name in GRAPH if "warpcage.pipeline" in _uses(name)} - {"warpcage"}
    assert importers <= {"warpcage.batch", "warpcage.cli"}, importers


def test_audit_and_verify_share_no_code():
    assert "warpcage.verify" not in _uses("warpcage.audit")
    assert "warpcage.audit" not in _uses("warpcage.verify")


def test_render_needs_no_warp_and_only_cli_imports_it():
    for name in GRAPH:
        if name.startswith("warpcage.render"):
            allowed = {"warpcage.mesh", "warpcage.geometry", "warpcage.render.png", "warpcage.render.raster"}
            assert _uses(name) <= allowed, name
            assert "warp" not in GRAPH[name][2], name
        elif name != "warpcage.cli":
            assert not any(u.startswith("warpcage.render") for u in _uses(name)), name


def test_the_command_line_and_the_facade_import_little_at_module_level():
    assert _uses("warpcage.cli", inner=False) <= {"warpcage", "warpcage.data"}
    assert _uses("warpcage", inner=False) == set()


def _calls_without_cwd(tree: ast.AST) -> list[int]:
    """Lines of the ``subprocess.<name>(...)`` calls that pass no ``cwd=``."""
    return [node.lineno for node in ast.walk(tree)
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
            and isinstance(node.func.value, ast.Name) and node.func.value.id == "subprocess"
            and not any(keyword.arg == "cwd" for keyword in node.keywords)]


def test_every_process_a_test_starts_runs_outside_the_checkout():
    """``python -m warpcage.cli`` (or ``-c``) puts its working directory first on sys.path; started in
    the checkout, its ``warpcage/`` (without ``kernels/``, installed as ``warpcage.kernels``) shadows
    the install, and only a non-editable install (CI's) fails on it."""
    calls = {p.name: _calls_without_cwd(ast.parse(p.read_text())) for p in sorted((ROOT / "tests").glob("*.py"))}
    assert not {name: lines for name, lines in calls.items() if lines}
    assert _calls_without_cwd(ast.parse("import subprocess\nsubprocess.run(['python', '-m', 'x'])")) == [2]


def _test_modules_imported(tree: ast.AST, test_modules: set[str]) -> list[str]:
    """The test modules (``test_*``) a file imports, anywhere in it."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        found += [name for name in names if name.split(".")[0] in test_modules]
    return sorted(found)


def test_no_test_module_imports_another():
    """Shared helpers live in the helper modules of ``tests/`` (``synthetic``, ``commands``,
    ``snapshots``, ``fuzz_cases``, ``conftest``), so that no test module runs another's imports
    and collection order cannot matter."""
    paths = sorted((ROOT / "tests").glob("*.py"))
    test_modules = {p.stem for p in paths if p.stem.startswith("test_")}
    imports = {p.name: _test_modules_imported(ast.parse(p.read_text()), test_modules) for p in paths}
    assert not {name: found for name, found in imports.items() if found}
    assert _test_modules_imported(ast.parse("def f():\n    from test_cli import x\nimport test_a.b"),
                                  {"test_cli", "test_a"}) == ["test_a.b", "test_cli"]
