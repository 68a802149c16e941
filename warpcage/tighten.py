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

import numpy as np

from .device import DeviceMesh
from .quality import DUPLICATE_TOLERANCE, coincident
from .queries import nearest_on
from .resolve import ResolveRecord, applicable_fans, independent_fans, test_candidates
from .topology import apply_fans, vertex_move_fans

OUTLIER_FACTOR = 3.0  # a vertex this many times the median clearance away from the model is pulled in
OUTLIER_ROUNDS = 1
OUTLIER_STEPS = 8


def pull_in(V: np.ndarray, F: np.ndarray, model: DeviceMesh, clearance: float, movable: np.ndarray, *,
            rounds: int, steps: int, rng, min_fraction: float = 0.0) -> tuple[np.ndarray, np.ndarray, int]:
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

    Returns
    -------
    V : (n, 3) float64 array
    F : (m, 3) int64 array, the same triangles (re-made star by star)
    moves : int
    """
    moves = 0
    record = ResolveRecord()
    for _ in range(rounds):
        extent = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
        remaining = np.asarray(movable, dtype=np.int64)
        moved_this_round = 0
        while len(remaining):
            fans = vertex_move_fans(V, F, remaining)
            fans = fans.subset(independent_fans(fans, np.zeros(len(fans)), len(V), rng))
            remaining = np.setdiff1d(remaining, fans.apex_vertex)
            nearest, normal, _ = nearest_on(model, fans.start, with_sign=True)
            path = nearest + clearance * normal - fans.start
            # candidate k sits at (k + 1) / steps of the path: k = steps - 1 is the target
            starts, dirs = fans.start, path / steps
            hits, _, usable = test_candidates(V, F, fans, starts, dirs, np.ones(len(fans)), steps, model)
            clear = usable & (hits == 0)
            furthest = steps - 1 - np.argmax(clear[:, ::-1], axis=1)
            go = clear.any(axis=1)
            fans, furthest = fans.subset(np.flatnonzero(go)), furthest[go]
            apex = starts[go] + dirs[go] * (furthest + 1)[:, None]
            still = np.setdiff1d(np.arange(len(V)), fans.apex_vertex)
            apart = ~coincident(apex, V[still], DUPLICATE_TOLERANCE * extent)  # no two vertices at one place
            fans, apex = fans.subset(np.flatnonzero(apart)), apex[apart]
            keep = applicable_fans(V, F, fans, apex, record)
            V, F, _ = apply_fans(V, F, fans.subset(keep), apex[keep])
            moved_this_round += len(keep)
        moves += moved_this_round
        if moved_this_round < min_fraction * len(V):
            break
    return V, np.asarray(F, dtype=np.int64), moves


def tighten_outliers(V: np.ndarray, F: np.ndarray, model: DeviceMesh, rng=None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Pull in the vertices of a valid cage that stand more than ``OUTLIER_FACTOR`` times the
    median vertex clearance away from the model, to that median clearance.

    Returns
    -------
    V : (n, 3) float64 array
    F : (m, 3) int64 array
    record : dict, ``outliers`` (vertices tried), ``moved`` and ``median_clearance``
    """
    rng = np.random.default_rng(0) if rng is None else rng
    nearest, _, _ = nearest_on(model, V, with_sign=False)
    clearance = np.linalg.norm(nearest - V, axis=1)
    median = float(np.median(clearance))
    outliers = np.flatnonzero(clearance > OUTLIER_FACTOR * median)
    moved = 0
    if len(outliers):
        V, F, moved = pull_in(V, F, model, median, outliers, rounds=OUTLIER_ROUNDS, steps=OUTLIER_STEPS, rng=rng)
    return V, np.asarray(F, dtype=np.int64), {"outliers": int(len(outliers)), "moved": int(moved),
                                              "median_clearance": median}
