"""``generate_cage``: load -> start -> offset -> resolve -> tighten -> verify, and the report.

The start (step 1) is tried in the order of :func:`warpcage.starts.plan` until one gives a valid
cage; steps 2-4 and verification are the same for every start but the hull.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from .deadline import out_of_time_status, spent, time_stop, unverified
from .device import as_numpy_F, as_numpy_V, device_mesh, use_device, vec3d_array, vec3i_array
from .flips import remove_slivers
from .geometry import smallest_angles, total_area, unit_frame
from .kernels.quality import MIN_ANGLE_DEGREES
from .device_cleanup import clean_device_mesh, device_arrays, to_unit_frame
from .mesh import InputError, check_arrays, clean_mesh, closed_cage, mesh_arrays
from .offset import offset_cage, shorten_offsets, untangle
from .options import DEFAULTS, MAX_CLEARANCE, OPTIONS, CageOptions, check_options
from .queries import faces_hitting
from .report import Report, peak_memory
from .resolve import ResolveOptions, Stop, StopKind, resolve_intersections
from .shrinkwrap import shrinkwrap_cage
from .starts import Evidence, cage_size, envelope_start, paper_start, plan
from .tighten import tighten_envelope, tighten_outliers
from .deepen import deepen_envelope
from .hug import FACE_SLACK, hug_cage
from .transfers import download
from .verify import model_facts, verify_cage

MAX_REPORTED_LOCATIONS = 200
HOPELESS_CROSSING = 0.25  # an offset cage crossing the model on more of its faces is given up (if a start is left)
HOPELESS_MIN_FACES = 1000  # ... when it has at least this many faces (small cages cross a lot and still finish)
SHORT_PATIENCE = 5  # step 3 of a start with another after it stops after this many iterations without progress
DEVICE_CLEANUP_FACES = 100_000  # numpy input of this many faces is cleaned on the run's device (uploaded once)
RESIZE_TRIES = 3  # a valid cage over FACE_SLACK times the size asked is made again from a smaller start this often
HULL_SECONDS = 60.0  # the hull's shrinking stops after this long unless the user's time limit says otherwise


@dataclass
class CageResult:
    """A cage and what was done to make it.

    V : (n, 3) cage vertices, float64 numpy, or ``wp.array(dtype=wp.vec3d)`` on the run's device
        when the model was given as ``wp.array``
    F : (m, 3) cage faces, int numpy, or ``wp.array(dtype=wp.vec3i)`` likewise
    valid : bool, every check of :mod:`warpcage.verify` passed
    report : Report
    symmetry : SymmetryCheck or None, for ``symmetry=``: whether the cage is its own mirror image
        (:func:`warpcage.symmetry.check_symmetry`); None for an ordinary cage
    """

    V: object
    F: object
    valid: bool
    report: Report
    symmetry: object = None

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


def generate_cage(
    V,
    F=None,
    *,
    vertices: int | None = DEFAULTS["vertices"],
    faces: int | None = DEFAULTS["faces"],
    weights=DEFAULTS["weights"],
    strategy: str = DEFAULTS["strategy"],
    max_steps: int = DEFAULTS["max_steps"],
    max_iterations: int = DEFAULTS["max_iterations"],
    max_growth: float = DEFAULTS["max_growth"],
    time_limit: float | None = DEFAULTS["time_limit"],
    device: str | None = DEFAULTS["device"],
    initial_cage=DEFAULTS["initial_cage"],
    offset: bool = DEFAULTS["offset"],
    fallback: bool = DEFAULTS["fallback"],
    tighten: bool = DEFAULTS["tighten"],
    progress=DEFAULTS["progress"],
    max_distance=DEFAULTS["max_distance"],
    clearance=DEFAULTS["clearance"],
    symmetry: str = DEFAULTS["symmetry"],
    decimator: str = DEFAULTS["decimator"],
) -> CageResult:
    """Build a cage around the triangle mesh ``(V, F)``.

    Parameters
    ----------
    V : (n, 3) float array or ``wp.array`` of ``wp.vec3``/``wp.vec3d``
        Model vertices.
    F : (m, 3) int array, or flat ``wp.array`` of ``wp.int32`` (length 3m)
        Model triangles.
    vertices, faces : int, or list of int, optional
        Target size of the initial cage, in vertices or in faces (not both). Default 500 vertices.
        A list, finest first and strictly decreasing, makes a hierarchy of nested cages, each a cage
        of the level inside it: a :class:`warpcage.nested.NestedCages` is returned.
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
        clearance away from the model, to that clearance, and then shrink the whole cage onto the
        model as far as its size allows (step 5, :mod:`warpcage.hug`; each move checked). Off gives
        the paper's cage as step 3 left it.
    progress : callable(str), optional
        Told one line per stage and per iteration of step 3.
    max_distance : float or str, optional
        The coarsest cage whose largest distance from the model is at most this: a number in model
        units, or a percentage of the bounding-box diagonal (``"2%"``); a size given too is the
        first guess of the search. A :class:`warpcage.bound.BoundResult` is returned.
    clearance : float or str, optional
        The least distance the cage keeps from the model, a collision margin: a number in model
        units, or a percentage of the diagonal (``"0.5%"``), at most 20% of it. Step 5 keeps every
        vertex it moves at least this far from the model; the report's ``distances`` give the
        distance reached (``min_clearance``), which a cage whose steps 2-3 came nearer falls short of.
    symmetry : "none", "auto", "x", "y" or "z"
        A cage mirror-symmetric about a plane (:mod:`warpcage.symmetric`): ``x``, ``y``, ``z`` the
        plane through the bounding-box centre perpendicular to that axis; ``auto`` the plane of best
        symmetry, where the model is symmetric within ``options.SYMMETRY_TOLERANCE`` (else an
        ordinary cage; the report's ``symmetry`` says which). The cage encloses the model and its
        mirror image; one size only (no hierarchy, no ``max_distance``).
    decimator : "auto", "pymeshlab" or "warp"
        The quadric edge collapse of the paper's and the envelope's starts: pymeshlab's, or the
        parallel one on the run's Warp device (:mod:`warpcage.warp_decimate`); ``auto`` (the
        default) is the Warp one on a CUDA device for a collapse of ``decimate.AUTO_WARP_FACES``
        faces or more, else pymeshlab's. The report's ``initial_cage["decimator"]`` says which one
        made the start.

    Returns
    -------
    CageResult, or NestedCages for a list of sizes, or BoundResult with ``max_distance``

    Raises
    ------
    InputError
        Bad arrays or options (the CLI turns it into exit code 2).
    """
    given_options = dict(zip((option.name for option in OPTIONS), (  # in the declaration's order
        vertices, faces, weights, strategy, max_steps, max_iterations, max_growth, time_limit, device, initial_cage,
        offset, fallback, tighten, progress, max_distance, clearance, symmetry, decimator), strict=True))
    if symmetry != "none":  # this function run on the model (or with its mirror image), its cage halved
        from .symmetric import symmetric_cage

        return symmetric_cage(generate_cage, V, F, given_options)
    if max_distance is not None:  # several runs of this function: the search of a size
        from .bound import cage_within

        return cage_within(generate_cage, V, F, given_options)
    if isinstance(vertices, (list, tuple)) or isinstance(faces, (list, tuple)):  # one run per level
        from .nested import nested_cages

        return nested_cages(_level_cage, V, F, given_options)
    return _one_cage(V, F, given_options)


def _level_cage(V, F, **options) -> CageResult:
    """:func:`generate_cage` of one level of a hierarchy, without step 5's edge flips: around a
    finer level they keep that level's vertices from coming further, not the model's; with them on
    the first level, the coarse levels of the six hierarchies of ``scripts/nested_benchmark.py`` stood
    at or below Nested Cages' distance on 1 of 10 against 5 of 10 without (before the deepening's
    edge splits)."""
    return _one_cage(V, F, options, flips=False)


def _one_cage(V, F, given_options: dict, flips: bool = True) -> CageResult:
    """One cage of one size: the stages of :func:`generate_cage`'s text (``flips``: step 5's edge flips)."""
    progress = given_options.get("progress")
    watch = Stopwatch()
    with watch.stage("load"):
        m = _load(V, F, given_options)
    o = m.options
    with use_device(o.device):
        with watch.stage("bvh"):
            model = device_mesh(m.V if m.points is None else m.points, m.F if m.tris is None else m.tris, winding=True)
            model.signed = m.cleanup.closed  # an open model has no inside: only its distance counts
            facts = model_facts(m.V, m.F, closed=m.cleanup.closed, volume=m.cleanup.volume)
            m.report.input["components"] = facts.components
            wp.synchronize_device(o.device)  # CUDA builds the BVH asynchronously: charge it to this stage
        run = Run(m.V, m.F, model, facts, m.given, o, watch, progress or (lambda message: None), clearance=m.clearance,
                  area=m.cleanup.area, flips=flips)
        planned = _plan(run, m.cleanup)
        m.report.plan = planned.as_dict()
        kept = _try_starts(run, planned.starts if o.fallback else planned.starts[:1], m.report)
        kept.V = np.asarray(kept.V, dtype=np.float64) * m.scale + m.centre
        out_V, out_F = (vec3d_array(kept.V), vec3i_array(kept.F)) if m.device_input else (kept.V, kept.F)

    _fill_report(m.report, kept, m.input_V, watch)
    return CageResult(out_V, out_F, kept.check.valid, m.report)


@dataclass
class Loaded:
    """The model as every later stage sees it (the ``load`` stage's result, :func:`_load`).

    ``V`` (n, 3) and ``F`` (m, 3) are the cleaned model in the unit frame (diagonal 1, the box's low
    corner at the origin), ``points`` and ``tris`` the same on the device where it was cleaned there
    (else None); ``input_V`` the cleaned model in its own frame, ``centre`` and ``scale`` the way
    back (``W * scale + centre``); ``given`` the initial cage asked for, in the unit frame."""

    options: CageOptions
    report: Report
    V: np.ndarray
    F: np.ndarray
    points: object
    tris: object
    cleanup: object
    given: tuple | None
    input_V: np.ndarray
    centre: np.ndarray
    scale: float
    device_input: bool
    clearance: float | None  # the clearance asked for, in the unit frame


def _load(V, F, given_options: dict) -> Loaded:
    """The ``load`` stage: the options checked, the model cleaned (:func:`_clean`) and moved into the
    unit frame, in which the float32 BVHs neither overflow (a model at 1e30) nor lose their precision
    (at 1e-12, or far from the origin); the cage goes back to the model's frame at the end."""
    o = check_options(**given_options)
    V, F = mesh_arrays(V, F)  # a trimesh.Trimesh given as V holds both
    report = Report(options=o.report(), device=o.device, warp_version=wp.config.version)
    points, tris, model_V, model_F, cleanup = _clean(V, F, o.device)
    given = None if o.initial_cage is None else closed_cage(as_numpy_V(o.initial_cage[0]),
                                                             as_numpy_F(o.initial_cage[1]))
    centre, scale = unit_frame(model_V)  # scale: the bounding box's diagonal
    report.input = {"vertices": len(model_V), "faces": len(model_F), "bbox_diagonal": scale, **cleanup.as_dict()}
    if o.clearance is not None and not o.clearance.percent and o.clearance.value > MAX_CLEARANCE * scale:
        raise InputError(f"clearance must be at most {100 * MAX_CLEARANCE:g}% of the bounding-box diagonal "
                         f"({MAX_CLEARANCE * scale:.6g} for this model); got {o.clearance}")
    if points is not None:  # cleaned on the device: its unit-frame copy made there, bit for bit the same
        points = to_unit_frame(points, centre, scale)
    unit_V = (model_V - centre) / scale
    cleanup.volume, cleanup.area = cleanup.volume / scale ** 3, cleanup.area / scale ** 2
    if not np.isfinite(cleanup.area):  # squared lengths overflow in the model's frame above about 1e77
        cleanup.area = total_area(unit_V, model_F)
    if given is not None:
        given = ((given[0] - centre) / scale, given[1])
    clearance = None if o.clearance is None else o.clearance.fraction(scale)
    return Loaded(o, report, unit_V, model_F, points, tris, cleanup, given, model_V, centre,
                  scale, isinstance(V, wp.array), clearance)


def _clean(V, F, device: str):
    """The model cleaned: on the run's device (:func:`warpcage.device_cleanup.clean_device_mesh`)
    for ``wp.array`` input there and for numpy input of ``DEVICE_CLEANUP_FACES`` faces or more
    (uploaded once; the same result, and faster from that size on the CPU too), else on the host
    (:func:`warpcage.mesh.clean_mesh`). Returns the device's ``points`` and ``tris`` (None from the
    host), the host's ``V`` and ``F`` (downloaded once each from the device), and the record."""
    on = wp.get_device(device)
    arrays = device_arrays(V, F) if isinstance(V, wp.array) and V.device == on else None
    numpy_input = not isinstance(V, wp.array) and not isinstance(F, wp.array)
    if arrays is None and numpy_input and np.size(F) >= 3 * DEVICE_CLEANUP_FACES:
        V, F = check_arrays(as_numpy_V(V), as_numpy_F(F))  # flat F (3m,) read as (m, 3), as on the host
        arrays = vec3d_array(V, on), vec3i_array(F.astype(np.int32), on)
    if arrays is None:
        return None, None, *clean_mesh(as_numpy_V(V), as_numpy_F(F))
    points, tris, cleanup = clean_device_mesh(*arrays)
    return points, tris, download(points), download(tris).astype(np.int64), cleanup


@dataclass
class Run:
    """What every attempt of one run shares: the model (host arrays, on the device, and its facts
    for the verification), the cage given, the checked options, the run's clock and its progress."""

    model_V: np.ndarray
    model_F: np.ndarray
    model: object  # DeviceMesh
    facts: object  # ModelFacts
    given: tuple | None
    options: CageOptions
    watch: Stopwatch
    say: object
    shells: dict = field(default_factory=dict)  # the envelope's shells, kept for its later tries
    clearance: float | None = None  # the clearance asked for, in the unit frame
    area: float | None = None  # the model's area, in the unit frame (the clean-up measures it)
    flips: bool = True  # step 5's edge flips (not around a hierarchy's finer level)

    def __post_init__(self):
        o = self.options
        self.diag = self.facts.diagonal
        self.resolve = ResolveOptions(max_steps=o.max_steps, max_iterations=o.max_iterations, max_growth=o.max_growth)

    @property
    def size(self) -> int:
        """The start's target in vertices: the vertex target, else half the face target (at least 4)."""
        return cage_size(self.options.target_vertices, self.options.faces)


@dataclass
class StartRecord:
    """What a start (step 1) says of its cage: the report's ``initial_cage`` as the start wrote it
    (``record``) and, read from it, whether the cage can be used, why not, and where the hull's
    shrinking stopped."""

    record: dict
    usable: bool = True
    why_not: str = ""
    stopped: Stop | None = None

    @classmethod
    def read(cls, record: dict) -> StartRecord:
        stopped = record.get("stopped")
        return cls(record, usable=bool(record.get("usable", True)), why_not=record.get("why_not", ""),
                   stopped=None if stopped is None else Stop(StopKind(stopped)))

    def stop(self) -> Stop | None:
        """Why an attempt from this start ends before steps 2-4 (None: it goes on)."""
        if not self.usable:
            return Stop(StopKind.UNUSABLE_START, self.why_not)
        return self.stopped


def _plan(run: Run, cleanup):
    """:func:`warpcage.starts.plan` for this model: the starts to try, why, and what was measured."""
    o = run.options
    evidence = Evidence(run.model, run.model_V, run.model_F, cleanup.area, o.target_vertices, o.faces, o.weights)
    return plan(o.strategy, cleanup.closed, cleanup.flat, run.facts.components, len(run.model_F), evidence,
                given=run.given is not None)


def _try_starts(run: Run, starts: list[str], report: Report) -> Attempt:
    """Each start of the plan in turn until one gives a valid cage, or until the time limit is spent
    (no start begins after it); the attempt kept: the valid one, else the one with the fewest problems."""
    attempts = []
    limit = run.options.time_limit
    for start in starts:
        if attempts and limit is not None and run.watch.total() >= limit:
            run.say(f"time limit of {limit:g} s spent: no further start tried")
            if not attempts[-1].out_of_time:  # else the status says it (deadline.out_of_time_status)
                report.attempts[-1]["stopped"] += f"; time limit of {limit:g} s spent, no further start tried"
            break
        run.say(f"start: {start}")
        attempt = Attempt(start, tries=sum(a.strategy == "envelope" for a in attempts),  # each envelope try differs
                          last=len(attempts) == len(starts) - 1)
        _attempt(run, attempt)
        attempts.append(attempt)
        report.attempts.append(attempt.summary())
        if attempt.check.valid:
            return _resized(run, attempt, report)
        run.say(f"no valid cage from the {start} start ({', '.join(attempt.check.problems())})")
    return min(attempts, key=lambda a: a.problem_count())


def _size_ratio(run: Run, attempt: Attempt) -> float | None:
    """The attempt's cage size over the size asked for, in the unit asked (vertices or faces);
    None for a cage of no asked size (an initial cage given as it is)."""
    o = run.options
    if o.target_vertices is not None:
        return len(attempt.V) / o.target_vertices
    return None if o.faces is None else len(attempt.F) / o.faces


def _resized(run: Run, first: Attempt, report: Report) -> Attempt:
    """A valid cage more than ``FACE_SLACK`` times the size asked for (step 3's splits on a coarse
    cage) made again from the same start with its target scaled down, up to ``RESIZE_TRIES`` times:
    by the ratio, or, where a smaller start gives no valid cage, half way back to the last scale that
    did. The valid cage nearest the size asked is kept (the first one within ``FACE_SLACK``); each
    try is one of the report's attempts (``resized``: its scale).

    A smaller start needs more of step 3's splits, and step 3 gets stuck more often: spot at 300
    faces gives 364 (1.21 times) from its start of 300, no valid cage from 247, 330 from 273."""
    kept, good = first, first.resize
    ratio = _size_ratio(run, first)
    if ratio is None or first.strategy not in ("paper", "envelope"):
        return first
    scale = good / ratio
    for _ in range(RESIZE_TRIES):
        limit = run.options.time_limit
        if _size_ratio(run, kept) <= FACE_SLACK or (limit is not None and run.watch.total() >= limit):
            break
        run.say(f"the cage has {_size_ratio(run, kept):.2f} times the size asked for: the {kept.strategy} start "
                f"again at {scale:.2f} times its target")
        again = Attempt(kept.strategy, tries=kept.tries, last=True, resize=scale)  # step 3 with its full patience
        _attempt(run, again)
        report.attempts.append(again.summary())
        if not again.check.valid:
            scale = 0.5 * (scale + good)
            continue
        good = scale
        if abs(_size_ratio(run, again) - 1.0) < abs(_size_ratio(run, kept) - 1.0):
            kept = again
        scale = good / _size_ratio(run, again)
    return kept


@dataclass
class Attempt:
    """One start taken through steps 2-4 and verification, filled in as it goes.

    ``strategy`` is the start, ``tries`` the envelope attempts before this one, ``last`` says no
    start comes after it. The rest is its result: the cage, the report's records of the steps
    (``initial_cage``, ``resolve``, ``tighten``), why it stopped, the verification (``check``) and
    its seconds per stage (``watch``).
    """

    strategy: str
    tries: int = 0
    last: bool = True
    V: np.ndarray | None = None
    F: np.ndarray | None = None
    initial_cage: dict = field(default_factory=dict)
    resolve: dict = field(default_factory=dict)
    tighten: dict = field(default_factory=dict)
    stopped: Stop = field(default_factory=lambda: Stop(StopKind.DONE))
    check: object = None  # Verification
    watch: Stopwatch = field(default_factory=Stopwatch)
    out_of_time: bool = False  # the time limit was found spent: the cage is left unverified
    unhugged: tuple | None = None  # the cage before step 5, taken where the hugged one fails
    resize: float = 1.0  # the start's target over the one asked for (:func:`_resized`)

    def problem_count(self) -> int:
        return sum(v for v in self.check.counts.values()
                   if isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v > 0)

    def summary(self) -> dict:
        return {"strategy": self.strategy, "valid": self.check.valid, "vertices": len(self.V), "faces": len(self.F),
                "stopped": str(self.stopped), "problems": self.check.problems(),
                "seconds": {k: round(v, 4) for k, v in self.watch.seconds.items()},
                **({"resized": round(self.resize, 4)} if self.resize != 1.0 else {})}


def _attempt(run: Run, attempt: Attempt) -> None:
    """Make a cage from one start and verify it, into ``attempt``; its seconds are added to the run's."""
    mine, start = attempt.watch, attempt.strategy
    with mine.stage("start"):
        attempt.V, attempt.F, started = _start(run, attempt)
    attempt.initial_cage = {**started.record, "vertices": len(attempt.V), "faces": len(attempt.F)}
    stop = started.stop()
    if stop is not None:  # an unusable start, or the hull: a cage by construction, no steps 2-4
        attempt.stopped = stop
    elif start != "hull" and not _out_of_time(run, attempt, "step 2"):
        _steps(run, attempt)
    # the hull's shrinking keeps to the limit itself: its cage is verified however long that took
    if attempt.out_of_time or (start != "hull" and _out_of_time(run, attempt, "verification")):
        attempt.check = unverified(attempt.V, attempt.F, run.model_V)
    else:
        with mine.stage("verify"):
            run.say("verifying")
            attempt.check = verify_cage(attempt.V, attempt.F, run.model_V, run.model_F, run.model, run.facts)
            if not attempt.check.valid and attempt.unhugged is not None:  # step 5 made it worse: undone
                attempt.tighten["hug"]["taken_back"] = attempt.check.problems()
                attempt.V, attempt.F = attempt.unhugged
                attempt.check = verify_cage(attempt.V, attempt.F, run.model_V, run.model_F, run.model, run.facts)
    attempt.F = np.asarray(attempt.F, dtype=np.int64)
    if start == "envelope":  # the start is the shell, then its decimation
        mine.seconds["envelope"] = attempt.initial_cage["envelope"]["seconds"]
        mine.seconds["start"] -= mine.seconds["envelope"]
    for name, seconds in mine.seconds.items():
        key = name if name != "start" else ("decimate" if start in ("paper", "envelope") else start)
        run.watch.seconds[key] = run.watch.seconds.get(key, 0.0) + seconds


def _steps(run: Run, attempt: Attempt) -> None:
    """Steps 2-4 on the attempt's initial cage: offset (and sliver repair), resolve, tighten.

    Where a later start exists, an offset cage of ``HOPELESS_MIN_FACES`` faces or more that crosses
    the model on more than ``HOPELESS_CROSSING`` of them is given up before step 3 (a decimation
    that lost the model's shape).
    """
    o, mine, initial = run.options, attempt.watch, attempt.initial_cage
    V, F = attempt.V, attempt.F
    with mine.stage("offset"):
        V = _offset(V, F, initial, o.weights, o.offset, run.diag)
        if o.offset:  # a cage taken as it is is not re-meshed either
            V, F, initial["sliver_repair"] = remove_slivers(V, F)
    attempt.V, attempt.F = V, F
    hopeless = None if attempt.last else _hopeless(len(F), lambda: int((faces_hitting(run.model, V, F) >= 0).sum()))
    if hopeless is not None:  # else step 3's own first test is the only one
        attempt.stopped = hopeless
        return
    with mine.stage("resolve"):
        run.say(f"resolving intersections of a {len(V)}-vertex cage")
        left = None if o.time_limit is None else max(0.0, o.time_limit - run.watch.total() - mine.total())
        options = ResolveOptions(**{**run.resolve.__dict__, "time_limit": left})
        if not attempt.last:  # a stalled step 3 is given up early when another start can still be tried
            options.patience = min(options.patience, SHORT_PATIENCE)
        V, F, resolved = resolve_intersections(V, F, run.model, options, progress=run.say)
    attempt.stopped, attempt.resolve = resolved.stopped, resolved.as_dict()
    if o.tighten and resolved.stopped.done and not _out_of_time(run, attempt, "step 4"):
        V, F = _tighten(run, attempt, V, F)
    if o.offset and attempt.stopped.done and (smallest_angles(V, F) < MIN_ANGLE_DEGREES).any() \
            and not _out_of_time(run, attempt, "the second sliver repair"):
        with mine.stage("resolve"):  # slivers the first repair could not remove: repair, then step 3 again
            V, F, initial["sliver_repair_again"] = _repair_again(V, F, run.model, run.resolve)
    attempt.V, attempt.F = V, F


def _hopeless(faces: int, crossing) -> Stop | None:
    """Why an offset cage of ``faces`` faces is given up before step 3 (None: it is not): it has
    ``HOPELESS_MIN_FACES`` faces or more and more than ``HOPELESS_CROSSING`` of them cross the model
    (``crossing()`` counts them, asked only from that size up)."""
    if faces < HOPELESS_MIN_FACES:
        return None
    count = crossing()
    if count <= HOPELESS_CROSSING * faces:
        return None
    return Stop(StopKind.HOPELESS, f"the offset cage crosses the model on {count} of {faces} faces")


def _tighten(run: Run, attempt: Attempt, V, F):
    """Step 4 on a cage that step 3 finished: its outlying vertices pulled in and, for an envelope
    cage, every vertex pulled in to the paper's distance; the record goes into ``attempt.tighten``."""
    mine, initial = attempt.watch, attempt.initial_cage
    with mine.stage("tighten"):
        V, F, tightened = tighten_outliers(V, F, run.model)
    tightened["median_clearance"] /= run.diag
    if tightened["moved"]:
        run.say(f"pulled in {tightened['moved']} of {tightened['outliers']} outlying vertices")
    if "clearance" in initial and run.options.offset and not _out_of_time(run, attempt, "the envelope's pull"):
        with mine.stage("tighten"):
            V, F, tightened["envelope"] = tighten_envelope(V, F, run.model, initial["paper_distance"] * run.diag)
        tightened["envelope"]["distance"] /= run.diag
        run.say(f"pulled {tightened['envelope']['moved']} envelope cage vertices in to the paper's distance")
        if not _out_of_time(run, attempt, "the envelope's deepening"):
            with mine.stage("tighten"):
                V, F, tightened["deepen"] = deepen_envelope(V, F, run.model, run.model_V,
                                                            initial["paper_distance"] * run.diag)
            if tightened["deepen"]["kept"]:
                run.say(f"split {tightened['deepen']['kept']} envelope cage faces over the model's concavities")
    attempt.tighten = tightened
    if "paper_distance" in initial and run.options.offset and not _out_of_time(run, attempt, "step 5"):
        attempt.unhugged = (V, F)
        with mine.stage("hug"):
            target = initial.get("target_faces")  # the splits' budget: the size asked for, however resized
            target = None if target is None else target / attempt.resize
            V, F, hugged = hug_cage(V, F, run.model, run.model_V, initial["paper_distance"] * run.diag, run.clearance,
                                    max_faces=None if target is None else int(FACE_SLACK * target),
                                    weights=run.options.weights, flips=run.flips)
        tightened["hug"] = {**hugged, "aim": hugged["aim"] / run.diag,
                            "clearance": None if run.clearance is None else run.clearance / run.diag}
        run.say(f"shrank the cage onto the model: {hugged['moved']} moves, {hugged['splits']} faces split")
    return V, F


def _out_of_time(run: Run, attempt: Attempt, before: str) -> bool:
    """Whether the run's time limit is spent (the run's seconds and this attempt's); if so the
    attempt stops before the stage ``before`` (said in ``attempt.stopped``)."""
    limit = run.options.time_limit
    if not spent(limit, run.watch.total() + attempt.watch.total()):
        return False
    if attempt.stopped.done:
        attempt.stopped = time_stop(limit, before)
    attempt.out_of_time = True
    run.say(f"time limit of {limit:g} s reached before {before}")
    return True


def _repair_again(V, F, model, options: ResolveOptions):
    """Sliver repair on a finished cage, then step 3 on what it disturbed; the cage as it was if
    step 3 cannot finish."""
    V2, F2, record = remove_slivers(V, F)
    V2, F2, resolved = resolve_intersections(V2, F2, model, options)
    record["resolve"] = str(resolved.stopped)
    if not resolved.stopped.done:
        return V, F, record
    return V2, F2, record


def _start(run: Run, attempt: Attempt) -> tuple[np.ndarray, np.ndarray, StartRecord]:
    """The initial cage ``(V, F, record)`` of the attempt's start."""
    o, say, start = run.options, run.say, attempt.strategy
    if start == "given":
        return run.given[0], run.given[1], StartRecord({"source": "given", "target": None})
    vertices, faces = o.target_vertices, o.faces
    target = {"target": vertices if vertices is not None else faces,
              "target_kind": "vertices" if vertices is not None else "faces"}
    if attempt.resize != 1.0:  # a smaller start, for a cage that came out over the size asked for
        vertices, faces = (None if n is None else max(4, round(n * attempt.resize)) for n in (vertices, faces))
        target["resized"] = round(attempt.resize, 4)
    if start == "paper":
        say(f"decimating {len(run.model_F)} faces to the target")
        V, F, record = paper_start(run.model_V, run.model_F, vertices, faces, decimator=o.decimator)
    elif start == "envelope":
        say("building the envelope of the model" + (f" (try {attempt.tries + 1})" if attempt.tries else ""))
        V, F, record = envelope_start(run.model, run.model_V, run.model_F, vertices, faces, attempt.tries,
                                      run.shells, decimator=o.decimator, area=run.area)
    else:
        say("shrink-wrapping the convex hull")
        limit = HULL_SECONDS if o.time_limit is None else max(o.time_limit - run.watch.total(), 0.0)
        V, F, record = shrinkwrap_cage(run.model_V, run.model_F, run.model, run.size, time_limit=limit)
        record["source"] = record.pop("strategy")
    return V, F, StartRecord.read({**target, **record})


def _offset(V, F, initial: dict, weights, offset: bool, diag: float) -> np.ndarray:
    """Step 2, and the pull-back of offsets that cross; the envelope's clearance counts towards
    the paper's distance (the envelope already stands that far from the model). The offset's
    record goes into ``initial``."""
    if not offset:
        initial.update(mean_offset=0.0, offsets_pulled_back=0)
        return V
    offset_V, normals, distance = offset_cage(V, F, weights)
    if "clearance" in initial:
        offset_V = shorten_offsets(V, normals, distance, initial["clearance"] * diag)
    V_out, pulled_back = untangle(V, offset_V, F)
    moved = np.linalg.norm(V_out - V, axis=1)
    initial.update(mean_offset=float(moved.mean() / diag), offsets_pulled_back=pulled_back,
                   paper_distance=float(np.median(distance) / diag))
    return V_out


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
        if kept.out_of_time:  # its only attempt, unverified
            report.status = out_of_time_status(report.options.get("time_limit"), str(kept.stopped), kept.strategy,
                                               kept.last)
        else:
            report.status = f"no start gave a valid cage; tried {tried}"
        report.remaining = _locations(kept.V, kept.F, model_V, check.details)


def _locations(V, F, model_V, details) -> dict:
    """Where the problems are: face indices and centroids, vertex indices and positions (capped)."""
    out = {}
    for key in ("intersecting_faces", "self_intersecting_faces"):
        idx = details[key][:MAX_REPORTED_LOCATIONS]
        out[key] = {"count": len(details[key]), "faces": idx, "centroids": V[F[idx]].mean(axis=1)}
    idx = details["outside_vertices"][:MAX_REPORTED_LOCATIONS]
    out["model_vertices_outside"] = {"count": len(details["outside_vertices"]), "vertices": idx,
                                     "positions": model_V[idx]}
    return out
