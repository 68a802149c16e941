"""Pulling cage vertices in towards the model, each move checked before it is made.

Two users: the shrink-wrap fallback shrinks a whole inflated hull onto the model, and the main
pipeline pulls in the few vertices of a finished cage that stand much further out than the rest
(``tighten_outliers``). The paper's offset grows with the local edge length, so a decimated CAD
part with large flat triangles gets bulges several times the cage's typical clearance; pulling those
vertices in to the typical clearance keeps the cage's character (tight or loose) and removes the
bulges.

Each move goes along the straight path from the vertex to ``clearance`` above its nearest model
point; the furthest of ``steps`` evenly spaced positions whose star is clear of the model and of the
rest of the cage (the same test as step 3) is taken. Moves of one batch share no face.
"""

from __future__ import annotations

import time

import numpy as np
import warp as wp

from .device import DeviceCage, DeviceMesh, device_cage, moved_cage
from .quality import DUPLICATE_TOLERANCE, coincident
from .queries import cage_self_hits, nearest_on
from .resolve import independent_fans, test_candidates
from .topology import Fans, vertex_move_fans
from .transfers import TransferLog

OUTLIER_FACTOR = 3.0  # a vertex this many times the median clearance away from the model is pulled in
OUTLIER_ROUNDS = 1
OUTLIER_STEPS = 8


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
    cage, moves = pull_cage_in(device_cage(V, F), model, clearance, movable, rounds=rounds, steps=steps, rng=rng,
                               min_fraction=min_fraction, deadline=deadline)
    return cage.V, cage.F, moves


def pull_cage_in(cage: DeviceCage, model: DeviceMesh, clearance: float, movable: np.ndarray, *, rounds: int,
                 steps: int, rng, min_fraction: float = 0.0, log: TransferLog | None = None,
                 deadline: float | None = None) -> tuple[DeviceCage, int]:
    """:func:`pull_in` on a cage on the device; each batch of moves queries one state of it, and
    its BVH is refitted, not rebuilt (moves keep the faces). ``log`` is told of every batch."""
    moves = 0
    for _ in range(rounds):
        extent = float(np.linalg.norm(cage.V.max(axis=0) - cage.V.min(axis=0)))
        remaining = np.asarray(movable, dtype=np.int64)
        moved_this_round = 0
        while len(remaining) and (deadline is None or time.perf_counter() < deadline):
            fans = vertex_move_fans(cage.V, cage.F, remaining)
            fans = fans.subset(independent_fans(fans, np.zeros(len(fans)), len(cage.V), rng))
            remaining = np.setdiff1d(remaining, fans.apex_vertex)
            nearest, normal, _ = nearest_on(model, fans.start, with_sign=True)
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
    cage = device_cage(V, F)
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
