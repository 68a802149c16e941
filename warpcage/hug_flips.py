"""Step 5's edge flips: where the model's furthest points lie under a cage edge, the edge is turned
to the other diagonal of its two faces if that lies nearer them; the cage stays a cage.

After the pull and the splits of :mod:`warpcage.hug` every vertex stands at its aim above the
model, and the points furthest from the cage lie under its faces and edges. Over a groove the
edge between two faces may span it while the other diagonal of the two faces dips into it: a
flip then brings those points nearer and keeps the face count. Per round:

1. the model's vertices further than ``FLIP_SHARE`` of the largest distance mark the two faces
   around each edge of the face nearest them; the edges are tried furthest first;
2. an edge ``(a, b)`` between faces ``(a, b, c)`` and ``(b, a, d)`` becomes ``(c, d)`` where ``(c,
   d)`` is no edge yet, the new faces ``(a, d, c)`` and ``(b, c, d)`` make no sliver
   (``FLIP_MIN_ANGLE``) and no fold (each faces the way the old pair did), and the largest
   distance of the model's vertices nearest the old two faces, measured to the new two, falls
   below ``FLIP_GAIN`` times its old value (so no point comes further from the cage); flips that
   share no face are made together;
3. a flip whose faces meet the model or the cage, or whose tetrahedron ``a b c d`` (the space
   between the old faces and the new) holds a model vertex, is undone, and the others are tested
   again until none fails.

On the Table-1 stand-ins (2-core CPU) this took the genus-8 truss at 1500 faces from 1.16% to
1.12% of the diagonal and the CAD part at 2500 faces from 0.54% to 0.52%; of ten shared models at
their usual sizes it brought the furthest point nearer on one (three_holes, 0.74% to 0.66%) and the
mean distance down 1-5% on nine, at about 20 ms a round for a 3000-face cage. Over the sweep's 51
inputs (``docs/benchmarks/tightness/sweep.md``) it lowered the largest distance on 10 and raised it
on none, for about 6% of the time. The pipeline makes no flips in a hierarchy
(:func:`warpcage.pipeline._level_cage` says why).
"""

from __future__ import annotations

import numpy as np

from .device import DeviceCage, DeviceMesh, device_cage
from .geometry import point_triangle_distances, smallest_angles, unit_normals
from .kernels.quality import MIN_ANGLE_DEGREES
from .queries import cage_self_hits, faces_hitting, nearest_faces, tets_holding_no_vertex
from .tighten import stars_of
from .topology import paired_edges, unique_edges

FLIP_SHARE = 0.5  # model vertices further than this share of the largest distance mark the edges to try
FLIP_GAIN = 0.99  # a flip is made where its faces' largest distance falls below this share of the old one
FLIP_ROUNDS = 1  # a second gained nothing more on the Table-1 stand-ins and the shared models
FLIP_MIN_ANGLE = 2.0 * MIN_ANGLE_DEGREES  # the new faces' smallest angle at least
MAX_UNDO_ROUNDS = 8  # rounds of undoing the flips that fail the exact tests (then all of the round's go back)


def flip_nearer(cage: DeviceCage, model: DeviceMesh, model_V: np.ndarray,
                rounds: int = FLIP_ROUNDS) -> tuple[DeviceCage, int]:
    """The edge flips of the module's text on the valid ``cage``. Returns the cage (``cage`` itself
    where no flip was made) and the number of flips made."""
    model_V = np.asarray(model_V, dtype=np.float64)
    made = 0
    for _ in range(rounds):
        V, F = cage.V, cage.F
        face, distance = nearest_faces(cage, model.points, faces=True)
        flips = _candidates(V, F, model_V, face, distance)
        if len(flips) == 0:
            break
        flipped, kept = _made_together(cage, model, flips)
        if len(kept) == 0:
            break
        cage, made = flipped, made + len(kept)
    return cage, made


def _candidates(V, F, model_V, face, distance) -> np.ndarray:
    """The flips to make together: ``(k, 6)`` rows ``a, b, c, d, f, g`` (the edge, the faces'
    third corners, the faces ``(a, b, c)`` and ``(b, a, d)``), furthest first, no two sharing a face."""
    far = distance > FLIP_SHARE * distance.max()
    # the largest distance of the far model vertices nearest each face: for an edge with a far vertex
    # on either side, the larger of its two faces' is the largest of all the vertices nearest them
    worst = np.zeros(len(F))
    np.maximum.at(worst, face[far], distance[far])
    marked = np.zeros(len(F), dtype=bool)
    marked[face[far]] = True
    f, g, a, b = paired_edges(F, len(V))
    edge = np.flatnonzero(marked[f] | marked[g])
    f, g, a, b = f[edge], g[edge], a[edge], b[edge]
    c, d = F[f].sum(axis=1) - a - b, F[g].sum(axis=1) - a - b
    first, second = np.stack([a, d, c], axis=1), np.stack([b, c, d], axis=1)
    existing = unique_edges(F)
    n = len(V)
    new_edge = np.minimum(c, d) * n + np.maximum(c, d)
    ok = (c != d) & ~np.isin(new_edge, existing[:, 0] * n + existing[:, 1])
    ok &= np.minimum(smallest_angles(V, first), smallest_angles(V, second)) >= FLIP_MIN_ANGLE
    old_normal = unit_normals(V, F[f]) + unit_normals(V, F[g])
    ok &= ((unit_normals(V, first) * old_normal).sum(1) > 0) & ((unit_normals(V, second) * old_normal).sum(1) > 0)
    keep = np.flatnonzero(ok)
    old_worst = np.maximum(worst[f], worst[g])
    keep = keep[_new_worst(V, first[keep], second[keep], f[keep], g[keep], face, model_V, len(F))
                < FLIP_GAIN * old_worst[keep]]
    keep = keep[np.argsort(-old_worst[keep], kind="stable")]
    used = np.zeros(len(F), dtype=bool)
    picks = []
    for i in keep:
        if not (used[f[i]] or used[g[i]]):
            used[f[i]] = used[g[i]] = True
            picks.append(i)
    picks = np.asarray(picks, dtype=np.int64)
    return np.stack([a, b, c, d, f, g], axis=1)[picks]


def _new_worst(V, first, second, f, g, face, model_V, num_faces) -> np.ndarray:
    """Per candidate, the largest distance of the model vertices nearest its faces ``f`` or ``g``
    to its new faces ``first`` and ``second`` (the nearer of the two)."""
    # the model vertices nearest each candidate's faces, in a row: points[offsets[k]:offsets[k + 1]] for face k
    on = np.zeros(num_faces, dtype=bool)
    on[f] = on[g] = True
    points = np.flatnonzero(on[face])
    points = points[np.argsort(face[points], kind="stable")]
    offsets = np.searchsorted(face[points], np.arange(num_faces + 1))
    worst = np.zeros(len(f))
    for old in (f, g):
        starts, members = stars_of(offsets, points, old)
        owner = np.repeat(np.arange(len(old)), np.diff(starts))
        P = model_V[members]
        near = np.minimum(point_triangle_distances(P, *(V[first[owner, k]] for k in range(3))),
                          point_triangle_distances(P, *(V[second[owner, k]] for k in range(3))))
        np.maximum.at(worst, owner, near)
    return worst


def _made_together(cage: DeviceCage, model: DeviceMesh, flips: np.ndarray) -> tuple[DeviceCage, np.ndarray]:
    """The cage with the ``flips`` made that pass the exact tests together (the others undone), and
    the indices of those kept (none: ``cage`` itself)."""
    V, F = cage.V, cage.F
    a, b, c, d, f, g = flips.T
    F2 = F.copy()
    F2[f], F2[g] = np.stack([a, d, c], axis=1), np.stack([b, c, d], axis=1)
    kept = np.ones(len(flips), dtype=bool)
    for _ in range(MAX_UNDO_ROUNDS):
        which = np.flatnonzero(kept)
        faces = np.concatenate([f[which], g[which]])
        trial = device_cage(V, F2, model.device)
        bad_face = (cage_self_hits(trial, faces) >= 0) | (faces_hitting(model, None, None, faces, points=trial.points,
                                                                       tris=trial.tris) >= 0)
        bad = bad_face[:len(which)] | bad_face[len(which):]
        bad |= ~tets_holding_no_vertex(model, V[np.stack([a[which], b[which], c[which]], axis=1)], V[d[which]])
        if not bad.any():
            return trial, which
        undo = which[bad]
        F2[f[undo]], F2[g[undo]] = F[f[undo]], F[g[undo]]
        kept[undo] = False
        if not kept.any():
            break
    return cage, np.zeros(0, dtype=np.int64)
