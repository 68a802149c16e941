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

from .geometry import smallest_angles, unit_normals, vertex_normals
from .topology import HalfEdges, unique_edges

min_angles = smallest_angles  # the former name, which pipeline.py imports

FLIP_BELOW_DEGREES = 5.0  # faces with a smaller angle get their longest edge flipped, where it helps
MAX_BEND_DEGREES = 30.0  # ... and where the two faces' normals differ by less than this
FLIP_ROUNDS = 8
RELAX_AFTER = 1  # rounds of flips and collapses before vertices are moved too
NEEDLE_RATIO = 0.2  # a sliver whose shortest edge is below this fraction of its middle one is a needle


def _flip_candidates(V: np.ndarray, F: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, ...]:
    """For the slivers of ``F``, worst first: the face, its neighbour across its longest edge and
    the two new faces of the flip, where the flip is allowed and helps (vectorised tests)."""
    slivers = np.flatnonzero(angles < FLIP_BELOW_DEGREES)
    slivers = slivers[np.argsort(angles[slivers], kind="stable")]
    tri = F[slivers]
    lengths = np.stack([np.linalg.norm(V[tri[:, (j + 1) % 3]] - V[tri[:, j]], axis=1) for j in range(3)], axis=1)
    k = np.argmax(lengths, axis=1)
    rows = np.arange(len(tri))
    u, w, a = tri[rows, k], tri[rows, (k + 1) % 3], tri[rows, (k + 2) % 3]
    g = HalfEdges(F, len(V)).face_of(w, u)
    ok = g >= 0
    slivers, g, u, w, a = slivers[ok], g[ok], u[ok], w[ok], a[ok]
    b = F[g].sum(axis=1) - u - w
    new_1, new_2 = np.stack([u, b, a], axis=1), np.stack([b, w, a], axis=1)
    n = len(V)  # one key per undirected edge: smaller index * n + larger
    edges = unique_edges(F)
    existing = edges[:, 0] * n + edges[:, 1]
    keys = np.minimum(a, b) * n + np.maximum(a, b)
    before = unit_normals(V, F[slivers]) + unit_normals(V, F[g])
    n1, n2 = unit_normals(V, new_1), unit_normals(V, new_2)
    better = np.minimum(smallest_angles(V, new_1), smallest_angles(V, new_2)) > np.minimum(angles[slivers], angles[g])
    flat = ((n1 * n2).sum(axis=1) >= np.cos(np.radians(MAX_BEND_DEGREES))) & ((n1 * before).sum(axis=1) > 0) \
        & ((n2 * before).sum(axis=1) > 0)
    ok = (a != b) & ~np.isin(keys, existing) & better & flat
    return slivers[ok], g[ok], new_1[ok], new_2[ok], keys[ok]


def flip_slivers(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, int]:
    """Flip the longest edge of sliver faces of the closed mesh ``(V, F)`` where it helps.

    Returns
    -------
    F : (m, 3) int64 array, the same vertices and face count, orientation kept
    flips : int
    """
    F = np.array(F, dtype=np.int64)
    flips = 0
    for _ in range(FLIP_ROUNDS):
        angles = smallest_angles(V, F)
        if not (angles < FLIP_BELOW_DEGREES).any():
            break
        faces, neighbours, new_1, new_2, keys = _flip_candidates(V, F, angles)
        touched = np.zeros(len(F), dtype=bool)
        made = set()
        done = 0
        for i in range(len(faces)):  # worst first; flips of one round share no face and no new edge
            f, g = faces[i], neighbours[i]
            if touched[f] or touched[g] or keys[i] in made:
                continue
            F[f], F[g] = new_1[i], new_2[i]
            touched[[f, g]] = True
            made.add(keys[i])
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
    angles = smallest_angles(V, F)
    slivers = np.flatnonzero(angles < FLIP_BELOW_DEGREES)
    lengths = np.sort(np.linalg.norm(V[F[slivers][:, [1, 2, 0]]] - V[F[slivers]], axis=2), axis=1)
    needles = slivers[lengths[:, 0] <= NEEDLE_RATIO * lengths[:, 1]]
    if not len(needles):
        return V, F, 0
    merged = np.arange(len(V))
    dead = np.zeros(len(F), dtype=bool)
    touched = np.zeros(len(V), dtype=bool)
    collapses = 0
    half = HalfEdges(F, len(V))
    edges = unique_edges(F)
    ends = np.concatenate([edges, edges[:, ::-1]])
    ends = ends[np.argsort(ends[:, 0], kind="stable")]
    starts = np.searchsorted(ends[:, 0], np.arange(len(V) + 1))

    def ring_of(v: int) -> set:
        return set(ends[starts[v]:starts[v + 1], 1].tolist())

    for f in needles:
        tri = F[f]
        lengths = [np.linalg.norm(V[tri[(j + 1) % 3]] - V[tri[j]]) for j in range(3)]
        k = int(np.argmin(lengths))
        p, q = int(tri[k]), int(tri[(k + 1) % 3])
        if touched[[p, q]].any():  # (a needle's corners untouched, its edges are as measured above)
            continue
        ring_p, ring_q = ring_of(p), ring_of(q)
        if len(ring_p & ring_q) != 2:  # the link condition of an interior edge
            continue
        ring = ring_p | ring_q
        if touched[list(ring)].any():
            continue
        V[p] = 0.5 * (V[p] + V[q])
        merged[q] = p
        touched[[p, q]] = True
        touched[list(ring)] = True
        dead[half.face_of(np.array([p, q]), np.array([q, p]))] = True  # the two faces on the edge
        collapses += 1
    if not collapses:
        return V, F, 0
    F = merged[F[~dead]]
    used, F = np.unique(F, return_inverse=True)
    return V[used], F.reshape(-1, 3), collapses


def _vertex_min_angles(V: np.ndarray, F: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Smallest angle of the faces around each vertex ``(n,)``."""
    out = np.full(len(V), 180.0)
    np.minimum.at(out, F.reshape(-1), np.repeat(angles, 3))
    return out


def _bent(V: np.ndarray, F: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """``(n,)`` bool: the vertices with a face whose normal is ``MAX_BEND_DEGREES`` or more from the
    vertex normal ``normal`` (on a crease or a corner: their tangent plane is no plane of the surface)."""
    cosine = np.einsum("ij,ij->i", np.repeat(unit_normals(V, F), 3, axis=0), normal[F.reshape(-1)])
    bent = np.zeros(len(V), dtype=bool)
    np.logical_or.at(bent, F.reshape(-1), cosine < np.cos(np.radians(MAX_BEND_DEGREES)))
    return bent


def relax_slivers(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, int]:
    """Move the vertices of faces with an angle under ``FLIP_BELOW_DEGREES`` half way to the centre
    of their ring of neighbours, within their tangent plane, where that opens the smallest angle
    around them (moves that close it are taken back). Vertices on a crease or a corner
    (:func:`_bent`) stay: moved in their averaged tangent plane they leave the surface (a CAD part's
    cage at 2500 faces stood 4.3% of the diagonal from it, against 0.9% with them kept).
    Returns ``(V, moved)``."""
    angles = smallest_angles(V, F)
    slivers = np.flatnonzero(angles < FLIP_BELOW_DEGREES)
    if not len(slivers):
        return V, 0
    edges = unique_edges(F)
    ring_sum = np.zeros_like(V)
    np.add.at(ring_sum, edges[:, 0], V[edges[:, 1]])
    np.add.at(ring_sum, edges[:, 1], V[edges[:, 0]])
    degree = np.bincount(edges.reshape(-1), minlength=len(V))[:, None]
    normal = vertex_normals(V, F)
    moving = np.unique(F[slivers].reshape(-1))
    moving = moving[~_bent(V, F, normal)[moving]]
    step = 0.5 * (ring_sum[moving] / np.maximum(degree[moving], 1) - V[moving])
    step -= (step * normal[moving]).sum(axis=1)[:, None] * normal[moving]
    before = _vertex_min_angles(V, F, angles)
    relaxed = V.copy()
    relaxed[moving] += step
    for _ in range(4):  # take back the moves that made a vertex's neighbourhood worse
        worse = moving[_vertex_min_angles(relaxed, F, smallest_angles(relaxed, F))[moving] <= before[moving]]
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
    left = int((smallest_angles(V, F) < FLIP_BELOW_DEGREES).sum())
    return V, F, {"flips": flips, "collapses": collapses, "relaxed_vertices": relaxed, "slivers_left": left}
