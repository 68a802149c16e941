"""Gathering the models of a batch: files, folders, glob patterns and text files listing paths.

Each argument is one of
- a mesh file: taken whatever its extension;
- a folder: every file with a mesh extension (``MESH_EXTENSIONS``) below it, recursively, except the
  cages of earlier batches (a mesh file beside a ``NAME.report.json`` naming it as its output);
- a glob pattern (``models/*.ply``, ``scans/**/*.obj``), for when the shell did not expand it;
- a text file (``.txt``): one path per line, relative to the list's folder; blank lines and lines
  starting with ``#`` are skipped. A listed path that does not exist is kept, so that the batch
  records it as a failed model instead of refusing to start.
"""

from __future__ import annotations

import glob
import json
import os
from collections import Counter

from .mesh import InputError

MESH_EXTENSIONS = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf", ".usd", ".usda", ".usdc")
LIST_EXTENSION = ".txt"
REPORT_SUFFIX = ".report.json"  # beside each cage of a batch (batch.plan_jobs)


def gather_inputs(arguments: list[str], exclude: str | None = None) -> list[str]:
    """Absolute paths of the models named by ``arguments``, in order, each once.

    Parameters
    ----------
    arguments : list of str
        Files, folders, glob patterns or ``.txt`` lists of paths (see the module's docstring).
    exclude : str, optional
        A folder whose files are never taken (the batch's output folder).

    Raises
    ------
    InputError
        An argument that names nothing: a missing path, a pattern matching no file, a folder with
        no mesh file.
    """
    paths: list[str] = []
    for argument in arguments:
        found = _expand(argument)
        if exclude is not None:
            found = [p for p in found if not _inside(p, exclude)]
        if not found:
            raise InputError(f"no mesh file found for '{argument}'")
        paths.extend(found)
    seen: set[str] = set()
    unique = []
    for path in paths:
        key = os.path.realpath(path)
        if key not in seen:
            seen.add(key)
            unique.append(path)
    return unique


def output_names(paths: list[str]) -> list[str]:
    """One distinct file-name stem per input: its own stem, or, where stems collide, the stem
    prefixed by as few parent folders as tell the colliding ones apart (``a_x``, ``b_x``); files of
    one folder that differ only by extension get it appended (``x_ply``, ``x_obj``). Any name still
    taken twice gets its position in the list appended."""
    names = [os.path.splitext(os.path.basename(p))[0] for p in paths]
    groups: dict[str, list[int]] = {}
    for i, name in enumerate(names):
        groups.setdefault(name, []).append(i)
    depth_limit = max(len(os.path.abspath(p).split(os.sep)) for p in paths)
    for name, members in groups.items():
        if len(members) == 1:
            continue
        for depth in range(1, depth_limit):
            candidates = [_with_parents(paths[i], depth) for i in members]
            if len(set(candidates)) == len(candidates):
                break
        else:
            candidates = [f"{name}_{os.path.splitext(paths[i])[1][1:]}" for i in members]
        for i, candidate in zip(members, candidates):
            names[i] = candidate
    counts = Counter(names)
    return [f"{n}_{i}" if counts[n] > 1 else n for i, n in enumerate(names)]


def _expand(argument: str) -> list[str]:
    if os.path.isdir(argument):
        return _mesh_files(argument)
    if os.path.isfile(argument):
        if argument.lower().endswith(LIST_EXTENSION):
            return _listed(argument)
        return [os.path.abspath(argument)]
    if glob.has_magic(argument):
        found = []
        for match in sorted(glob.glob(argument, recursive=True)):
            found.extend(_mesh_files(match) if os.path.isdir(match) else [os.path.abspath(match)])
        return found
    raise InputError(f"input not found: {argument}")


def _mesh_files(folder: str) -> list[str]:
    found = []
    for root, dirs, files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        found.extend(os.path.join(root, f) for f in sorted(files)
                     if os.path.splitext(f)[1].lower() in MESH_EXTENSIONS and not f.startswith("."))
    return [os.path.abspath(p) for p in found if not is_warpcage_output(p)]


def is_warpcage_output(path: str) -> bool:
    """Whether ``path`` is a cage an earlier batch wrote: the report beside it names it as its output."""
    report = os.path.splitext(path)[0] + REPORT_SUFFIX
    if not os.path.isfile(report):
        return False
    try:
        with open(report, encoding="utf-8") as handle:
            output = json.load(handle).get("output")
    except (OSError, ValueError, AttributeError):
        return False
    return isinstance(output, str) and os.path.basename(output) == os.path.basename(path)  # moved folders too


def _listed(list_file: str) -> list[str]:
    base = os.path.dirname(os.path.abspath(list_file))
    with open(list_file, encoding="utf-8") as handle:
        lines = [line.strip() for line in handle]
    found = []
    for line in lines:
        if line and not line.startswith("#"):
            path = os.path.abspath(os.path.join(base, line))
            found.extend(_mesh_files(path) if os.path.isdir(path) else [path])
    return found


def _inside(path: str, folder: str) -> bool:
    folder = os.path.realpath(folder)
    return os.path.commonpath([os.path.realpath(path), folder]) == folder


def _with_parents(path: str, depth: int) -> str:
    parts = os.path.abspath(path).split(os.sep)[:-1][-depth:]
    return "_".join([p for p in parts if p] + [os.path.splitext(os.path.basename(path))[0]])
