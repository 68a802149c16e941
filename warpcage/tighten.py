"""Pulling cage vertices in towards the model, each move checked before it is made.

Three users: the shrink-wrap fallback shrinks a whole inflated hull onto the model; the main
pipeline pulls in the few vertices of a finished cage that stand much further out than the rest
(``tighten_outliers``); and an envelope cage, which stands at the envelope's clearance plus what
step 3 added, is pulled in towards the paper's distance (``tighten_envelope``). The paper's offset grows
with the local edge length, so a decimated CAD
part with large flat triangles gets bulges several times the cage's typical clearance; pulling those
vertices in to the typical clearance keeps the cage's character (tight or loose) and removes the
bulges.

Each move goes along the straight path from the vertex to ``clearance`` above its nearest model
point; the furthest of ``steps`` evenly spaced positions whose star is clear of the model and of the
rest of the cage (the same test as step 3) is taken. Moves of one batch share no face.

The envelope's pull moves most of the cage's vertices, so it moves them all at once
(:func:`pull_together`): each vertex's candidates are tested with its neighbours where they are,
every vertex goes to its furthest clear one, and the faces whose corners moved together are tested
again, exactly; the vertices of a face that fails go back, until none fails. Its vertices go in
along the cage's own normals (:func:`traced_targets`), not to their nearest model points: the
nearest points of a shell that rounds the model's concavities lie on the ridges around them, so
vertices pulled there would gather on the ridges and leave the concavities spanned by large faces.
"""

from __future__ import annotations

import time

import numpy as np
import warp as wp

from .device import DeviceCage, DeviceMesh, device_cage, moved_cage
from .geometry import bbox_diagonal, smallest_angles, vertex_normals
from .kernels.quality import MIN_ANGLE_DEGREES
from .kernels.tighten import furthest_clear, trace_inward
from .launch import MIN_COSTLY_ROWS_PER_CHUNK, launch_rows
from .quality import DUPLICATE_TOLERANCE, coincident
from .queries import cage_self_hits, faces_hitting, nearest_on
from .resolve import TOUCH_TOLERANCE, independent_fans, test_candidates
from .topology import Fans, vertex_face_csr, vertex_move_fans
from .transfers import TransferLog, download, upload_together

OUTLIER_FACTOR = 3.0  # a vertex this many times the median clearance away from the model is pulled in
OUTLIER_ROUNDS = 1
OUTLIER_STEPS = 8
ENVELOPE_AIM = 0.8  # an envelope cage's vertices are pulled in to this part of the paper's distance ...
ENVELOPE_SLACK = 1.0  # ... those further than this times that aim
ENVELOPE_ROUNDS = 2  # the second round pulls in the vertices whose neighbours held them back in the first
ENVELOPE_STEPS = 6
TRACE_STEPS = 4  # sphere-tracing steps along a vertex's inward normal to its aim
TRACE_REACH = 1.5  # a traced vertex goes at most this many times its distance from the model
MAX_RETESTS = 6  # re-tests of the faces moved together before a round's moves are all undone


def pull_in(V: np.ndarray, F: np.ndarray, model: DeviceMesh, clearance: float, movable: np.ndarray, *,
            rounds: int, steps: int, rng, min_fraction: float = 0.0,
            deadline: float | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """Move the ``movable`` vertices of the cage ``(V, F)`` towards the model.

    Parameters
    ----------
    V : (n, 3) float64 array
    F : (m, 3) int array
    clearance : float
        How far above its nearest model point a vertex aims to end.
    movable : (k,) int array
        Vertices that may move; the others stay where they are.
    rounds, steps : int
        Passes over ``movable``, and positions tested per move.
    min_fraction : float
        Stop early once a round moves fewer than this fraction of ``V``.
    deadline : float, optional
        ``time.perf_counter()`` after which no new batch of moves starts (the cage stays valid,
        only less pulled in).

    Returns
    -------
    V : (n, 3) float64 array
    F : (m, 3) int64 array, the same faces (moves change positions only)
    moves : int
    """
    cage, moves = pull_cage_in(device_cage(V, F, model.device), model, clearance, movable, rounds=rounds, steps=steps,
                               rng=rng, min_fraction=min_fraction, deadline=deadline)
    return cage.V, cage.F, moves


def pull_cage_in(cage: DeviceCage, model: DeviceMesh, clearance: float, movable: np.ndarray, *, rounds: int,
                 steps: int, rng, min_fraction: float = 0.0, log: TransferLog | None = None,
                 deadline: float | None = None) -> tuple[DeviceCage, int]:
    """:func:`pull_in` on a cage on the device; each batch of moves queries one state of it, and
    its BVH is refitted, not rebuilt (moves keep the faces). ``log`` is told of every batch."""
    moves = 0
    for _ in range(rounds):
        extent = bbox_diagonal(cage.V)
        remaining = np.asarray(movable, dtype=np.int64)
        moved_this_round = 0
        while len(remaining) and (deadline is None or time.perf_counter() < deadline):
            fans = vertex_move_fans(cage.V, cage.F, remaining)
            fans = fans.subset(independent_fans(fans, np.zeros(len(fans)), len(cage.V), rng))
            remaining = np.setdiff1d(remaining, fans.apex_vertex)
            nearest, normal, _ = nearest_on(model, fans.start, with_sign=False)
            path = nearest + clearance * normal - fans.start
            # candidate k sits at (k + 1) / steps of the path: k = steps - 1 is the target
            starts, dirs = fans.start, path / steps
            hits, _, usable = test_candidates(cage, fans, starts, dirs, np.ones(len(fans)), steps, model)
            clear = usable & ~hits
            furthest = steps - 1 - np.argmax(clear[:, ::-1], axis=1)
            go = clear.any(axis=1)
            fans, furthest = fans.subset(np.flatnonzero(go)), furthest[go]
            apex = starts[go] + dirs[go] * (furthest + 1)[:, None]
            still = np.setdiff1d(np.arange(len(cage.V)), fans.apex_vertex)
            apart = ~coincident(apex, cage.V[still], DUPLICATE_TOLERANCE * extent)  # no two vertices at one place
            fans, apex = fans.subset(np.flatnonzero(apart)), apex[apart]
            made, cage = _move_vertices(cage, fans, apex)
            moved_this_round += made
            if log is not None:
                log.iteration()
        moves += moved_this_round
        if moved_this_round < min_fraction * len(cage.V):
            break
    return cage, moves


def _move_vertices(cage: DeviceCage, fans: Fans, apex: np.ndarray) -> tuple[int, DeviceCage]:
    """Move the fans' vertices to ``apex`` (s, 3), faces unchanged, leaving out the moves whose star
    meets the rest of the cage once all are made (each was checked against the old cage only).

    Returns the number of moves made and the moved cage (its BVH refitted; ``cage`` must not be
    queried afterwards).
    """
    keep = np.arange(len(fans))
    fan_of_face = np.repeat(np.arange(len(fans)), np.diff(fans.replaced_offsets))
    V = cage.V
    for _ in range(4):
        if len(keep) == 0:
            break
        V_new = V.copy()
        V_new[fans.apex_vertex[keep]] = apex[keep]
        cage = moved_cage(cage, V_new)
        star = np.isin(fan_of_face, keep)
        hits = cage_self_hits(cage, fans.replaced[star])
        if not np.any(hits >= 0):
            return len(keep), cage
        keep = np.setdiff1d(keep, fan_of_face[star][hits >= 0])
    return 0, cage if cage.V is V else moved_cage(cage, V)


def tighten_outliers(V, F, model: DeviceMesh, rng=None):
    """Pull in the vertices of a valid cage that stand more than ``OUTLIER_FACTOR`` times the
    median vertex clearance away from the model, to that median clearance.

    Parameters
    ----------
    V : (n, 3) float array, or ``wp.array`` of ``wp.vec3d`` on the current device
    F : (m, 3) int array, or ``wp.array`` of ``wp.vec3i``

    Returns
    -------
    V : (n, 3) float64 array, or ``wp.array`` of ``wp.vec3d`` when ``V`` was one
    F : (m, 3) int64 array (the same faces), or ``wp.array`` of ``wp.vec3i``
    record : dict, ``outliers`` (vertices tried), ``moved``, ``median_clearance`` and ``transfers``
        (uploads, downloads and BVH builds and refits: at the start, per batch of moves, in total)
    """
    rng = np.random.default_rng(0) if rng is None else rng
    log = TransferLog()
    cage = device_cage(V, F, model.device)
    nearest, _, _ = nearest_on(model, cage.points, with_sign=False, normals=False)
    clearance = np.linalg.norm(nearest - cage.V, axis=1)
    median = float(np.median(clearance))
    outliers = np.flatnonzero(clearance > OUTLIER_FACTOR * median)
    log.start()
    moved = 0
    if len(outliers):
        cage, moved = pull_cage_in(cage, model, median, outliers, rounds=OUTLIER_ROUNDS, steps=OUTLIER_STEPS, rng=rng,
                                   log=log)
    record = {"outliers": int(len(outliers)), "moved": int(moved), "median_clearance": median,
              "transfers": log.as_dict()}
    if isinstance(V, wp.array):
        return cage.points, cage.tris, record
    return cage.V, cage.F, record


def tighten_envelope(V, F, model: DeviceMesh, distance: float):
    """Pull a valid envelope cage in towards the paper's distance from the model.

    The envelope stands ``clearance`` off the model and step 2 adds only what the paper's offset
    asks beyond it, so where the paper's distance is smaller than the clearance the cage is looser
    than the paper's. Every vertex further than ``ENVELOPE_SLACK`` times the aim,
    ``ENVELOPE_AIM * distance``, from the model is moved in along the cage's normal until it is
    that far from the model, as far as the checks allow. The aim is below the paper's distance
    because a vertex is all the pull can move: the paper's cage stands about 1.15 times its
    distance off the model at its vertices, but its faces follow the model's concavities, which
    the envelope's decimated shell has rounded over; aiming lower makes up for part of that (on
    the sweep's envelope cages, the median max distance 1.99% -> 1.86% of the diagonal, from an
    aim of 1.0). The weights keep their meaning: loose weights give a larger ``distance``.

    Parameters
    ----------
    V : (n, 3) float array, or ``wp.array`` of ``wp.vec3d`` on the current device
    F : (m, 3) int array, or ``wp.array`` of ``wp.vec3i``
    distance : float, the paper's offset distance (the median of step 2's ``|v - v_a|``)

    Returns
    -------
    V, F : as :func:`tighten_outliers`
    record : dict, ``candidates`` (vertices tried), ``moved``, ``distance``, ``aim`` and ``transfers``
    """
    log = TransferLog()
    cage = device_cage(V, F, model.device)
    nearest, _, _ = nearest_on(model, cage.points, with_sign=False, normals=False)
    clearance = np.linalg.norm(nearest - cage.V, axis=1)
    aim = ENVELOPE_AIM * float(distance)
    far = np.flatnonzero(clearance > ENVELOPE_SLACK * aim)
    log.start()
    moved = 0
    if len(far):
        cage, moved = pull_together(cage, model, aim, far, rounds=ENVELOPE_ROUNDS, steps=ENVELOPE_STEPS,
                                    slack=ENVELOPE_SLACK, log=log)
    record = {"candidates": int(len(far)), "moved": int(moved), "distance": float(distance), "aim": aim,
              "transfers": log.as_dict()}
    if isinstance(V, wp.array):
        return cage.points, cage.tris, record
    return cage.V, cage.F, record


def pull_together(cage: DeviceCage, model: DeviceMesh, clearance: float, movable: np.ndarray, *, rounds: int,
                  steps: int, slack: float = 1.0, log: TransferLog | None = None,
                  touch: float | None = None) -> tuple[DeviceCage, int]:
    """Move the ``movable`` vertices of a valid cage in along its normals to ``clearance`` from the
    model (:func:`traced_targets`), all at once; the cage stays valid (its BVH is refitted, the faces
    are the same).

    Per round: the vertices further than ``slack * clearance`` from the model are tried; one kernel
    launch finds the furthest of ``steps`` positions along each one's path that is clear with its
    star (:func:`warpcage.kernels.tighten.furthest_clear`); every vertex goes to its furthest clear
    position (none on top of another vertex); the faces around the moved vertices are tested
    against the model and the cage and for slivers, and the moved vertices of the faces that fail
    go back, up to ``MAX_RETESTS`` times (then the round's moves are undone). Deterministic.
    ``touch``: no vertex goes nearer the model than this (default: touching, ``TOUCH_TOLERANCE``).

    Returns the moved cage and the number of moves made (``cage`` must not be queried afterwards).
    """
    moves = 0
    extent = bbox_diagonal(cage.V)
    movable = np.asarray(movable, dtype=np.int64)
    for _ in range(rounds):
        nearest, normal, _ = nearest_on(model, cage.V[movable], with_sign=False)
        far = np.linalg.norm(cage.V[movable] - nearest, axis=1) > slack * clearance
        movable, nearest, normal = movable[far], nearest[far], normal[far]
        if len(movable) == 0:
            break
        csr = vertex_face_csr(cage.F, len(cage.V))
        star_offsets, star = stars_of(*csr, movable)
        targets = traced_targets(cage, model, movable, clearance, fallback=nearest + clearance * normal)
        furthest = furthest_clear_steps(cage, model, movable, star_offsets, star, targets, steps, extent, touch)
        go = furthest > 0
        start = cage.V[movable]
        position = start + (targets - start) * (furthest / steps)[:, None]
        still = np.setdiff1d(np.arange(len(cage.V)), movable[go])
        go[go] = ~coincident(position[go], cage.V[still], DUPLICATE_TOLERANCE * extent)
        made, cage = move_together(cage, model, movable[go], position[go], csr)
        moves += made
        if log is not None:
            log.iteration()
        if made == 0:
            break
    return cage, moves


def traced_targets(cage: DeviceCage, model: DeviceMesh, vertices: np.ndarray, clearance: float,
                   fallback: np.ndarray) -> np.ndarray:
    """Where each of the cage's ``vertices`` comes to ``clearance`` from the model when it goes in
    along its vertex normal: ``TRACE_STEPS`` steps of sphere tracing, each as long as the vertex's
    distance from the model less ``clearance``, so that no point of the path comes nearer than
    ``clearance``, and ``TRACE_REACH`` times the starting distance at most. A vertex whose ray
    passes the model by (still further than twice ``clearance`` at its end) takes its ``fallback``
    target instead, ``(k, 3)``: the point ``clearance`` above its nearest model point.

    Returns ``(k, 3)`` float64 targets.
    """
    device = cage.device
    inward = -vertex_normals(cage.V, cage.F)[vertices]
    starts_d, inward_d, fallback_d = upload_together(
        [(cage.V[vertices], wp.vec3d), (inward, wp.vec3d), (fallback, wp.vec3d)], device)
    out = wp.empty(len(vertices), dtype=wp.vec3d, device=device)
    launch_rows(trace_inward, len(vertices),
                [model.view, starts_d, inward_d, fallback_d, float(clearance), TRACE_REACH, TRACE_STEPS], [out],
                rows=("starts", "inward", "fallback", "out_targets"), device=device, min_rows=128)
    return download(out).reshape(-1, 3)


def furthest_clear_steps(cage: DeviceCage, model: DeviceMesh, vertices, star_offsets, star, targets, steps: int,
                         extent: float, touch: float | None = None) -> np.ndarray:
    """``(k,)`` int: per vertex of :func:`pull_together`, the furthest clear step (0: none); a
    position nearer the model than ``touch`` is not clear (default ``TOUCH_TOLERANCE * extent``)."""
    device = cage.device
    vertices_d, offsets_d, star_d = upload_together(
        [(vertices, wp.int32), (star_offsets, wp.int32), (star, wp.int32)], device)
    (targets_d,) = upload_together([(targets, wp.vec3d)], device)
    out = wp.empty(len(vertices), dtype=wp.int32, device=device)
    touch = max(float(touch or 0.0), TOUCH_TOLERANCE * extent)
    launch_rows(furthest_clear, len(vertices),
                [model.view, cage.view, touch, vertices_d, offsets_d, star_d, targets_d,
                 int(steps), 0], [out],
                rows=(), first="first_vertex", device=device, min_rows=MIN_COSTLY_ROWS_PER_CHUNK // 8)
    return download(out).astype(np.int64)


def move_together(cage: DeviceCage, model: DeviceMesh, vertices: np.ndarray, positions: np.ndarray, csr):
    """Move ``vertices`` to ``positions`` at once. The moved corners of every face that then meets
    the model or the cage or is a sliver go back half their way, and the faces around them are
    tested again; after ``MAX_RETESTS`` halvings they go back to where they were. (A face that
    passed and kept its corners needs no new test: one it would now meet has a moved corner, and
    is tested against the whole cage.)

    ``csr``: the cage's :func:`vertex_face_csr`. Returns ``(moves made, cage)``.
    """
    V = cage.V
    vertices = np.asarray(vertices, dtype=np.int64)
    way = np.ones(len(vertices))  # the part of its move each vertex makes
    changed = np.ones(len(vertices), dtype=bool)
    trial = cage
    for retest in range(MAX_RETESTS + 1):
        V_new = V.copy()
        V_new[vertices] = V[vertices] + way[:, None] * (positions - V[vertices])
        trial = moved_cage(trial, V_new)
        touched = np.unique(stars_of(*csr, vertices[changed])[1])
        if len(touched) == 0:
            break
        bad = cage_self_hits(trial, touched) >= 0
        bad |= faces_hitting(model, None, None, touched, points=trial.points, tris=trial.tris) >= 0
        bad |= smallest_angles(V_new, cage.F[touched]) < MIN_ANGLE_DEGREES
        if not bad.any():
            break
        changed = np.isin(vertices, cage.F[touched[bad]].reshape(-1)) & (way > 0)
        way[changed] = 0.0 if retest >= MAX_RETESTS - 1 else 0.5 * way[changed]
    else:
        return 0, moved_cage(trial, V)
    return int((way > 0).sum()), trial


def stars_of(offsets: np.ndarray, incident: np.ndarray, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The faces around each of ``vertices`` in a row, from the CSR of :func:`vertex_face_csr`:
    ``star[star_offsets[i]:star_offsets[i + 1]]`` are those of ``vertices[i]``."""
    counts = offsets[vertices + 1] - offsets[vertices]
    star_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    rows = np.repeat(offsets[vertices] - star_offsets[:-1], counts) + np.arange(star_offsets[-1])
    return star_offsets, incident[rows]
