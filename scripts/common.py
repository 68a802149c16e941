"""What the scripts share: the models folder, its manifest, loading a model, and the machine.

The models folder is ``$WARPCAGE_MODELS``, else ``../shared/models`` from the repository root. It
holds PLY files and ``manifest.json``, a list with one entry per model (``name``, ``file``,
``faces``, ``vertices``, its source and licence, ...).

A script imports this module after putting its own folder on ``sys.path`` (which Python does not
do under ``PYTHONSAFEPATH``)::

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from common import load_model, machine_info, models_folder  # noqa: E402

Nothing here imports Warp: a script that only reads files or measures the machine stays light.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
#: Packages whose versions :func:`machine_info` records.
PACKAGES = ("warpcage", "warp-lang", "numpy", "trimesh", "pymeshlab", "nested-cages", "gpytoolbox", "matplotlib")


def models_folder() -> Path:
    """The models folder: ``$WARPCAGE_MODELS``, else ``../shared/models`` from the repository root."""
    return Path(os.environ.get("WARPCAGE_MODELS", REPO_ROOT.parent / "shared" / "models")).expanduser().resolve()


def manifest(folder: Path | None = None) -> list[dict]:
    """The entries of ``manifest.json`` in the models folder (``folder``, default :func:`models_folder`)."""
    return json.loads(((folder or models_folder()) / "manifest.json").read_text())


def subdivide(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One midpoint subdivision: every face into four; the surface is unchanged.

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array

    Returns
    -------
    V : (n + e, 3) float array
        The vertices, then one at the middle of each of the ``e`` edges.
    F : (4m, 3) int array
    """
    edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    m = inverse.reshape(3, -1).T + len(V)
    V = np.concatenate([V, V[unique].mean(axis=1)])
    a, b, c = F.T
    ab, bc, ca = m.T
    F = np.concatenate([np.stack(t, 1) for t in ((a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca))])
    return V, F


def load_model(name: str, folder: Path | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A model of the models folder by name, cleaned as ``generate_cage`` cleans its input.

    Parameters
    ----------
    name : str
        ``NAME`` for ``NAME.ply``; ``NAME_x4`` and ``NAME_x16`` for it subdivided once and twice
        (:func:`subdivide`; igea: 1.07M and 4.3M faces), made in memory.
    folder : Path, optional
        Default :func:`models_folder`.

    Returns
    -------
    V : (n, 3) float64 array
    F : (m, 3) int64 array
    """
    from warpcage.mesh import clean_mesh, load_mesh

    base, _, level = name.partition("_x")
    V, F, _ = clean_mesh(*load_mesh((folder or models_folder()) / f"{base}.ply"))
    for _ in range({"": 0, "4": 1, "16": 2}[level]):
        V, F = subdivide(V, F)
    return V, F


def machine_info(env: dict | None = None) -> dict:
    """CPU, cores, memory, OS, Python, package versions, GPUs and the repository's commit.

    Parameters
    ----------
    env : dict, optional
        What a probe of the worker interpreter found (``warp``: its version, ``cuda``: a list of
        ``{"name", "alias", "total_memory"}``); without it, Warp's version is the installed
        package's and no GPU is listed.
    """
    from importlib import metadata

    env = env or {}
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    ram = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                ram = round(int(line.split()[1]) / 1024**2, 1)
    except OSError:
        pass
    os_name = platform.platform()
    try:
        release = dict(
            line.split("=", 1) for line in Path("/etc/os-release").read_text().splitlines() if "=" in line
        )
        os_name = f"{release.get('PRETTY_NAME', '').strip(chr(34))} ({platform.platform()})"
    except OSError:
        pass
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None

    status = git_output("status", "--porcelain", "--untracked-files=no")
    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "cpu": cpu,
        "logical_cores": os.cpu_count(),
        "usable_cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "ram_gib": ram,
        "os": os_name,
        "python": platform.python_version(),
        "python_executable": sys.executable,
        "warp": env.get("warp", versions["warp-lang"]),
        "gpus": env.get("cuda", []),
        "packages": versions,
        # a copied tree without .git names its commit in WARPCAGE_GIT_COMMIT
        "git_commit": git_output("rev-parse", "HEAD") or os.environ.get("WARPCAGE_GIT_COMMIT"),
        "git_dirty": bool(status) if status is not None else None,
        "git_modified": [line[3:] for line in status.splitlines()] if status else [],
    }


def git_output(*args: str) -> str | None:
    """Output of a read-only git command in the repository, or None when it fails."""
    try:
        done = subprocess.run(["git", "-C", str(REPO_ROOT), *args], capture_output=True, text=True, timeout=30)
        return done.stdout.rstrip() if done.returncode == 0 else None
    except (OSError, subprocess.TimeoutExpired):
        return None
