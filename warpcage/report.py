"""The report: the single record of what a run did, and its JSON form."""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from datetime import datetime, timezone
from itertools import groupby

import numpy as np

# of the JSON form: raised when a field is removed or changes meaning (2: no "fallback"; 3: the plan's
# measurements in "plan", no longer in "input")
SCHEMA_VERSION = 3


def _package_version() -> str:
    from . import __version__  # at call time: the package is imported by then

    return __version__


def _now() -> str:
    """The current time, ISO 8601 in UTC, to the second."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


#: How to read the report's numbers; written into every report as its ``units`` field.
UNITS = {
    "lengths": "initial_cage.mean_offset, tighten.median_clearance and every distances.*_max/_mean are "
               "fractions of the model's bounding-box diagonal (input.bbox_diagonal, in model units)",
    "distances": "one-sided, measured at vertices: model_to_cage_* from each model vertex to the nearest "
                 "point of the cage, cage_to_model_* from each cage vertex to the nearest point of the model",
    "cage_volume_ratio": "cage volume / model volume (null when the model has no positive volume)",
    "seconds": "wall-clock seconds per stage",
    "memory": "peak_host_mb: the process's peak resident memory up to the report (MB, where the system tells "
              "it); peak_device_mb: the peak of Warp's CUDA memory pool in this process (MB, CUDA only)",
}


@dataclass(repr=False)
class Report:
    """What a run did. Lengths are fractions of the model's bounding-box diagonal (see :data:`UNITS`).

    ``to_dict()`` gives plain JSON types, ``to_json()`` the JSON text, ``summary()`` a few lines
    for a terminal.
    """

    valid: bool = False
    status: str = ""  # "valid", or which stage gave up and why
    strategy: str = ""  # the start that made the returned cage: "paper", "envelope", "hull" or "given"
    attempts: list = field(default_factory=list)  # each strategy tried, with its verdict
    options: dict = field(default_factory=dict)
    input: dict = field(default_factory=dict)  # counts of the model and its clean-up
    plan: dict = field(default_factory=dict)  # the starts to try in order, why, and what was measured for it
    initial_cage: dict = field(default_factory=dict)  # vertices, faces, target, source
    final_cage: dict = field(default_factory=dict)
    resolve: dict = field(default_factory=dict)  # iterations, splits, moves, stop reason
    tighten: dict = field(default_factory=dict)  # outlying vertices pulled in after step 3
    checks: dict = field(default_factory=dict)  # count of each problem found by verification
    quality: dict = field(default_factory=dict)  # triangle quality of the cage (smallest angle, ...)
    distances: dict = field(default_factory=dict)
    remaining: dict = field(default_factory=dict)  # where the problems are, if any
    symmetry: dict = field(default_factory=dict)  # the plane, the model's and the cage's mirror errors (symmetry=)
    seconds: dict = field(default_factory=dict)  # per stage
    memory: dict = field(default_factory=dict)  # peak host and device memory of the process, MB
    device: str = ""
    warp_version: str = ""
    output: str = ""  # where the CLI wrote the cage, if it did
    units: dict = field(default_factory=lambda: dict(UNITS))
    request: dict = field(default_factory=dict)  # the options as given to `warpcage batch`, before defaults
    warpcage_version: str = field(default_factory=_package_version)
    created: str = field(default_factory=_now)
    schema_version: int = SCHEMA_VERSION

    def record_input(self, path: str | os.PathLike) -> None:
        """Note the input file: its absolute path and SHA-256 go into ``input``."""
        self.input["path"] = os.path.abspath(path)
        self.input["sha256"] = file_sha256(path)

    def to_dict(self) -> dict:
        """A copy in plain JSON types: dicts, lists, str, int, float, bool and None.

        Numpy scalars and arrays become numbers and lists; NaN and infinities become None.
        """
        return plain(dict(self.__dict__))

    as_dict = to_dict

    def to_json(self, indent: int | None = 2) -> str:
        """The report as strict JSON text (no NaN), as ``--report`` writes it."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def brief(self) -> str:
        """One line: verdict, strategy, cage size, time and device."""
        status = self.status if len(self.status) <= 100 else self.status[:97] + "..."
        verdict = f"valid={self.valid}" + ("" if self.valid else f", status={status!r}")
        return (f"{verdict}, strategy={self.strategy!r}, vertices={self.final_cage.get('vertices')}, "
                f"faces={self.final_cage.get('faces')}, seconds={self.seconds.get('total')}, device={self.device!r}")

    def __repr__(self) -> str:
        return f"Report({self.brief()})"

    def write(self, path: str | os.PathLike) -> None:
        """Write the JSON atomically."""
        from .mesh import atomic_write

        atomic_write(path, lambda: (self.to_json() + "\n").encode("utf-8"))

    def summary(self) -> str:
        """A few lines for the terminal."""
        fc = self.final_cage
        lines = [
            f"{'valid cage' if self.valid else 'NO VALID CAGE'}: {fc.get('vertices', 0)} vertices, "
            f"{fc.get('faces', 0)} faces (asked {self.initial_cage.get('target', '-')}, initial "
            f"{self.initial_cage.get('vertices', 0)} vertices / {self.initial_cage.get('faces', 0)} faces)",
        ]
        r = self.resolve
        if r:
            lines.append(
                f"step 3: {r.get('iterations', 0)} iterations, {r.get('edge_splits', 0)} edge splits, "
                f"{r.get('face_splits', 0)} face splits, {r.get('vertex_moves', 0)} vertex moves"
            )
        if self.tighten.get("moved"):
            t = self.tighten
            lines.append(f"tightened: {t['moved']} of {t['outliers']} outlying vertices pulled in")
        hug = self.tighten.get("hug")
        if hug:
            lines.append(f"step 5: shrunk onto the model, {hug['moved']} vertex moves, {hug['splits']} face splits"
                         + (" (taken back: the shrunk cage failed its checks)" if hug.get("taken_back") else ""))
        if self.distances and self.distances.get("model_to_cage_max") is not None:
            d = self.distances
            lines.append(
                f"distance model->cage max {d['model_to_cage_max']:.4f}, mean {d['model_to_cage_mean']:.4f}, "
                f"least {d['min_clearance']:.4f} (of bbox diagonal)"
            )
            asked = (hug or {}).get("clearance")
            if asked is not None and d["min_clearance"] < asked * (1 - 1e-9):
                lines.append(f"clearance not reached: {d['min_clearance']:.4f} of the {asked:.4f} asked "
                             "(where steps 2-3 came nearer, pushing the cage out is checked and can stop short)")
        if self.plan.get("starts"):
            lines.append(f"plan: {_runs(self.plan['starts'])} ({self.plan['reason']})")
        if self.strategy:
            earlier = [f"{a['strategy']}: {', '.join(a['problems']) or a['stopped']}" for a in self.attempts
                       if a["strategy"] != self.strategy]
            lines.append(f"start: {self.strategy}" + (f" (tried before: {'; '.join(earlier)})" if earlier else ""))
        if self.symmetry:
            lines.append(symmetry_line(self.symmetry))
        if self.quality:
            q = self.quality
            lines.append(f"triangles: smallest angle {q['min_angle']:.1f} deg, "
                         f"largest edge ratio {q['max_edge_ratio']:.1f}")
        lines.append("time " + ", ".join(f"{k} {v:.2f}s" for k, v in self.seconds.items()) + f" on {self.device}")
        peaks = [f"{where} {self.memory[key]:.0f} MB" for key, where in (("peak_host_mb", "host"),
                 ("peak_device_mb", "device pool")) if self.memory.get(key) is not None]
        if peaks:
            lines.append("peak memory: " + ", ".join(peaks))
        if not self.valid:
            lines.append(f"failed: {self.status}")
        return "\n".join(lines)


def _runs(names: list[str]) -> str:
    """``paper, envelope x3, hull`` for ``["paper", "envelope", "envelope", "envelope", "hull"]``."""
    counted = [(name, len(list(run))) for name, run in groupby(names)]
    return ", ".join(name if count == 1 else f"{name} x{count}" for name, count in counted)


def symmetry_line(record: dict) -> str:
    """The summary's line for the report's ``symmetry`` section."""
    model = f"the model's mirror error {100 * record['model_error']:.3g}% of the diagonal"
    if record.get("symmetric"):
        cage = record["cage"]
        return (f"symmetric about {_plane_text(record['plane'])} (cage around the {record['around']}, mirror error "
                f"{cage['max_error']:.1e} of its diagonal, every mirrored face a face; {model})")
    if record["asked"] == "auto" and not record["model_symmetric"]:
        return (f"symmetry: not symmetric within {100 * record['tolerance']:g}% of the diagonal (best plane "
                f"{_plane_text(record['plane'])}, {model}): an ordinary cage")
    return f"symmetry: NO valid symmetric cage about {_plane_text(record['plane'])} ({model})"


def _plane_text(plane: dict) -> str:
    if plane.get("axis"):
        return f"the plane {plane['axis']} = {plane['offset']:.6g}"
    n = plane["normal"]
    return f"the plane ({n[0]:.4f}, {n[1]:.4f}, {n[2]:.4f}) . p = {plane['offset']:.6g}"


def peak_memory(device: str) -> dict:
    """The process's peak resident memory so far and, on a CUDA device with Warp's memory pool, the
    pool's peak, in MB (``None`` where not known)."""
    import warp as wp

    host = None
    try:
        import resource
        import sys

        # ru_maxrss is in kilobytes on Linux, in bytes on macOS
        host = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / (2.0 ** 20 if sys.platform == "darwin" else 1024.0)
    except ImportError:  # Windows
        pass
    gpu = wp.get_device(device)
    pool = wp.get_mempool_used_mem_high(gpu) / 2.0 ** 20 if gpu.is_cuda and wp.is_mempool_enabled(gpu) else None
    return {"peak_host_mb": None if host is None else round(host, 1),
            "peak_device_mb": None if pool is None else round(pool, 1)}


def file_sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def plain(value):
    """JSON-ready copy: numpy scalars and arrays become Python numbers and lists, NaN and inf None."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return plain(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
