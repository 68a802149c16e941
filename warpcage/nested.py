"""Nested cages: a hierarchy of cages, finest first, each a verified cage of the level inside it.

``generate_cage(V, F, vertices=[1500, 400, 120])`` (or ``faces=[...]``) runs the one-cage pipeline
once per level: level 1 around the model, level ``k`` around the cage of level ``k - 1``, which is
its model. So every level is verified against the level inside it by the pipeline's own checks
(closed, manifold, outward, no sliver, meeting neither the inner level nor itself, enclosing it),
and encloses the model too: the model lies inside level 1, which lies inside level 2 without
touching it, and so on. A level's input is a cage of a few thousand faces, so the levels after
the first cost little; each gets the start ``auto`` chooses for it.

:class:`NestedCages` holds one :class:`warpcage.CageResult` per level and each level's tightness
(:class:`Tightness`): its distance to the level inside it and to the model, and its volume ratios.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .device import as_numpy_F, as_numpy_V, device_mesh
from .geometry import bbox_diagonal, signed_volume
from .hug import FACE_SLACK
from .mesh import InputError, atomic_write, clean_mesh, mesh_arrays
from .options import check_options
from .queries import nearest_on
from .report import file_sha256, plain


@dataclass
class Tightness:
    """How tight one level is; lengths are fractions of the *model's* bounding-box diagonal.

    to_inner_max, to_inner_mean : distance from each vertex of the level inside (the model, for
        level 1) to this level's surface
    inner_volume_ratio : this level's volume over the level inside's (None for an open model at level 1)
    to_model_max, to_model_mean : distance from each model vertex to this level's surface
    model_volume_ratio : this level's volume over the model's (None for an open model)
    """

    to_inner_max: float
    to_inner_mean: float
    inner_volume_ratio: float | None
    to_model_max: float
    to_model_mean: float
    model_volume_ratio: float | None


@dataclass
class NestedCages:
    """A hierarchy of cages, finest first.

    levels : list of CageResult
        The levels made, level 1 (the finest, around the model) first; a level that is not valid
        ends the hierarchy (the levels after it are not made).
    sizes : list of int
        The sizes asked, one per level, in ``kind`` (``"vertices"`` or ``"faces"``).
    tightness : list of Tightness
        One per level made.
    seconds : list of float
        Wall-clock seconds of each level made (its runs and its tightness).
    retries : list of dict or None
        Per level, where ``auto`` kept another start than the paper's, the paper's start tried
        alone (:func:`_paper_alone`): whether it was valid and kept, and its distance.
    input : dict
        The model's counts and, from the command line, its path and SHA-256.
    """

    levels: list
    sizes: list
    kind: str
    tightness: list = field(default_factory=list)
    seconds: list = field(default_factory=list)
    retries: list = field(default_factory=list)
    input: dict = field(default_factory=dict)

    @property
    def valid(self) -> bool:
        """Every level asked was made and is a valid cage of the level inside it."""
        return len(self.levels) == len(self.sizes) and all(level.valid for level in self.levels)

    @property
    def status(self) -> str:
        if self.valid:
            return "valid"
        last = len(self.levels)
        return f"no valid cage at level {last} of {len(self.sizes)}: {self.levels[-1].report.status}"

    def numpy(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(V, F)`` of each level made, finest first, as numpy arrays."""
        return [level.numpy() for level in self.levels]

    def record_input(self, path) -> None:
        """Note the input file (path and SHA-256), in this record and in level 1's report."""
        self.input.update(path=os.path.abspath(path), sha256=file_sha256(path))
        if self.levels:
            self.levels[0].report.record_input(path)

    def to_dict(self) -> dict:
        """Plain JSON types: the verdict, the sizes asked, and per level its tightness, seconds and report."""
        return plain({
            "valid": self.valid, "status": self.status, "kind": self.kind, "sizes": list(self.sizes),
            "input": self.input, "seconds": round(sum(self.seconds), 4),
            "levels": [{"level": k, "asked": self.sizes[k - 1], "seconds": round(seconds, 4),
                        "tightness": asdict(tight), "paper_alone": retry, "report": level.report.to_dict()}
                       for k, (level, tight, seconds, retry) in enumerate(
                           zip(self.levels, self.tightness, self.seconds, self.retries), start=1)],
            "units": {"tightness": "fractions of the model's bounding-box diagonal; each level's report "
                                   "measures against the level inside it, in fractions of that level's diagonal"},
        })

    def write(self, path) -> None:
        """The JSON report, written atomically."""
        atomic_write(path, lambda: (json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n").encode("utf-8"))

    def summary(self) -> str:
        """One line per level for the terminal."""
        lines = []
        for k, (level, tight, seconds) in enumerate(zip(self.levels, self.tightness, self.seconds), start=1):
            fc = level.report.final_cage
            lines.append(f"level {k}: {'valid' if level.valid else 'NOT VALID'}, {fc.get('vertices')} vertices, "
                         f"{fc.get('faces')} faces (asked {self.sizes[k - 1]} {self.kind}), {level.report.strategy} "
                         f"start, {seconds:.2f} s; to the level inside max {tight.to_inner_max:.4f}, to the model "
                         f"max {tight.to_model_max:.4f} (of the model's diagonal)")
        return "\n".join(lines)

    def __repr__(self) -> str:
        made = ", ".join(str(level.report.final_cage.get("faces")) for level in self.levels)
        return f"NestedCages(valid={self.valid}, levels {len(self.levels)} of {len(self.sizes)}, faces [{made}])"


def nested_cages(generate, V, F, options: dict) -> NestedCages:
    """One cage per size of ``options["vertices"]`` (or ``["faces"]``), each around the one before.

    Parameters
    ----------
    generate : callable
        The one-cage pipeline, :func:`warpcage.generate_cage` as it makes a level (it calls this
        function for a list of sizes and passes that: this module does not import the pipeline).
    V, F : arrays
        The model, as :func:`warpcage.generate_cage` takes it.
    options : dict
        Every keyword argument of :func:`warpcage.generate_cage`; the sizes are a list, finest first.
        ``time_limit`` covers the whole hierarchy; ``progress`` is told each level's lines, prefixed.

    Returns
    -------
    NestedCages

    Raises
    ------
    InputError
        Bad options (sizes not strictly decreasing, an initial cage), a first level not smaller than
        the model, or a level not smaller than the cage made for the level inside it.
    """
    o = check_options(**options)
    if o.initial_cage is not None:
        raise InputError("initial_cage makes one cage: a hierarchy makes each level from the level inside it")
    kind = "vertices" if isinstance(o.vertices, list) else "faces"
    sizes = getattr(o, kind)
    V, F = mesh_arrays(V, F)
    model_V, model_F, cleanup = clean_mesh(as_numpy_V(V), as_numpy_F(F))
    _check_smaller(sizes[0], model_V, model_F, kind, "the model")
    say = o.progress or (lambda message: None)
    result = NestedCages([], sizes, kind, input={"vertices": len(model_V), "faces": len(model_F),
                                                 "bbox_diagonal": bbox_diagonal(model_V)})
    measure = _Measure(model_V, model_F, cleanup.closed, o.device)
    inner = (V, F)
    tic = time.perf_counter()
    for k, size in enumerate(sizes, start=1):
        if k > 1:
            _check_smaller(size, *result.levels[-1].numpy(), kind, f"the cage of level {k - 1}")
        left = None if o.time_limit is None else max(o.time_limit - (time.perf_counter() - tic), 1e-3)
        start = time.perf_counter()
        level_options = {**options, "vertices": None, "faces": None, kind: size, "time_limit": left,
                         "progress": lambda message, k=k: say(f"level {k}: {message}")}
        level = generate(*inner, **level_options)
        retry = None
        if k > 1 and o.strategy == "auto" and o.fallback and level.report.strategy != "paper":
            level, retry = _paper_alone(generate, inner, level, level_options)
        result.levels.append(level)
        result.retries.append(retry)
        result.tightness.append(measure.tightness(level, inner_is_model=k == 1))
        result.seconds.append(time.perf_counter() - start)
        if not level.valid:
            say(f"level {k}: no valid cage ({level.report.status}); the levels after it are not made")
            break
        inner = level.V, level.F
    return result


def _paper_alone(generate, inner, level, options: dict):
    """The paper's start alone, with step 3's full patience, on a level where ``auto`` kept another.

    ``auto`` gives up the paper's start after a few iterations without progress when the envelope
    can still be tried; a level's input is a small, smooth cage, where more iterations are cheap
    and often finish, and the decimated level stands closer to it than the envelope's cage (spot
    at 2000, 600, 200 faces: 7.2% of the diagonal against 8.8% at level 3). The tighter valid cage
    of the two is kept, unless the retry's is further over the size asked than ``FACE_SLACK`` and
    than ``auto``'s (spot with scan noise at 1000, 300, 100 faces: 130 faces at level 3, where
    ``auto``'s start made 106).

    Returns the level kept and a record of the retry: ``valid``, ``kept``, ``distance`` (its
    largest distance from the level inside, a fraction of that level's diagonal) and
    ``size_ratio`` (its size over the size asked). The kept level's
    ``report.attempts`` holds the attempts of both runs in the order they ran, the retry's with
    ``paper_alone: True``.
    """
    again = generate(*inner, **{**options, "strategy": "paper", "fallback": False})
    distance, before = (r.report.distances["model_to_cage_max"] for r in (again, level))
    ratio = _size_ratio(again, options)
    fits = ratio <= max(FACE_SLACK, _size_ratio(level, options))
    kept = again.valid and (not level.valid or (distance < before and fits))
    chosen = again if kept else level
    # the level's report lists both runs' attempts, the retry's marked, whichever was kept
    chosen.report.attempts = [*level.report.attempts,
                              *({**attempt, "paper_alone": True} for attempt in again.report.attempts)]
    return chosen, {"valid": again.valid, "kept": bool(kept), "distance": distance, "size_ratio": ratio}


def _size_ratio(level, options: dict) -> float:
    """A level's size over the size asked for it, in the kind asked (faces or vertices), from its
    report (the pipeline's ``_size_ratio`` measures an attempt inside a run the same way)."""
    kind = "faces" if options.get("faces") is not None else "vertices"
    return level.report.final_cage.get(kind, 0) / options[kind]


def _check_smaller(size: int, V: np.ndarray, F: np.ndarray, kind: str, what: str) -> None:
    """A level must be coarser than the level inside it."""
    have = len(V) if kind == "vertices" else len(F)
    if size >= have:
        raise InputError(f"a level of {size} {kind} is not coarser than {what} ({have} {kind}): each level "
                         f"must have fewer {kind} than the level inside it")


class _Measure:
    """The tightness of each level against the level inside it and against the model (cleaned as
    the pipeline cleans it), its vertices and volume computed once."""

    def __init__(self, model_V, model_F, closed: bool, device):
        self.model_V, self.device = model_V, device
        self.diag = bbox_diagonal(model_V)
        self.volume = signed_volume(model_V, model_F) if closed else 0.0
        self.inner_volume = self.volume

    def tightness(self, level, inner_is_model: bool) -> Tightness:
        d = level.report.distances
        scale = level.report.input["bbox_diagonal"] / self.diag  # the report's lengths are of the inner level's
        V, F = level.numpy()
        volume = signed_volume(V, F)
        if len(F) < 4:  # no cage at all (a start that made no shell)
            to_model = np.asarray([np.inf, np.inf])
        elif inner_is_model:
            to_model = np.asarray([d["model_to_cage_max"], d["model_to_cage_mean"]]) * scale
        else:
            nearest = nearest_on(device_mesh(V, F, device=self.device), self.model_V, with_sign=False,
                                 normals=False)[0]
            gaps = np.linalg.norm(nearest - self.model_V, axis=1) / self.diag
            to_model = np.asarray([gaps.max(), gaps.mean()])
        tight = Tightness(
            to_inner_max=float(d["model_to_cage_max"] * scale), to_inner_mean=float(d["model_to_cage_mean"] * scale),
            inner_volume_ratio=float(volume / self.inner_volume) if self.inner_volume > 0 else None,
            to_model_max=float(to_model[0]), to_model_mean=float(to_model[1]),
            model_volume_ratio=float(volume / self.volume) if self.volume > 0 else None)
        self.inner_volume = volume
        return tight
