"""Deepening an envelope cage into the model's concavities (step 4, after the envelope's pull).

The envelope's shell is the level set at a clearance from the model, so it bridges every groove and
gap narrower than twice that clearance, and its decimation spans them with large faces. The pull
(:func:`warpcage.tighten.tighten_envelope`) moves vertices only: where no vertex stands over a
concavity, nothing goes into it, and the model's points at its bottom are the cage's furthest.

Here, per round, every model vertex further than ``DEEPEN_FAR`` times the paper's distance from
the cage, whose way out to the cage is clear of the model (tested again each round), marks the
cage face nearest it. The furthest first, one per face, and none touching a vertex an earlier
one's split touches, each gets a split (:func:`_split_fans`): its face in three at the point
nearest the model vertex (kept ``SPLIT_MARGIN`` inside the face), or, where that would make a
triangle under ``SPLIT_MIN_ANGLE`` (the point near an edge, or a thin face), the edge nearest the
point and the face across it into four. Each new vertex goes straight towards its model vertex, to
the envelope's aim above it, as far as the tighten step's checks allow
(:func:`warpcage.tighten.furthest_clear_steps`, :func:`warpcage.tighten.move_together`). A split
whose vertex cannot move, or whose move would sweep over a model vertex, is taken back (its faces
lie in the old faces' planes), and is not tried again. The cage grows by two faces per split kept,
at most ``DEEPEN_SHARE`` of its faces' worth of splits per round.

On 11 public meshes outside this repository that take the envelope start at 1000 faces, the median
max model-to-cage distance went from 2.14% to 1.46% of the diagonal (``docs/performance.md``).
The edge splits, and not trying a failed split again, took the sweep's median (51 inputs, with step 5)
from 1.21% to 1.15% (at or below Nested Cages on 13 of the 14 it cages, from 11), and the CAD part
at 2500 faces from 0.52% to 0.40% (``docs/benchmarks/tightness``).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .device import DeviceMesh, device_cage
from .geometry import bbox_diagonal, smallest_angles
from .kernels.quality import MIN_ANGLE_DEGREES
from .queries import nearest_face_points, points_beyond, segments_hitting, tets_holding_no_vertex
from .tighten import ENVELOPE_AIM, furthest_clear_steps, move_together, stars_of
from .topology import (HalfEdges, apply_fans, concat_fans, edge_split_fans, empty_fans, face_split_fans,
                       vertex_face_csr)

DEEPEN_FAR = 3.0  # a model vertex further than this many paper's distances from the cage is deepened to
DEEPEN_ROUNDS = 3
DEEPEN_SHARE = 0.01  # splits per round, at most, per cage face
DEEPEN_STEPS = 8  # positions tried on the way from the split to the aim
SPLIT_MARGIN = 0.2  # the split point's barycentric coordinates are at least this
SPLIT_MIN_ANGLE = 2.0 * MIN_ANGLE_DEGREES  # a split whose faces have a smaller angle is not made
PICK_CHUNK = 4  # candidates whose splits are worked out at a time, per split a round may make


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
        reachable = far[_way_out_clear(model, model_V[far], nearest[far], aim)]  # tested again each round
        record["far"].append(int(len(reachable)))
        limit = max(1, int(DEEPEN_SHARE * len(cF)))
        if max_faces is not None:
            limit = min(limit, (max_faces - len(cF)) // 2)  # two faces more per split
        picks, fans = _picks(cV, cF, face, model_V, nearest, reachable, limit) if limit > 0 else (far[:0], None)
        if len(picks) == 0:
            break
        cV, cF, moved = _split_and_pull(cage, model, model_V, picks, fans, aim, touch)
        kept = int(moved.sum())
        far = np.setdiff1d(far, picks[~moved])  # a split taken back would be taken back again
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


def _picks(cV: np.ndarray, cF: np.ndarray, face: np.ndarray, model_V, nearest, far: np.ndarray, limit: int):
    """Model vertices among ``far`` to split the cage over, and their splits (:func:`_split_fans`):
    the furthest first, one per nearest face, none whose split touches a corner of an earlier
    pick's, ``limit`` at most. Returns ``(picks, fans)``, fan ``i`` the split of ``picks[i]``.

    The splits are worked out ``PICK_CHUNK`` times ``limit`` candidates at a time, as far down the
    order as the picks need (a large model has many more far vertices than a round splits)."""
    far = far[np.argsort(-np.linalg.norm(model_V[far] - nearest[far], axis=1), kind="stable")]
    _, first = np.unique(face[far], return_index=True)
    far = far[np.sort(first)]  # the furthest model vertex of each face, in order of distance
    half = HalfEdges(cF, len(cV))
    taken = np.zeros(len(cV), dtype=bool)
    picks, made, count = [], [], 0
    step = max(PICK_CHUNK * limit, 64)
    for begin in range(0, len(far), step):
        part = far[begin:begin + step]
        fans, corners = _split_fans(cV, cF, face[part], nearest[part], half)
        chosen = []
        for i in np.flatnonzero(corners[:, 0] >= 0):
            need = corners[i][corners[i] >= 0]
            if taken[need].any():
                continue
            taken[need] = True
            chosen.append(i)
            if count + len(chosen) >= limit:
                break
        chosen = np.asarray(chosen, dtype=np.int64)
        picks.append(part[chosen])
        made.append(fans.subset(chosen))
        count += len(chosen)
        if count >= limit:
            break
    if not made:
        return far[:0], empty_fans()
    return np.concatenate(picks), concat_fans(*made)


def _split_fans(cV: np.ndarray, cF: np.ndarray, faces: np.ndarray, points: np.ndarray, half: HalfEdges):
    """How to split the cage under each of ``points`` (k, 3), nearest the cage faces ``faces``.

    The face is split in three at the point (its barycentric coordinates kept at least
    ``SPLIT_MARGIN``); where that makes a triangle with an angle under ``SPLIT_MIN_ANGLE`` (the
    point near an edge, or a thin face), the edge nearest the point is split instead, with the
    face across it, at the point of the edge nearest it (``SPLIT_MARGIN`` from its ends); where
    that is no better shaped, there is no split. Returns ``(fans, corners)``: one fan per point
    (:mod:`warpcage.topology`'s, its apex starting at the split point), and the ``(k, 4)`` vertices
    each split touches (-1 padded; all -1 for no split)."""
    k = len(faces)
    corners = cV[cF[faces]]  # (k, 3, 3)
    weights = _barycentric(corners, points)
    inside = np.maximum(weights, SPLIT_MARGIN)
    inside /= inside.sum(axis=1, keepdims=True)
    thirds = face_split_fans(cV, cF, faces)
    thirds.start = np.einsum("sk,skd->sd", inside, corners)
    by_face = _shaped(cV, thirds)
    rest = np.flatnonzero(~by_face)  # the edge opposite the smallest coordinate, corner + 1 to corner + 2
    smallest = np.argmin(weights[rest], axis=1)
    a, b = cF[faces[rest], (smallest + 1) % 3], cF[faces[rest], (smallest + 2) % 3]
    halves = edge_split_fans(cV, cF, half, np.stack([a, b], axis=1))
    edge = cV[b] - cV[a]
    along = np.einsum("sd,sd->s", points[rest] - cV[a], edge) / np.maximum(np.einsum("sd,sd->s", edge, edge), 1e-300)
    halves.start = cV[a] + np.clip(along, SPLIT_MARGIN, 1.0 - SPLIT_MARGIN)[:, None] * edge
    by_edge = _shaped(cV, halves)
    across = halves.pairs.reshape(len(rest), 4, 2)[:, 1, 1]  # the corner of the face across the edge
    touched = np.full((k, 4), -1, dtype=np.int64)
    touched[by_face, :3] = cF[faces[by_face]]
    touched[rest[by_edge], :3] = cF[faces[rest[by_edge]]]
    touched[rest[by_edge], 3] = across[by_edge]
    fans = concat_fans(thirds.subset(np.flatnonzero(by_face)), halves)
    order = np.concatenate([np.flatnonzero(by_face), rest])
    return fans.subset(np.argsort(order, kind="stable")), touched


def _split_and_pull(cage, model: DeviceMesh, model_V, picks, fans, aim: float, touch: float | None):
    """Make the picks' splits ``fans``, move the new vertices in towards their model vertices, and
    take back the splits that did not move. Returns ``(V, F, moved)``, ``moved`` (s,) bool per
    pick: its split kept."""
    cV, cF = cage.V, cage.F
    n = len(cV)
    V2, F2, _ = apply_fans(cV, cF, fans, fans.start)
    new = n + np.arange(len(fans))
    way = fans.start - model_V[picks]
    targets = model_V[picks] + aim * way / np.linalg.norm(way, axis=1, keepdims=True)
    trial = device_cage(V2, F2, model.device)
    csr = vertex_face_csr(F2, len(V2))
    offsets, star = stars_of(*csr, new)
    furthest = furthest_clear_steps(trial, model, new, offsets, star, targets, DEEPEN_STEPS, bbox_diagonal(V2),
                                    touch)
    go = furthest > 0
    position = fans.start + (targets - fans.start) * (furthest / DEEPEN_STEPS)[:, None]
    # no model vertex may lie in the space the move sweeps (a tetrahedron per face replaced): a
    # small part of the model there would be left outside the cage with no face crossing it
    go[go] = _sweeps_no_vertex(model, cV, cF, fans.subset(np.flatnonzero(go)), position[go])
    _, trial = move_together(trial, model, new[go], position[go], csr)
    moved = np.any(trial.V[new] != fans.start, axis=1)
    V3, F3, _ = apply_fans(cV, cF, fans.subset(np.flatnonzero(moved)), trial.V[new[moved]])
    return V3, F3.astype(np.int64), moved


def _shaped(V: np.ndarray, fans) -> np.ndarray:
    """``(s,)`` bool: whether every triangle of each fan, its apex at ``fans.start``, has its smallest
    angle at least ``SPLIT_MIN_ANGLE``."""
    if len(fans) == 0:
        return np.zeros(0, dtype=bool)
    apex = np.repeat(fans.start, np.diff(fans.pair_offsets), axis=0)
    corners = np.stack([V[fans.pairs[:, 0]], V[fans.pairs[:, 1]], apex], axis=1).reshape(-1, 3)
    angle = smallest_angles(corners, np.arange(len(corners)).reshape(-1, 3))
    return np.minimum.reduceat(angle, fans.pair_offsets[:-1]) >= SPLIT_MIN_ANGLE


def _sweeps_no_vertex(model: DeviceMesh, V: np.ndarray, F: np.ndarray, fans, apex: np.ndarray) -> np.ndarray:
    """``(s,)`` bool: whether no model vertex lies inside the tetrahedra of each fan's replaced faces
    and its apex's new position (:func:`warpcage.queries.tets_holding_no_vertex`)."""
    if len(fans) == 0:
        return np.zeros(0, dtype=bool)
    clear = tets_holding_no_vertex(model, V[F[fans.replaced]], np.repeat(apex, np.diff(fans.replaced_offsets), axis=0))
    return np.logical_and.reduceat(clear, fans.replaced_offsets[:-1])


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
