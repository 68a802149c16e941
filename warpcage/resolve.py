"""Step 3: remove the intersections of the cage with the model, locally and iteratively.

Each iteration:

1. *detect* what is wrong, re-testing only faces and vertices that changed: cage faces that
   intersect the model (against the model's static BVH) and cage vertices inside the model;
2. *classify*: a bad face with a cage edge crossing the model is the paper's edge case (split the
   edge's two faces into four), one only pierced by the model is the face case (split it into
   three); a vertex inside the model, or the vertices of a face whose split failed, get a move;
3. *choose* fans that share no vertex (a Luby independent set, vectorised), so their edits commute;
4. *evaluate* every candidate apex position of every fan in one kernel launch: ``max_steps`` steps
   along up to three directions (the fan's normal as in the paper, away from the nearest model
   point, and their mean), against the model and the rest of the cage;
5. *apply* the first candidate that is clear, or the one that shrinks the intersecting area most;
   fans whose new faces meet another edit of the same iteration are undone.

It stops when nothing is left, when an iteration changes nothing, or at the user's budgets (
iterations, cage growth, time).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import warp as wp

from .device import DeviceCage, DeviceMesh, device_cage, vec3i_array
from .geometry import bbox_diagonal
from .kernels.intersect import APEX_INSIDE, FOLDS, HITS_CAGE, HITS_MODEL, ApexCandidates, FanArrays, evaluate_fans
from .launch import MIN_COSTLY_ROWS_PER_CHUNK, launch_rows
from .options import DEFAULTS
from .queries import cage_self_hits, faces_hitting, nearest_on, segments_hitting
from .topology import Fans, apply_fans, concat_fans, edge_split_fans, face_split_fans, unique_edges, vertex_move_fans
from .transfers import TransferLog, download, upload_together

NUM_DIRECTIONS = 4
MAX_FAILURES = 6  # failed attempts after which a face is refined instead
MAX_DEPTH = 3  # refinements of a face's lineage before it is given up
TOUCH_TOLERANCE = 1e-6  # a cage vertex this close to the model (times the cage's size) counts as inside
FOLD_COS = -0.95  # a new triangle whose normal has at most this cosine with its outer neighbour's is folded
NO_PROGRESS_ITERATIONS = 15  # stop when the problem count has not reached a new low for this long


@dataclass
class ResolveOptions:
    """Budgets and step settings of step 3; the defaults are those of :data:`warpcage.options.OPTIONS`.

    max_steps : push steps tried per correction (each a quarter of the fan's mean edge length).
    max_iterations : iterations of detect / choose / apply.
    max_growth : stop when the cage has this many times its initial faces.
    time_limit : seconds, or None.
    patience : stop when the problem count has not reached a new low for this many iterations.
    """

    max_steps: int = DEFAULTS["max_steps"]
    max_iterations: int = DEFAULTS["max_iterations"]
    max_growth: float = DEFAULTS["max_growth"]
    time_limit: float | None = DEFAULTS["time_limit"]
    patience: int = NO_PROGRESS_ITERATIONS


class StopKind(Enum):
    """Why step 3 stopped (the value is the report's text), or why an attempt ended before it."""

    DONE = "done"
    ITERATIONS = "iteration budget"
    GROWTH = "cage growth limit"
    TIME = "time limit"
    STALLED = "no correction succeeds"
    NO_PROGRESS = "no progress"
    NOTHING_TO_TRY = "no correction left to try"
    UNUSABLE_START = "the start is not a closed manifold"  # step 1 gave no cage to work on
    HOPELESS = "the offset cage crosses the model"  # given up before step 3 (a later start is left)


@dataclass(frozen=True)
class Stop:
    """A reason to stop: its kind, and the message the report shows (the kind's text unless given).

    ``stop.done`` says step 3 finished; ``str(stop)`` is the message.
    """

    kind: StopKind
    message: str = ""

    def __post_init__(self):
        if not self.message:
            object.__setattr__(self, "message", self.kind.value)

    @property
    def done(self) -> bool:
        return self.kind is StopKind.DONE

    def __str__(self) -> str:
        return self.message


@dataclass
class ResolveRecord:
    """What step 3 did; ``as_dict()`` is the report's ``resolve`` (``stopped`` as its message)."""

    iterations: int = 0
    edge_splits: int = 0
    face_splits: int = 0
    vertex_moves: int = 0
    partial_corrections: int = 0
    refinements: int = 0
    undone: int = 0
    stopped: Stop | None = None
    remaining_faces: int = 0
    remaining_self_intersections: int = 0
    remaining_inside_vertices: int = 0
    initial_bad_faces: int = -1
    initial_inside_vertices: int = -1
    initial_self_intersections: int = -1
    seconds: dict = field(default_factory=lambda: {"detect": 0.0, "evaluate": 0.0, "apply": 0.0})
    transfers: dict = field(default_factory=dict)  # uploads, downloads, BVH builds: start, per iteration, total

    def as_dict(self) -> dict:
        return {**self.__dict__, "stopped": "" if self.stopped is None else str(self.stopped)}


@dataclass
class ResolveState:
    """What step 3 carries from one iteration to the next.

    ``cage`` is the cage now (on the device, with its host copies); per cage face, ``face_hit`` and
    ``self_hit`` (>= 0: the face meets the model, the cage), ``failures`` (failed corrections) and
    ``depth`` (refinements of its lineage); per cage vertex, ``inside`` (inside or touching the
    model). ``touch`` is the distance that counts as touching, ``face_limit`` the growth budget in
    faces, ``began`` the clock at the start; ``stalled`` counts the iterations in a row that changed
    nothing, and ``fewest`` is the fewest problems seen, first at iteration ``fewest_at``.
    """

    cage: DeviceCage
    face_hit: np.ndarray
    self_hit: np.ndarray
    inside: np.ndarray
    failures: np.ndarray
    depth: np.ndarray
    touch: float
    face_limit: int
    began: float
    stalled: int = 0
    fewest: float = np.inf
    fewest_at: int = 0

    def problems(self) -> int:
        """Faces meeting the model, faces meeting the cage and vertices inside the model."""
        return int((self.face_hit >= 0).sum() + (self.self_hit >= 0).sum() + self.inside.sum())

    def note_problems(self, iteration: int) -> None:
        """Remember the problem count of ``iteration`` if it is a new low."""
        problems = self.problems()
        if problems < self.fewest:
            self.fewest, self.fewest_at = problems, iteration


# Why step 3 stops: each test looks at the state, the options and the iterations begun, and gives a
# Stop or None. Those of BEFORE_ITERATION come before an iteration is counted, those of
# IN_ITERATION after (and NOTHING_TO_TRY when an iteration finds no fan to try).
def _nothing_left(state: ResolveState, options: ResolveOptions, iterations: int) -> Stop | None:
    return Stop(StopKind.DONE) if state.problems() == 0 else None


def _out_of_iterations(state: ResolveState, options: ResolveOptions, iterations: int) -> Stop | None:
    return Stop(StopKind.ITERATIONS) if iterations >= options.max_iterations else None


def _grown(state: ResolveState, options: ResolveOptions, iterations: int) -> Stop | None:
    return Stop(StopKind.GROWTH) if len(state.cage.F) >= state.face_limit else None


def _out_of_time(state: ResolveState, options: ResolveOptions, iterations: int) -> Stop | None:
    limit = options.time_limit
    return Stop(StopKind.TIME) if limit is not None and time.perf_counter() - state.began > limit else None


def _stalled(state: ResolveState, options: ResolveOptions, iterations: int) -> Stop | None:
    return Stop(StopKind.STALLED) if state.stalled > 2 * MAX_FAILURES + 2 else None


def _no_progress(state: ResolveState, options: ResolveOptions, iterations: int) -> Stop | None:
    if iterations - state.fewest_at <= options.patience:
        return None
    return Stop(StopKind.NO_PROGRESS, f"no progress in {options.patience} iterations")


BEFORE_ITERATION = (_nothing_left, _out_of_iterations, _grown, _out_of_time)
IN_ITERATION = (_stalled, _no_progress)


def _first_stop(tests, state: ResolveState, options: ResolveOptions, iterations: int) -> Stop | None:
    """The stop of the first of ``tests`` that stops, or None."""
    for test in tests:
        stop = test(state, options, iterations)
        if stop is not None:
            return stop
    return None


def resolve_intersections(V, F, model: DeviceMesh, options: ResolveOptions | None = None, progress=None):
    """Make the cage ``(V, F)`` free of intersections with ``model`` by local splits and moves.

    Each iteration queries one :class:`~warpcage.device.DeviceCage`: the cage uploaded once, with
    one BVH, connectivity and normals shared by every query; only query results come back, and the
    splits are made on the host.

    Parameters
    ----------
    V : (n, 3) float array or ``wp.array`` of ``wp.vec3d`` on the current device, offset cage vertices
    F : (m, 3) int array or ``wp.array`` of ``wp.vec3i``, cage faces (closed, outward)
    model : DeviceMesh built with ``winding=True``
    options : ResolveOptions
    progress : callable(str) or None, told one line per iteration

    Returns
    -------
    V : (n', 3) float64 array, or ``wp.array`` of ``wp.vec3d`` when ``V`` was one
    F : (m', 3) int64 array, or ``wp.array`` of ``wp.vec3i`` when ``F`` was one
    record : ResolveRecord, with the transfers between host and device in ``transfers``
    """
    options = options or ResolveOptions()
    record = ResolveRecord()
    transfers = TransferLog()
    state = _first_state(V, F, model, options, record)
    transfers.start()
    rng = np.random.default_rng(0)
    while True:
        record.stopped = _first_stop(BEFORE_ITERATION, state, options, record.iterations)
        if record.stopped is not None:
            break
        record.iterations += 1
        state.note_problems(record.iterations)
        record.stopped = _first_stop(IN_ITERATION, state, options, record.iterations)
        if record.stopped is not None:
            break
        if not _iterate(state, model, options, record, rng):
            record.stopped = Stop(StopKind.NOTHING_TO_TRY)
            break
        transfers.iteration()
        if progress is not None:
            progress(
                f"iteration {record.iterations}: {int((state.face_hit >= 0).sum())} intersecting faces, "
                f"{int(state.inside.sum())} vertices inside, cage {len(state.cage.V)} vertices / "
                f"{len(state.cage.F)} faces"
            )

    record.remaining_faces = int((state.face_hit >= 0).sum())
    record.remaining_self_intersections = int((state.self_hit >= 0).sum())
    record.remaining_inside_vertices = int(state.inside.sum())
    record.transfers = transfers.as_dict()
    if isinstance(V, wp.array):
        return state.cage.points, state.cage.tris, record
    return state.cage.V, state.cage.F, record


def _first_state(V, F, model: DeviceMesh, options: ResolveOptions, record: ResolveRecord) -> ResolveState:
    """The cage on the device and everything detected on it from scratch; the counts go into ``record``."""
    began = tic = time.perf_counter()
    cage = device_cage(V, F, model.device)
    face_limit = int(options.max_growth * len(cage.F))
    face_hit = faces_hitting(model, None, None, points=cage.points, tris=cage.tris)
    self_hit = cage_self_hits(cage)
    touch = TOUCH_TOLERANCE * bbox_diagonal(cage.V)
    inside = _inside_or_touching(model, cage.V, touch, cage.points)
    failures = np.zeros(len(cage.F), dtype=np.int64)
    depth = np.zeros(len(cage.F), dtype=np.int64)
    record.seconds["detect"] += time.perf_counter() - tic
    record.initial_bad_faces = int((face_hit >= 0).sum())
    record.initial_inside_vertices = int(inside.sum())
    record.initial_self_intersections = int((self_hit >= 0).sum())
    return ResolveState(cage, face_hit, self_hit, inside, failures, depth, touch, face_limit, began)


def _iterate(state: ResolveState, model: DeviceMesh, options: ResolveOptions, record: ResolveRecord, rng) -> bool:
    """One iteration on ``state``, in place: propose fans for the problems, choose independent ones,
    evaluate their candidates, apply those that are clear of each other, and re-detect what they
    changed. False where there was no fan to propose (nothing is changed then)."""
    face_bad = state.face_hit >= 0
    retry = state.failures < MAX_FAILURES
    model_bad = np.flatnonzero(face_bad & retry)
    self_bad = np.flatnonzero((state.self_hit >= 0) & retry)
    to_refine = np.flatnonzero(face_bad & ~retry & (state.depth < MAX_DEPTH))
    cage = state.cage
    tic = time.perf_counter()
    fans, rank = _propose(cage, model_bad, self_bad, to_refine, state.inside, state.failures, model)
    record.seconds["detect"] += time.perf_counter() - tic
    if len(fans) == 0:
        return False
    chosen = independent_fans(fans, rank, len(cage.V), rng)
    fans, rank = fans.subset(chosen), rank[chosen]

    tic = time.perf_counter()
    forced = rank != 1
    apex, accepted, partial = _evaluate(cage, fans, model, options.max_steps, face_bad | (state.self_hit >= 0), forced)
    record.seconds["evaluate"] += time.perf_counter() - tic

    tic = time.perf_counter()
    tried_faces = fans.replaced
    fans, apex, partial, forced = (fans.subset(np.flatnonzero(accepted)), apex[accepted], partial[accepted],
                                   forced[accepted])
    applied, new_cage, created = applicable_fans(cage, fans, apex, record)
    fans, partial, forced = fans.subset(applied), partial[applied] & ~forced[applied], forced[applied]
    _carry_over(state, fans, tried_faces, partial, forced, created)
    record.seconds["apply"] += time.perf_counter() - tic

    tic = time.perf_counter()
    if len(fans):
        state.inside = np.concatenate([state.inside, np.zeros(len(new_cage.V) - len(cage.V), dtype=bool)])
        _detect_changed(new_cage, np.flatnonzero(created), model, state.touch, state.face_hit, state.self_hit,
                        state.inside)
    state.cage = new_cage
    record.seconds["detect"] += time.perf_counter() - tic

    kinds = np.bincount(fans.kind, minlength=3)
    record.vertex_moves += int(kinds[0])
    record.edge_splits += int(kinds[1])
    record.face_splits += int(kinds[2])
    record.partial_corrections += int(partial.sum())
    record.refinements += int(forced.sum())
    state.stalled = 0 if len(fans) else state.stalled + 1
    return True


def _carry_over(state: ResolveState, fans: Fans, tried_faces: np.ndarray, partial: np.ndarray, forced: np.ndarray,
                created: np.ndarray) -> None:
    """The per-face arrays of ``state`` for the cage with ``fans`` applied: the kept faces keep
    theirs (failures: one more on the faces of failed attempts), the faces the fans create inherit
    (:func:`_inherited`) or start untested (``face_hit`` and ``self_hit`` -1 until re-detected)."""
    keep = np.ones(len(state.cage.F), dtype=bool)
    keep[fans.replaced] = False
    # failures follow faces: kept faces keep theirs, faces of failed attempts count one more
    failed = np.zeros(len(state.cage.F), dtype=bool)
    failed[tried_faces] = True
    state.failures = np.concatenate([(state.failures + failed)[keep],
                                     _inherited(fans, np.where(partial, 1, np.where(forced, -1, 0)), state.failures)])
    state.depth = np.concatenate([state.depth[keep], _inherited(fans, forced.astype(np.int64), state.depth)])
    state.face_hit = np.concatenate([state.face_hit[keep], np.full(int(created.sum()), -1)])
    state.self_hit = np.concatenate([state.self_hit[keep], np.full(int(created.sum()), -1)])


def _detect_changed(cage: DeviceCage, created: np.ndarray, model: DeviceMesh, touch: float,
                    face_hit: np.ndarray, self_hit: np.ndarray, inside: np.ndarray) -> None:
    """Re-test, in place, what the applied fans changed: their faces against the model, the faces
    still marked as self-intersecting against the cage, and the vertices of the new faces."""
    face_hit[created] = faces_hitting(model, None, None, points=cage.points, tris=_created_tris(cage, created))
    # created faces are clear of the cage (checked on apply), so only old pairs can be left
    still = np.flatnonzero(self_hit >= 0)
    self_hit[still] = cage_self_hits(cage, still)
    moved = np.unique(cage.F[created].reshape(-1))
    inside[moved] = _inside_or_touching(model, cage.V[moved], touch)


def _propose(cage: DeviceCage, model_bad, self_bad, to_refine, inside, failures, model) -> tuple[Fans, np.ndarray]:
    """Candidate fans for the current problems and their priority class: 0 moves of vertices inside
    the model, 1 ordinary corrections, 2 refinements (lower goes first).

    Faces alternate between the paper's split (even failure counts) and moving their vertices (odd
    counts); self-intersecting faces and vertices inside the model always get moves. A face that
    failed ``MAX_FAILURES`` times is refined: split into three at its best apex even if that does not
    clear it, so that the next corrections work at a finer scale.
    """
    V, F = cage.V, cage.F
    split_turn = failures[model_bad] % 2 == 0
    to_split = model_bad[split_turn]
    edge_fans = face_fans = None
    if len(to_split):
        edges = unique_edges(F[to_split])
        crossing = segments_hitting(model, cage.points, edges) >= 0
        # an edge with an end inside the model cannot be fixed by splitting it: move the end first
        crossing &= ~inside[edges].any(axis=1)
        edge_fans = edge_split_fans(V, F, cage.half, edges[crossing])
        face_edges = np.sort(np.stack([F[to_split][:, [0, 1]], F[to_split][:, [1, 2]], F[to_split][:, [2, 0]]], 1),
                             axis=2)
        has_crossing = _rows_in(face_edges.reshape(-1, 2), edges[crossing]).reshape(-1, 3).any(axis=1)
        has_inside = inside[F[to_split]].any(axis=1)
        face_fans = face_split_fans(V, F, to_split[~has_crossing & ~has_inside])
    inside_vertices = np.flatnonzero(inside)
    to_move = np.concatenate([model_bad[~split_turn], self_bad])
    move_vertices = np.setdiff1d(np.unique(F[to_move].reshape(-1)), inside_vertices)
    parts = [
        (vertex_move_fans(V, F, inside_vertices), 0),
        (edge_fans, 1),
        (face_fans, 1),
        (vertex_move_fans(V, F, move_vertices), 1),
        (face_split_fans(V, F, to_refine), 2),
    ]
    parts = [(p, r) for p, r in parts if p is not None and len(p)]
    if not parts:
        return vertex_move_fans(V, F, np.zeros(0, dtype=np.int64)), np.zeros(0)
    fans = concat_fans(*[p for p, _ in parts])
    rank = np.concatenate([np.full(len(p), r) for p, r in parts])
    return fans, rank


def _inherited(fans: Fans, increment: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """A per-face count for the faces the fans create: the worst count of the fan's replaced faces
    plus ``increment`` per fan; a negative increment starts afresh at 0.

    Partial fixes carry failures on (+1) so that chains of them end; clear fixes and refinements
    start afresh, while refinements count one more level of depth.
    """
    fan_of_replaced = np.repeat(np.arange(len(fans)), np.diff(fans.replaced_offsets))
    worst = np.zeros(len(fans), dtype=np.int64)
    np.maximum.at(worst, fan_of_replaced, counts[fans.replaced])
    per_fan = np.where(increment < 0, 0, np.where(increment > 0, worst + increment, 0))
    return np.repeat(per_fan, np.diff(fans.pair_offsets))


def _created_tris(cage: DeviceCage, created: np.ndarray) -> wp.array:
    """The device faces ``created`` (ascending indices) of ``cage``: the tail of its faces, where
    :func:`~warpcage.topology.apply_fans` puts the faces it makes, as a view (nothing uploaded;
    the queries that take it read faces by vertex, not by face index)."""
    first = len(cage.F) - len(created)
    if len(created) and created[0] != first:  # not the tail: a copy of the faces asked for
        return vec3i_array(cage.F[created])
    return cage.tris[first:]


def _inside_or_touching(model: DeviceMesh, points: np.ndarray, tolerance: float,
                        on_device: wp.array | None = None) -> np.ndarray:
    """Cage vertices ``points`` (k, 3) inside the model, or on it: both need moving before any split
    can help. ``on_device`` is their copy on the device, if there is one."""
    nearest, _, inside = nearest_on(model, points if on_device is None else on_device, with_sign=True, normals=False)
    return inside | (np.linalg.norm(points - nearest, axis=1) <= tolerance)


def _rows_in(rows: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Which rows of ``rows`` (k, 2) are rows of ``table`` (t, 2)."""
    if len(table) == 0:
        return np.zeros(len(rows), dtype=bool)
    base = int(max(rows.max(initial=0), table.max(initial=0))) + 1
    keys = rows[:, 0].astype(np.int64) * base + rows[:, 1]
    return np.isin(keys, table[:, 0].astype(np.int64) * base + table[:, 1])


def independent_fans(fans: Fans, rank: np.ndarray, num_vertices: int, rng) -> np.ndarray:
    """Fans that share no vertex, by rounds of Luby's rule: a fan is taken when its priority is the
    highest among the fans it shares a vertex with. Lower ``rank`` classes go first."""
    fan_of, vert = fans.vertices()
    priority = -rank * 4.0 + rng.random(len(fans))
    alive = np.ones(len(fans), dtype=bool)
    taken = np.zeros(len(fans), dtype=bool)
    blocked = np.zeros(num_vertices, dtype=bool)
    for _ in range(8):
        live = alive[fan_of]
        best = np.full(num_vertices, -np.inf)
        np.maximum.at(best, vert[live], priority[fan_of[live]])
        is_best = np.ones(len(fans), dtype=bool)
        np.logical_and.at(is_best, fan_of, best[vert] == priority[fan_of])
        new = alive & is_best
        if not new.any():
            break
        taken |= new
        blocked[vert[new[fan_of]]] = True
        touches = np.zeros(len(fans), dtype=bool)
        np.logical_or.at(touches, fan_of, blocked[vert])
        alive &= ~touches
    return np.flatnonzero(taken)


def _evaluate(cage: DeviceCage, fans: Fans, model: DeviceMesh, num_steps: int, is_bad: np.ndarray, forced: np.ndarray):
    """Choose an apex per fan. Returns apex positions (s, 3), accepted and partial masks (s,).

    ``forced`` fans (moves of vertices inside or on the model, and refinements) are accepted at
    their best usable candidate even when it does not shrink the intersecting area: getting the
    vertex out, or the face smaller, is their progress."""
    s, V = len(fans), cage.V
    normals, areas = cage.normals
    fan_of_pair = np.repeat(np.arange(s), np.diff(fans.pair_offsets))
    fan_of_replaced = np.repeat(np.arange(s), np.diff(fans.replaced_offsets))

    # direction 0: the paper's normal (area-weighted over the replaced faces)
    n0 = np.zeros((s, 3))
    np.add.at(n0, fan_of_replaced, normals[fans.replaced] * areas[fans.replaced, None])
    n0 = _unit(n0)
    # direction 1: away from the nearest model point (from that point when the start is inside)
    nearest, model_normal, start_inside = nearest_on(model, fans.start, with_sign=True)
    away = fans.start - nearest
    away_len = np.linalg.norm(away, axis=1)
    n1 = _unit(np.where((start_inside | (away_len < 1e-12))[:, None], model_normal, away))
    start1 = np.where(start_inside[:, None], nearest, fans.start)
    n2 = _unit(n0 + n1)
    n2 = np.where((np.linalg.norm(n0 + n1, axis=1) < 1e-6)[:, None], n0, n2)
    edge_len = np.linalg.norm(V[fans.pairs[:, 1]] - V[fans.pairs[:, 0]], axis=1)
    pair_count = np.maximum(np.diff(fans.pair_offsets), 1)
    step = np.bincount(fan_of_pair, weights=edge_len, minlength=s) / pair_count / 4.0
    # direction 3: towards the centre of the fan's ring, reached at the last step (untangles folds;
    # for splits the apex starts there, so this is the normal again)
    ring_centre = np.stack([np.bincount(fan_of_pair, weights=V[fans.pairs[:, 0], j], minlength=s)
                            for j in range(3)], 1) / pair_count[:, None]
    n3 = (ring_centre - fans.start) / (num_steps * step)[:, None]
    n3 = np.where((fans.apex_vertex >= 0)[:, None], n3, n0)
    starts = np.stack([fans.start, start1, start1, fans.start], axis=1).reshape(-1, 3)
    dirs = np.stack([n0, n1, n2, n3], axis=1).reshape(-1, 3)

    hits_model, bad_area, usable = test_candidates(cage, fans, starts, dirs, step, num_steps, model)
    clear = usable & ~hits_model
    has_clear = clear.any(axis=1)
    first_clear = np.argmax(clear, axis=1)
    # otherwise: the usable candidate with the least intersecting area, if it shrinks it enough
    before = np.bincount(fan_of_replaced, weights=areas[fans.replaced] * is_bad[fans.replaced], minlength=s)
    masked_area = np.where(usable, bad_area, np.inf)
    least = np.argmin(masked_area, axis=1)
    shrinks = masked_area[np.arange(s), least] < 0.7 * before
    choice = np.where(has_clear, first_clear, least)
    accepted = has_clear | shrinks | forced
    d, k = np.divmod(choice, num_steps)
    pick = np.arange(s) * NUM_DIRECTIONS + d
    apex = starts[pick] + dirs[pick] * ((k + 1) * step)[:, None]
    # a refinement with no usable push still subdivides the face in its plane
    flat = forced & ~has_clear & ~np.isfinite(masked_area[np.arange(s), least])
    apex[flat] = fans.start[flat]
    return apex, accepted, accepted & ~has_clear


def test_candidates(cage: DeviceCage, fans: Fans, starts, dirs, step, num_steps: int, model: DeviceMesh):
    """Test every candidate apex of every fan in one kernel launch.

    Candidate ``(s, d, k)`` is ``starts[s * D + d] + (k + 1) * step[s] * dirs[s * D + d]`` for ``D``
    directions (``len(starts) // len(fans)``) and ``k < num_steps``. The fans' data goes up in
    two uploads (integers, floats); flags and areas come back.

    Returns
    -------
    hits_model : (s, D * num_steps) bool, a fan triangle intersects the model
    bad_area : (s, D * num_steps) float, the area of those triangles
    usable : (s, D * num_steps) bool, no triangle meets the rest of the cage, folds or degenerates,
        and the apex is outside the model (``hits_model`` and ``bad_area`` are exact where usable)
    """
    s = len(fans)
    num_dirs = len(starts) // max(s, 1)
    count = s * num_dirs * num_steps
    shape = (s, num_dirs * num_steps)
    if count == 0:
        return np.zeros(shape, dtype=bool), np.zeros(shape), np.zeros(shape, dtype=bool)
    normals, _ = cage.normals
    outer = cage.half.face_of(fans.pairs[:, 1], fans.pairs[:, 0])
    outer_normal = np.where((outer >= 0)[:, None], normals[np.maximum(outer, 0)], 0.0)
    fold_cos = _fold_limits(normals, cage.half.face_of(fans.pairs[:, 0], fans.pairs[:, 1]), outer)
    owner = np.full(len(cage.F), -1, dtype=np.int64)
    owner[fans.replaced] = np.repeat(np.arange(s), np.diff(fans.replaced_offsets))
    device = cage.device
    on_device = FanArrays()
    on_device.owner, on_device.apex_id, on_device.offsets, on_device.pairs = upload_together(
        [(owner, wp.int32), (fans.apex_vertex, wp.int32), (fans.pair_offsets, wp.int32), (fans.pairs, wp.vec2i)],
        device)
    candidates = ApexCandidates()
    candidates.start, candidates.dirs, on_device.outer_normal, candidates.step, on_device.fold_cos = upload_together(
        [(starts, wp.vec3d), (dirs, wp.vec3d), (outer_normal, wp.vec3d), (np.broadcast_to(step, (s,)), wp.float64),
         (fold_cos, wp.float64)], device)
    candidates.num_dirs, candidates.num_steps = num_dirs, int(num_steps)
    touch = TOUCH_TOLERANCE * bbox_diagonal(cage.V)
    bad_area = wp.empty(count, dtype=wp.float64, device=device)
    flags = wp.empty(count, dtype=wp.int32, device=device)
    launch_rows(evaluate_fans, count, [model.view, cage.view, on_device, candidates, touch, 0], [bad_area, flags],
                rows=(), first="first_candidate", device=device, min_rows=MIN_COSTLY_ROWS_PER_CHUNK)
    flags = download(flags).reshape(shape)
    usable = (flags & (HITS_CAGE | FOLDS | APEX_INSIDE)) == 0
    return (flags & HITS_MODEL) != 0, download(bad_area).reshape(shape), usable


def _fold_limits(normals: np.ndarray, inner: np.ndarray, outer: np.ndarray) -> np.ndarray:
    """Per fan pair ``(x, y)``: the cosine between a new triangle's normal and its outer neighbour's
    at or below which the triangle counts as folded.

    ``FOLD_COS``, except where the face now holding ``(x, y)`` (``inner``) is already folded over
    ``outer`` (the offset folds thin spikes of decimated CAD parts): that fold is not the edit's
    doing, and judging it would reject every candidate of the fan, so it could never be corrected.
    There the limit is below any cosine; a degenerate triangle still counts.
    """
    valid = (inner >= 0) & (outer >= 0)
    now = np.where(valid, np.einsum("ij,ij->i", normals[np.maximum(inner, 0)], normals[np.maximum(outer, 0)]), 1.0)
    return np.where(now <= FOLD_COS, -2.0, FOLD_COS)


def applicable_fans(cage: DeviceCage, fans: Fans, apex: np.ndarray, record: ResolveRecord):
    """The fans to apply: those whose new faces do not intersect the cage once all are applied
    (each was checked against the old cage only, not against the other edits).

    Returns
    -------
    applied : (a,) int, indices into ``fans``
    cage : DeviceCage, the cage with them applied (``cage`` itself when none is)
    created : (m',) bool over its faces, those the fans made
    """
    keep_fans = np.arange(len(fans))
    for _ in range(4):
        if len(keep_fans) == 0:
            break
        sub = fans.subset(keep_fans)
        V_new, F_new, created = apply_fans(cage.V, cage.F, sub, apex[keep_fans])
        new_cage = device_cage(V_new, F_new, cage.device)
        hits = faces_hitting(new_cage, None, None, skip_shared=True, points=new_cage.points,  # cage_self_hits's test
                             tris=_created_tris(new_cage, np.flatnonzero(created)))
        if not np.any(hits >= 0):
            return keep_fans, new_cage, created
        fan_of_created = np.repeat(np.arange(len(sub)), np.diff(sub.pair_offsets))
        bad_fans = np.unique(fan_of_created[hits >= 0])
        record.undone += len(bad_fans)
        keep_fans = np.delete(keep_fans, bad_fans)
    return np.zeros(0, dtype=np.int64), cage, np.zeros(len(cage.F), dtype=bool)


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=1), 1e-300)[:, None]
