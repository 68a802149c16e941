"""``generate_cage``: load -> start -> offset -> resolve -> tighten -> verify, and the report.

The start (step 1) is tried in the order of :func:`warpcage.starts.plan` until one gives a valid
cage; steps 2-4 and verification are the same for every start but the hull.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import warp as wp

from .device import as_numpy_F, as_numpy_V, device_mesh, vec3d_array, vec3i_array
from .flips import min_angles, remove_slivers
from .kernels.quality import MIN_ANGLE_DEGREES
from .mesh import bbox_diagonal, clean_mesh, closed_cage, mesh_arrays
from .offset import offset_cage, shorten_offsets, untangle
from .options import check_options
from .queries import faces_hitting
from .report import Report, peak_memory
from .resolve import ResolveOptions, resolve_intersections
from .shrinkwrap import shrinkwrap_cage
from .envelope import cage_edge_length
from .starts import THIN_AREA, THIN_EDGE_FRACTION, envelope_start, paper_start, plan
from .thickness import thin_fraction
from .tighten import tighten_envelope, tighten_outliers
from .verify import model_facts, verify_cage

MAX_REPORTED_LOCATIONS = 200
HOPELESS_CROSSING = 0.25  # an offset cage crossing the model on more of its faces is given up (if a start is left)
HOPELESS_MIN_FACES = 1000
SHORT_PATIENCE = 5  # step 3 of a start with another after it stops after this many iterations without progress
HULL_SECONDS = 60.0  # the hull's shrinking stops after this long unless the user's time limit says otherwise  # ... when it has at least this many faces (small cages cross a lot and still finish)


@dataclass
class CageResult:
    """A cage and what was done to make it.

    V : (n, 3) cage vertices, float64 numpy, or ``wp.array(dtype=wp.vec3d)`` on the run's device
        when the model was given as ``wp.array``
    F : (m, 3) cage faces, int numpy, or ``wp.array(dtype=wp.vec3i)`` likewise
    valid : bool, every check of :mod:`warpcage.verify` passed
    report : Report
    """

    V: object
    F: object
    valid: bool
    report: Report

    def numpy(self) -> tuple[np.ndarray, np.ndarray]:
        """``(V, F)`` as numpy arrays, whatever they are held as."""
        return as_numpy_V(self.V), as_numpy_F(self.F).astype(np.int64)

    def __repr__(self) -> str:
        return f"CageResult({self.report.brief()})"


class Stopwatch:
    """Seconds per named stage; ``with watch.stage("resolve"): ...`` adds to that stage."""

    def __init__(self):
        self.seconds: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str):
        tic = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - tic

    def total(self) -> float:
        return sum(self.seconds.values())


@dataclass
class Settings:
    """The options of one run that every attempt shares."""

    vertices: int | None
    faces: int | None
    weights: tuple
    resolve: ResolveOptions
    time_limit: float | None
    tighten: bool
    offset: bool


def generate_cage(
    V,
    F=None,
    *,
    vertices: int | None = None,
    faces: int | None = None,
    weights="tight",
    strategy: str = "auto",
    max_steps: int = 16,
    max_iterations: int = 200,
    max_growth: float = 8.0,
    time_limit: float | None = None,
    device: str | None = None,
    initial_cage=None,
    offset: bool = True,
    fallback: bool = True,
    tighten: bool = True,
    progress=None,
) -> CageResult:
    """Build a cage around the triangle mesh ``(V, F)``.

    Parameters
    ----------
    V : (n, 3) float array or ``wp.array`` of ``wp.vec3``/``wp.vec3d``
        Model vertices.
    F : (m, 3) int array, or flat ``wp.array`` of ``wp.int32`` (length 3m)
        Model triangles.
    vertices, faces : int, optional
        Target size of the initial cage, in vertices or in faces (not both). Default 500 vertices.
    weights : "tight", "loose" or four numbers
        Face-point weights ``(w1, w2, w3, w4)`` of step 2; they set how far the cage sits.
    strategy : "auto", "paper", "envelope" or "hull"
        The start of the cage (step 1): the decimated model (the paper's), the decimated envelope
        of the model, or the shrink-wrapped convex hull. ``auto`` tries the paper's start where it
        can work, then the envelope, then the hull (see :func:`warpcage.starts.plan`).
    max_steps : int
        Push steps tried per local correction in step 3.
    max_iterations, max_growth, time_limit
        Budgets of step 3: iterations, cage faces as a multiple of the initial cage's, seconds
        (over all attempts).
    device : str, optional
        Warp device (``"cpu"``, ``"cuda:0"``); default CUDA when present.
    initial_cage : (V0, F0) or trimesh.Trimesh, optional
        A coarse closed mesh to start from instead of any strategy's start.
    offset : bool
        Offset the start along its normals (step 2). ``initial_cage=..., offset=False`` takes a
        cage as it is, and only removes intersections, tightens and verifies.
    fallback : bool
        Try the next start of the plan when one gives no valid cage; off tries only the first.
    tighten : bool
        After step 3, pull in the vertices that stand more than three times the cage's median
        clearance away from the model, to that clearance (each move checked). Off gives the
        paper's cage as step 3 left it.
    progress : callable(str), optional
        Told one line per stage and per iteration of step 3.

    Returns
    -------
    CageResult

    Raises
    ------
    InputError
        Bad arrays or options (the CLI turns it into exit code 2).
    """
    watch = Stopwatch()
    say = progress or (lambda message: None)
    with watch.stage("load"):
        o = check_options(vertices=vertices, faces=faces, weights=weights, strategy=strategy, max_steps=max_steps,
                          max_iterations=max_iterations, max_growth=max_growth, time_limit=time_limit, device=device,
                          initial_cage=initial_cage, offset=offset, fallback=fallback, tighten=tighten,
                          progress=progress)
        V, F = mesh_arrays(V, F)  # a trimesh.Trimesh given as V holds both
        device_input = isinstance(V, wp.array)
        settings, report = _settings_and_report(o)
        model_V, model_F, cleanup = clean_mesh(as_numpy_V(V), as_numpy_F(F))
        given = None if o.initial_cage is None else closed_cage(as_numpy_V(o.initial_cage[0]),
                                                                 as_numpy_F(o.initial_cage[1]))
        report.input = {"vertices": len(model_V), "faces": len(model_F), "bbox_diagonal": bbox_diagonal(model_V),
                        **cleanup.as_dict()}

    with wp.ScopedDevice(o.device):
        with watch.stage("bvh"):
            model = device_mesh(model_V, model_F, winding=True)
            model.signed = cleanup.closed  # an open model has no inside: only its distance counts
            facts = model_facts(model_V, model_F, closed=cleanup.closed, volume=cleanup.volume)
            report.input["components"] = facts.components
            wp.synchronize_device(o.device)  # CUDA builds the BVH asynchronously: charge it to this stage
        starts = ["given"] if given is not None else _plan(o.strategy, cleanup, facts, model, model_V, model_F,
                                                           settings, report)
        kept = _try_starts(starts if o.fallback else starts[:1], model_V, model_F, model, facts, given, settings,
                           watch, say, report)
        out_V, out_F = (vec3d_array(kept.V), vec3i_array(kept.F)) if device_input else (kept.V, kept.F)

    _fill_report(report, kept, model_V, watch)
    return CageResult(out_V, out_F, kept.check.valid, report)


def _settings_and_report(o) -> tuple[Settings, Report]:
    """The shared settings of the attempts, and the report that records the options."""
    vertices = 500 if o.vertices is None and o.faces is None and o.initial_cage is None else o.vertices
    settings = Settings(vertices, o.faces, o.weights, ResolveOptions(max_steps=o.max_steps,
                        max_iterations=o.max_iterations, max_growth=o.max_growth), o.time_limit, o.tighten, o.offset)
    options = {"vertices": vertices, "faces": o.faces, "weights": list(o.weights), "strategy": o.strategy,
               "max_steps": o.max_steps, "max_iterations": o.max_iterations, "max_growth": o.max_growth,
               "time_limit": o.time_limit, "offset": o.offset, "fallback": o.fallback, "tighten": o.tighten}
    return settings, Report(options=options, device=o.device, warp_version=wp.config.version)


def _plan(strategy, cleanup, facts, model, model_V, model_F, settings: Settings, report) -> list[str]:
    """:func:`warpcage.starts.plan` for this model; where ``auto`` would try the paper's start
    first, the model's thinness against the cage's edge length is measured first (recorded in
    ``report.input["thin_fraction"]``)."""
    args = (strategy, cleanup.closed, cleanup.flat, facts.components, len(model_F))
    if plan(*args)[0] != "paper" or strategy != "auto":
        return plan(*args)
    size = settings.vertices if settings.vertices is not None else max(int(settings.faces) // 2, 4)
    edge = cage_edge_length(cleanup.area, size)
    thin = thin_fraction(model, model_V, model_F, THIN_EDGE_FRACTION * edge)
    report.input["thin_fraction"] = round(thin, 4)
    return plan(*args, thin=thin > THIN_AREA)


def _try_starts(starts, model_V, model_F, model, facts, given, settings: Settings, watch: Stopwatch, say, report):
    """Each start of the plan in turn until one gives a valid cage; the attempt kept: the valid one,
    else the one with the fewest problems."""
    attempts = []
    for start in starts:
        say(f"start: {start}")
        tries = sum(a.strategy == "envelope" for a in attempts)  # each envelope try differs
        attempt = _attempt(start, model_V, model_F, model, facts, given, settings, watch, say, tries,
                           last=len(attempts) == len(starts) - 1)
        attempts.append(attempt)
        report.attempts.append(attempt.summary())
        if attempt.check.valid:
            return attempt
        say(f"no valid cage from the {start} start ({', '.join(attempt.check.problems())})")
    return min(attempts, key=lambda a: a.problem_count())


@dataclass
class Attempt:
    """One start taken through steps 2-4 and verification."""

    strategy: str
    V: np.ndarray
    F: np.ndarray
    check: object  # Verification
    initial_cage: dict
    resolve: dict
    tighten: dict
    stopped: str
    seconds: dict

    def problem_count(self) -> int:
        return sum(v for v in self.check.counts.values() if isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v > 0)

    def summary(self) -> dict:
        return {"strategy": self.strategy, "valid": self.check.valid, "vertices": len(self.V), "faces": len(self.F),
                "stopped": self.stopped, "problems": self.check.problems(),
                "seconds": {k: round(v, 4) for k, v in self.seconds.items()}}


def _attempt(start, model_V, model_F, model, facts, given, settings: Settings, watch: Stopwatch, say,
             tries: int = 0, last: bool = True) -> Attempt:
    """Make a cage from one start and verify it (``facts``: the model's, for verification);
    ``last`` says no start comes after this one."""
    mine = Stopwatch()
    with mine.stage("start"):
        V, F, initial = _start(start, model_V, model_F, model, given, settings, say, tries, watch.total())
    initial.update(vertices=len(V), faces=len(F))
    resolved, tightened, stopped = {}, {}, "done"
    if not initial.get("usable", True):
        stopped = initial.get("why_not", "the start is not a closed manifold")
    elif start == "hull":  # a cage by construction: no steps 2-4
        stopped = initial.get("stopped", "done")
    else:
        V, F, initial, resolved, tightened, stopped = _steps(V, F, initial, model, bbox_diagonal(model_V), settings,
                                                             watch, mine, say, last)
    with mine.stage("verify"):
        say("verifying")
        check = verify_cage(V, F, model_V, model_F, model, facts)
    if start == "envelope":  # the start is the shell, then its decimation
        mine.seconds["envelope"] = initial["envelope"]["seconds"]
        mine.seconds["start"] -= mine.seconds["envelope"]
    for name, seconds in mine.seconds.items():
        key = name if name != "start" else ("decimate" if start in ("paper", "envelope") else start)
        watch.seconds[key] = watch.seconds.get(key, 0.0) + seconds
    return Attempt(start, V, np.asarray(F, dtype=np.int64), check, initial, resolved, tightened, stopped,
                   mine.seconds)


def _steps(V, F, initial, model, diag: float, settings: Settings, watch: Stopwatch, mine: Stopwatch, say, last: bool):
    """Steps 2-4 on an initial cage: offset (and sliver repair), resolve, tighten.

    Returns ``(V, F, initial, resolve record, tighten record, why step 3 stopped)``. Where a later
    start exists, an offset cage of ``HOPELESS_MIN_FACES`` faces or more that crosses the model on
    more than ``HOPELESS_CROSSING`` of them is given up before step 3 (a decimation that lost the
    model's shape).
    """
    with mine.stage("offset"):
        V, initial = _offset(V, F, initial, settings, diag)
        if settings.offset:  # a cage taken as it is is not re-meshed either
            V, F, initial["sliver_repair"] = remove_slivers(V, F)
    if not last and len(F) >= HOPELESS_MIN_FACES:  # else step 3's own first test is the only one
        crossing = int((faces_hitting(model, V, F) >= 0).sum())
        if crossing > HOPELESS_CROSSING * len(F):
            return V, F, initial, {}, {}, f"the offset cage crosses the model on {crossing} of {len(F)} faces"
    with mine.stage("resolve"):
        say(f"resolving intersections of a {len(V)}-vertex cage")
        left = None if settings.time_limit is None else max(0.0, settings.time_limit - watch.total() - mine.total())
        options = ResolveOptions(**{**settings.resolve.__dict__, "time_limit": left})
        if not last:  # a stalled step 3 is given up early when another start can still be tried
            options.patience = min(options.patience, SHORT_PATIENCE)
        V, F, resolved = resolve_intersections(V, F, model, options, progress=say)
    tightened = {}
    if settings.tighten and resolved.stopped == "done":
        with mine.stage("tighten"):
            V, F, tightened = tighten_outliers(V, F, model)
        tightened["median_clearance"] /= diag
        if tightened["moved"]:
            say(f"pulled in {tightened['moved']} of {tightened['outliers']} outlying vertices")
        if "clearance" in initial and settings.offset:  # an envelope cage: its clearance is not paid twice
            with mine.stage("tighten"):
                V, F, tightened["envelope"] = tighten_envelope(V, F, model, initial["paper_distance"] * diag)
            tightened["envelope"]["distance"] /= diag
            say(f"pulled {tightened['envelope']['moved']} envelope cage vertices in to the paper's distance")
    if settings.offset and resolved.stopped == "done" and (min_angles(V, F) < MIN_ANGLE_DEGREES).any():
        with mine.stage("resolve"):  # slivers the first repair could not remove: repair, then step 3 again
            V, F, initial["sliver_repair_again"] = _repair_again(V, F, model, settings)
    return V, F, initial, resolved.as_dict(), tightened, resolved.stopped


def _repair_again(V, F, model, settings: Settings):
    """Sliver repair on a finished cage, then step 3 on what it disturbed; the cage as it was if
    step 3 cannot finish."""
    V2, F2, record = remove_slivers(V, F)
    V2, F2, resolved = resolve_intersections(V2, F2, model, settings.resolve)
    record["resolve"] = resolved.stopped
    if resolved.stopped != "done":
        return V, F, record
    return V2, F2, record


def _start(start, model_V, model_F, model, given, settings: Settings, say, tries: int, time_used: float):
    """The initial cage ``(V, F, record)`` of one start (``time_used``: seconds the run has taken)."""
    if start == "given":
        return given[0], given[1], {"source": "given", "target": None}
    target = {"target": settings.vertices if settings.vertices is not None else settings.faces,
              "target_kind": "vertices" if settings.vertices is not None else "faces"}
    if start == "paper":
        say(f"decimating {len(model_F)} faces to the target")
        V, F, record = paper_start(model_V, model_F, settings.vertices, settings.faces)
    elif start == "envelope":
        say("building the envelope of the model" + (f" (try {tries + 1})" if tries else ""))
        V, F, record = envelope_start(model, model_V, model_F, settings.vertices, settings.faces, tries)
    else:
        say("shrink-wrapping the convex hull")
        size = settings.vertices if settings.vertices is not None else max(int(settings.faces) // 2, 4)
        limit = HULL_SECONDS if settings.time_limit is None else max(settings.time_limit - time_used, 0.0)
        V, F, record = shrinkwrap_cage(model_V, model_F, model, max(int(size), 4), time_limit=limit)
        record["source"] = record.pop("strategy")
    return V, F, {**target, **record}


def _offset(V, F, initial: dict, settings: Settings, diag: float):
    """Step 2, and the pull-back of offsets that cross; the envelope's clearance counts towards
    the paper's distance (the envelope already stands that far from the model)."""
    if not settings.offset:
        return V, {**initial, "mean_offset": 0.0, "offsets_pulled_back": 0}
    offset_V, normals, distance = offset_cage(V, F, settings.weights)
    if "clearance" in initial:
        offset_V = shorten_offsets(V, normals, distance, initial["clearance"] * diag)
    V_out, pulled_back = untangle(V, offset_V, F)
    moved = np.linalg.norm(V_out - V, axis=1)
    return V_out, {**initial, "mean_offset": float(moved.mean() / diag), "offsets_pulled_back": pulled_back,
                   "paper_distance": float(np.median(distance) / diag)}


def _fill_report(report: Report, kept: Attempt, model_V, watch: Stopwatch) -> None:
    check = kept.check
    report.strategy = kept.strategy
    report.initial_cage = kept.initial_cage
    report.resolve = kept.resolve
    report.tighten = kept.tighten
    report.valid = check.valid
    report.checks = check.counts
    report.checks["winding_method"] = check.details["winding_method"]
    report.quality = check.quality
    report.distances = check.distances
    report.final_cage = {"vertices": len(kept.V), "faces": len(kept.F)}
    report.seconds = {k: round(v, 4) for k, v in watch.seconds.items()}
    report.memory = peak_memory(report.device)
    report.seconds["total"] = round(watch.total(), 4)
    if check.valid:
        report.status = "valid"
    else:
        tried = ", ".join(f"{a['strategy']} ({a['stopped']}: {', '.join(a['problems']) or 'no problems'})"
                          for a in report.attempts)
        report.status = f"no start gave a valid cage; tried {tried}"
        report.remaining = _locations(kept.V, kept.F, model_V, check.details)


def _locations(V, F, model_V, details) -> dict:
    """Where the problems are: face indices and centroids, vertex indices and positions (capped)."""
    out = {}
    for key in ("intersecting_faces", "self_intersecting_faces"):
        idx = details[key][:MAX_REPORTED_LOCATIONS]
        out[key] = {"count": len(details[key]), "faces": idx, "centroids": V[F[idx]].mean(axis=1)}
    idx = details["outside_vertices"][:MAX_REPORTED_LOCATIONS]
    out["model_vertices_outside"] = {"count": len(details["outside_vertices"]), "vertices": idx, "positions": model_V[idx]}
    return out
