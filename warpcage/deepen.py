"""Deepening an envelope cage into the model's concavities (step 4, after the envelope's pull).

The envelope's shell is the level set at a clearance from the model, so it bridges every groove and
gap narrower than twice that clearance, and its decimation spans them with large faces. The pull
(:func:`warpcage.tighten.tighten_envelope`) moves vertices only: where no vertex stands over a
concavity, nothing goes into it, and the model's points at its bottom are the cage's furthest.

Here, per round, every model vertex further than ``DEEPEN_FAR`` times the paper's distance from
the cage, whose way out to the cage is clear of the model, marks the cage face nearest it; the
marked faces that share no corner, the furthest first, are split in three at the point nearest
their model vertex (kept ``SPLIT_MARGIN`` inside the face), and each new vertex goes straight
towards its model vertex, to the envelope's aim above it, as far as the tighten step's checks
allow (:func:`warpcage.tighten.furthest_clear_steps`, :func:`warpcage.tighten.move_together`). A
split whose vertex cannot move, or whose move would sweep over a model vertex, is taken back: its
three faces lie in the old face's plane. The cage grows by two faces per split kept, at most
``DEEPEN_SHARE`` of its faces' worth of splits per round.

On 11 public meshes outside this repository that take the envelope start at 1000 faces, the median
max model-to-cage distance went from 2.14% to 1.46% of the diagonal (``docs/performance.md``).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .device import DeviceMesh, device_cage
from .geometry import bbox_diagonal, smallest_angles
from .kernels.quality import MIN_ANGLE_DEGREES
from .queries import nearest_face_points, points_beyond, segments_hitting, tets_holding_no_vertex
from .tighten import ENVELOPE_AIM, furthest_clear_steps, move_together, stars_of
from .topology import vertex_face_csr

DEEPEN_FAR = 3.0  # a model vertex further than this many paper's distances from the cage is deepened to
DEEPEN_ROUNDS = 3
DEEPEN_SHARE = 0.01  # splits per round, at most, per cage face
DEEPEN_STEPS = 8  # positions tried on the way from the split to the aim
SPLIT_MARGIN = 0.2  # the split point's barycentric coordinates are at least this
SPLIT_MIN_ANGLE = 2.0 * MIN_ANGLE_DEGREES  # a split whose faces have a smaller angle is not made


def deepen_envelope(V, F, model: DeviceMesh, model_V: np.ndarray, distance: float, touch: float | None = None,
                    max_faces: int | None = None, rounds: int = DEEPEN_ROUNDS):
    """Split the faces of a valid envelope cage over the model's concavities and pull the new
    vertices in; the cage stays valid.

    Parameters
    ----------
    V : (n, 3) float array, or ``wp.array`` of ``wp.vec3d`` on the model's device
    F : (m, 3) int array, or ``wp.array`` of ``wp.vec3i``
    model : DeviceMesh of the model
    model_V : (k, 3) float array, the model's vertices (``model.points`` on the host)
    distance : float, the paper's offset distance (as :func:`warpcage.tighten.tighten_envelope`)
    touch : float, optional; no new vertex goes nearer the model than this (the clearance asked for)
    max_faces : int, optional; no split is made that would take the cage past this many faces
    rounds : int; rounds of splits at most (each stops the deepening where it keeps none)

    Returns
    -------
    V : (n', 3) float64 array, or ``wp.array`` of ``wp.vec3d`` when ``V`` was one
    F : (m', 3) int64 array, or ``wp.array`` of ``wp.vec3i``; ``m' - m`` is twice ``record["kept"]``
    record : dict, per round the model vertices found far (``far``), the splits made and kept
    """
    cage = device_cage(V, F, model.device)
    cV, cF = cage.V, cage.F
    model_V = np.asarray(model_V, dtype=np.float64)
    aim = ENVELOPE_AIM * float(distance)
    record = {"far": [], "splits": [], "kept": 0, "faces_before": int(len(cF))}
    # a split only takes space from inside the cage, so no model point comes further from it: only the
    # points far from it at first are measured after (face and nearest are read at those alone)
    far = np.flatnonzero(points_beyond(cage, model.points, DEEPEN_FAR * distance))
    face = np.empty(len(model_V), dtype=np.int64)
    nearest = np.empty_like(model_V)
    for _ in range(rounds):
        face[far], nearest[far] = nearest_face_points(cage, model_V[far])
        far = far[np.linalg.norm(model_V[far] - nearest[far], axis=1) > DEEPEN_FAR * distance]
        far = far[_way_out_clear(model, model_V[far], nearest[far], aim)]
        record["far"].append(int(len(far)))
        limit = max(1, int(DEEPEN_SHARE * len(cF)))
        if max_faces is not None:
            limit = min(limit, (max_faces - len(cF)) // 2)  # two faces more per split
        picks = _picks(cF, face, model_V, nearest, far, limit) if limit > 0 else far[:0]
        if len(picks) == 0:
            break
        cV, cF, kept = _split_and_pull(cage, model, model_V, picks, face, nearest, aim, touch)
        record["splits"].append(int(len(picks)))
        record["kept"] += kept
        if kept == 0:  # the cage is as it was
            break
        cage = device_cage(cV, cF, model.device)
    record["faces_after"] = int(len(cF))
    if isinstance(V, wp.array):
        return cage.points, cage.tris, record
    return cV, cF, record


def _way_out_clear(model: DeviceMesh, points: np.ndarray, nearest: np.ndarray, aim: float) -> np.ndarray:
    """``(k,)`` bool: whether the segment from just off each model point (``aim / 4`` towards the
    cage) to its nearest cage point ``nearest`` meets no model face; a vertex inside another part of
    the model, or under an overhang, has none and cannot be reached."""
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    way = nearest - points
    length = np.linalg.norm(way, axis=1, keepdims=True)
    start = points + way * (0.25 * aim / np.maximum(length, 1e-30))
    k = len(points)
    ends = np.vstack([start, nearest])
    pairs = np.stack([np.arange(k), np.arange(k, 2 * k)], axis=1)
    return segments_hitting(model, ends, pairs) < 0


def _picks(cF: np.ndarray, face: np.ndarray, model_V, nearest, far: np.ndarray, limit: int) -> np.ndarray:
    """Model vertices among ``far`` whose nearest faces will be split: the furthest first, one per
    face, none of whose face shares a corner with an earlier pick's, ``limit`` at most."""
    if len(far) == 0:
        return far
    far = far[np.argsort(-np.linalg.norm(model_V[far] - nearest[far], axis=1), kind="stable")]
    _, first = np.unique(face[far], return_index=True)
    far = far[np.sort(first)]  # the furthest model vertex of each face, in order of distance
    taken = np.zeros(int(cF.max()) + 1, dtype=bool)
    picks = []
    for i in far:
        corners = cF[face[i]]
        if taken[corners].any():
            continue
        taken[corners] = True
        picks.append(i)
        if len(picks) >= limit:
            break
    return np.asarray(picks, dtype=np.int64)


def _split_and_pull(cage, model: DeviceMesh, model_V, picks, face, nearest, aim: float, touch: float | None):
    """Split the picks' faces, move the new vertices in, and take back the splits that did not
    move. Returns ``(V, F, kept)``."""
    cV, cF = cage.V, cage.F
    split = face[picks]
    corners = cV[cF[split]]  # (s, 3, 3)
    weights = _barycentric(corners, nearest[picks])
    weights = np.maximum(weights, SPLIT_MARGIN)
    weights /= weights.sum(axis=1, keepdims=True)
    points = np.einsum("sk,skd->sd", weights, corners)
    n, s = len(cV), len(picks)
    new = np.arange(n, n + s)
    a, b, c = cF[split, 0], cF[split, 1], cF[split, 2]
    thirds = np.stack([np.stack([a, b, new], 1), np.stack([b, c, new], 1), np.stack([c, a, new], 1)], 1)  # (s, 3, 3)
    V2 = np.vstack([cV, points])
    shaped = smallest_angles(V2, thirds.reshape(-1, 3)).reshape(s, 3).min(axis=1) >= SPLIT_MIN_ANGLE
    way = points - model_V[picks]
    targets = model_V[picks] + aim * way / np.linalg.norm(way, axis=1, keepdims=True)
    keep_faces = np.ones(len(cF), dtype=bool)
    keep_faces[split[shaped]] = False
    F2 = np.vstack([cF[keep_faces], thirds[shaped].reshape(-1, 3)])
    trial = device_cage(V2, F2, model.device)
    movable, targets = new[shaped], targets[shaped]
    csr = vertex_face_csr(F2, len(V2))
    offsets, star = stars_of(*csr, movable)
    furthest = furthest_clear_steps(trial, model, movable, offsets, star, targets, DEEPEN_STEPS, bbox_diagonal(V2),
                                    touch)
    go = furthest > 0
    start = V2[movable]
    position = start + (targets - start) * (furthest / DEEPEN_STEPS)[:, None]
    # no model vertex may lie in the space the move sweeps: a small part of the model there would be
    # left outside the cage with no face crossing it
    go[go] = tets_holding_no_vertex(model, corners[shaped][go], position[go])
    _, trial = move_together(trial, model, movable[go], position[go], csr)
    moved = np.zeros(s, dtype=bool)
    moved[np.flatnonzero(shaped)] = np.any(trial.V[new[shaped]] != points[shaped], axis=1)
    return _take_back(trial.V, cF, split, thirds, moved, n)


def _barycentric(corners: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(s, 3)`` barycentric coordinates of ``points`` (s, 3) projected onto the triangles
    ``corners`` (s, 3, 3)."""
    e0, e1 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    p = points - corners[:, 0]
    d00, d01, d11 = (e0 * e0).sum(1), (e0 * e1).sum(1), (e1 * e1).sum(1)
    d20, d21 = (p * e0).sum(1), (p * e1).sum(1)
    det = np.maximum(d00 * d11 - d01 * d01, 1e-300)
    v = (d11 * d20 - d01 * d21) / det
    w = (d00 * d21 - d01 * d20) / det
    return np.stack([1.0 - v - w, v, w], axis=1)


def _take_back(V: np.ndarray, F: np.ndarray, split: np.ndarray, thirds: np.ndarray, moved: np.ndarray,
               n: int) -> tuple[np.ndarray, np.ndarray, int]:
    """The cage with the splits that moved (``moved``, per split) and the others taken back: the
    old faces ``F`` without the moved splits' faces ``split``, their three faces ``thirds``, and the
    new vertices that moved (numbered after the ``n`` old ones)."""
    keep_faces = np.ones(len(F), dtype=bool)
    keep_faces[split[moved]] = False
    renumber = np.arange(n + len(split))
    renumber[n + np.flatnonzero(moved)] = n + np.arange(int(moved.sum()))
    F2 = np.vstack([F[keep_faces], renumber[thirds[moved].reshape(-1, 3)]]).astype(np.int64)
    V2 = np.vstack([V[:n], V[n:][moved]])
    return V2, F2, int(moved.sum())
