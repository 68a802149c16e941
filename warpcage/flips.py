"""Edge flips and collapses that remove slivers from a cage before step 3.

Quadric edge collapse and the offset leave a few slivers on thin parts and sharp creases. No valid
cage may keep a triangle under the minimum angle of :mod:`warpcage.kernels.quality` (step 3 and
the tighten step never make one), so before step 3:

- a *cap* (one angle near 180 degrees) gets its longest edge flipped, where that raises the smaller
  of the two faces' smallest angles and barely bends the surface (the faces nearly coplanar);
- a *needle* (one edge much shorter than the others) gets that edge collapsed to its midpoint,
  where the two ends share no neighbour but the two opposite vertices (so the cage stays a
  closed manifold);
- what is left has its vertices moved half way to the centre of their ring of neighbours, in
  their tangent plane (the surface barely moves, the angles open up), and the above is repeated.

Either may make the cage meet the model or itself in a few places, which step 3 then repairs.
"""

from __future__ import annotations

import numpy as np

from .topology import unique_edges

FLIP_BELOW_DEGREES = 5.0  # faces with a smaller angle get their longest edge flipped, where it helps
MAX_BEND_DEGREES = 30.0  # ... and where the two faces' normals differ by less than this
FLIP_ROUNDS = 8
RELAX_AFTER = 1  # rounds of flips and collapses before vertices are moved too
NEEDLE_RATIO = 0.2  # a sliver whose shortest edge is below this fraction of its middle one is a needle


def min_angles(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Smallest angle (degrees) of each face of ``F`` (m, 3)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    lengths = np.sort(np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                                np.linalg.norm(a - c, axis=1)], axis=1), axis=1)
    twice_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    sine = np.clip(twice_area / np.maximum(lengths[:, 1] * lengths[:, 2], 1e-300), 0.0, 1.0)
    return np.degrees(np.arcsin(sine))


def _unit_normal(V, tri):
    n = np.cross(V[tri[1]] - V[tri[0]], V[tri[2]] - V[tri[0]])
    return n / max(np.linalg.norm(n), 1e-300)


def flip_slivers(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, int]:
    """Flip the longest edge of sliver faces of the closed mesh ``(V, F)`` where it helps.

    Returns
    -------
    F : (m, 3) int64 array, the same vertices and face count, orientation kept
    flips : int
    """
    F = np.array(F, dtype=np.int64)
    flips = 0
    cos_bend = np.cos(np.radians(MAX_BEND_DEGREES))
    for _ in range(FLIP_ROUNDS):
        angles = min_angles(V, F)
        slivers = np.flatnonzero(angles < FLIP_BELOW_DEGREES)
        if not len(slivers):
            break
        face_of = {(int(F[f, k]), int(F[f, (k + 1) % 3])): f for f in range(len(F)) for k in range(3)}
        edges = {tuple(e) for e in unique_edges(F).tolist()}
        touched = np.zeros(len(F), dtype=bool)
        done = 0
        for f in slivers[np.argsort(angles[slivers])]:
            if touched[f]:
                continue
            tri = F[f]
            k = int(np.argmax([np.linalg.norm(V[tri[(j + 1) % 3]] - V[tri[j]]) for j in range(3)]))
            u, w, a = int(tri[k]), int(tri[(k + 1) % 3]), int(tri[(k + 2) % 3])
            g = face_of.get((w, u))
            if g is None or touched[g]:
                continue
            b = int(next(x for x in F[g] if x != u and x != w))
            if a == b or (min(a, b), max(a, b)) in edges:
                continue
            new = np.array([[u, b, a], [b, w, a]])
            if min_angles(V, new).min() <= min(angles[f], angles[g]):
                continue
            before = _unit_normal(V, tri) + _unit_normal(V, F[g])
            n1, n2 = _unit_normal(V, new[0]), _unit_normal(V, new[1])
            if n1 @ n2 < cos_bend or n1 @ before <= 0 or n2 @ before <= 0:
                continue
            F[f], F[g] = new
            touched[[f, g]] = True
            edges.discard((min(u, w), max(u, w)))
            edges.add((min(a, b), max(a, b)))
            done += 1
        flips += done
        if not done:
            break
    return F, flips


def collapse_needles(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Collapse the short edge of needle faces (smallest angle under ``FLIP_BELOW_DEGREES``) of
    the closed manifold ``(V, F)`` to its midpoint, where the link condition holds.

    Returns
    -------
    V : (n', 3) float64 array, unreferenced vertices dropped
    F : (m', 3) int64 array
    collapses : int
    """
    V, F = np.array(V, dtype=np.float64), np.array(F, dtype=np.int64)
    angles = min_angles(V, F)
    merged = np.arange(len(V))
    dead = np.zeros(len(F), dtype=bool)
    touched = np.zeros(len(V), dtype=bool)
    collapses = 0
    neighbours = [set() for _ in range(len(V))]
    for a, b in unique_edges(F).tolist():
        neighbours[a].add(b)
        neighbours[b].add(a)
    for f in np.flatnonzero(angles < FLIP_BELOW_DEGREES):
        tri = F[f]
        lengths = [np.linalg.norm(V[tri[(j + 1) % 3]] - V[tri[j]]) for j in range(3)]
        k = int(np.argmin(lengths))
        p, q = int(tri[k]), int(tri[(k + 1) % 3])
        if lengths[k] > NEEDLE_RATIO * sorted(lengths)[1] or touched[[p, q]].any():
            continue
        if len(neighbours[p] & neighbours[q]) != 2:  # the link condition of an interior edge
            continue
        ring = neighbours[p] | neighbours[q]
        if touched[list(ring)].any():
            continue
        V[p] = 0.5 * (V[p] + V[q])
        merged[q] = p
        touched[[p, q]] = True
        touched[list(ring)] = True
        dead |= np.isin(F, [p, q]).sum(axis=1) == 2
        collapses += 1
    if not collapses:
        return V, F, 0
    F = merged[F[~dead]]
    used, F = np.unique(F, return_inverse=True)
    return V[used], F.reshape(-1, 3), collapses


def _vertexmin_angles(V: np.ndarray, F: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Smallest angle of the faces around each vertex ``(n,)``."""
    out = np.full(len(V), 180.0)
    np.minimum.at(out, F.reshape(-1), np.repeat(angles, 3))
    return out


def relax_slivers(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, int]:
    """Move the vertices of faces with an angle under ``FLIP_BELOW_DEGREES`` half way to the centre
    of their ring of neighbours, within their tangent plane, where that opens the smallest angle
    around them (moves that close it are taken back). Returns ``(V, moved)``."""
    angles = min_angles(V, F)
    slivers = np.flatnonzero(angles < FLIP_BELOW_DEGREES)
    if not len(slivers):
        return V, 0
    edges = unique_edges(F)
    ring_sum = np.zeros_like(V)
    np.add.at(ring_sum, edges[:, 0], V[edges[:, 1]])
    np.add.at(ring_sum, edges[:, 1], V[edges[:, 0]])
    degree = np.bincount(edges.reshape(-1), minlength=len(V))[:, None]
    normal = np.zeros_like(V)
    face_normal = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    np.add.at(normal, F.reshape(-1), np.repeat(face_normal, 3, axis=0))
    normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]
    moving = np.unique(F[slivers].reshape(-1))
    step = 0.5 * (ring_sum[moving] / np.maximum(degree[moving], 1) - V[moving])
    step -= (step * normal[moving]).sum(axis=1)[:, None] * normal[moving]
    before = _vertexmin_angles(V, F, angles)
    relaxed = V.copy()
    relaxed[moving] += step
    for _ in range(4):  # take back the moves that made a vertex's neighbourhood worse
        worse = moving[_vertexmin_angles(relaxed, F, min_angles(relaxed, F))[moving] <= before[moving]]
        worse = worse[np.any(relaxed[worse] != V[worse], axis=1)]
        if not len(worse):
            break
        relaxed[worse] = V[worse]
    return relaxed, int(np.any(relaxed != V, axis=1).sum())


def remove_slivers(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
    """:func:`flip_slivers` and :func:`collapse_needles`, in turn, while they change something.

    Returns ``(V, F, record)``, the record counting flips, collapses and the slivers left.
    """
    flips = collapses = relaxed = 0
    for round_ in range(FLIP_ROUNDS):
        F, flipped = flip_slivers(V, F)
        V, F, collapsed = collapse_needles(V, F)
        flips, collapses = flips + flipped, collapses + collapsed
        moved = 0
        if round_ >= RELAX_AFTER:
            V, moved = relax_slivers(V, F)
            relaxed += moved
        if not (flipped or collapsed or moved):
            break
    left = int((min_angles(V, F) < FLIP_BELOW_DEGREES).sum())
    return V, F, {"flips": flips, "collapses": collapses, "relaxed_vertices": relaxed, "slivers_left": left}
