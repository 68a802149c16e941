"""An independent audit of a cage, for tests and benchmarks.

It shares no code with :mod:`warpcage.verify`: topology comes from trimesh, intersections from
vcglib's triangle-triangle test (pymeshlab's per-face self-intersection selection on the cage and the
model put together), and enclosure from a plain numpy winding number. A cage that the pipeline calls
valid must pass it too; the benchmark applies it to every method alike.

vcglib's test is unreliable for two (nearly) coplanar triangles: it can call them intersecting when
they lie apart in their plane with touching bounding boxes (CAD models have such faces, on a plane of
constant coordinate), and it does not see them overlap. So each cage face it flags is confirmed pair
by pair against the faces whose boxes meet it: a pair that shares no vertex by separating axes
(float64 where the margin is clear, else exact rational arithmetic), a pair that shares one by
vcglib on the two faces alone. Coplanar overlaps that vcglib does not flag stay unseen here; the
pipeline's own verification finds them.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from .locks import PYMESHLAB  # a lock, not a check: the audit still shares no code with verify.py

NUMPY_WINDING_BUDGET = 40_000_000  # point-triangle pairs; above it a fixed sample of vertices is used
WINDING_SAMPLE = 4000


def numpy_winding_numbers(points: np.ndarray, V: np.ndarray, F: np.ndarray, chunk: int = 256) -> np.ndarray:
    """Generalized winding numbers ``(k,)`` of ``points`` (k, 3) for the mesh ``(V, F)``, in numpy."""
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    out = np.empty(len(points))
    for start in range(0, len(points), chunk):
        p = points[start:start + chunk, None, :]
        a, b, c = A[None] - p, B[None] - p, C[None] - p
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("ijk,ijk->ij", a, b) * lc + np.einsum("ijk,ijk->ij", b, c) * la \
            + np.einsum("ijk,ijk->ij", c, a) * lb
        out[start:start + chunk] = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)
    return out


def _selected_self_intersections(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    import pymeshlab

    with PYMESHLAB:  # not thread-safe (warpcage.locks)
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(V, np.float64), face_matrix=np.asarray(F, np.int32)))
        ms.compute_selection_by_self_intersections_per_face()
        selected = np.asarray(ms.current_mesh().face_selection_array(), dtype=bool)
        del ms
    return selected


def _confirmed(flags: np.ndarray, V: np.ndarray, F: np.ndarray, cage_faces: int) -> np.ndarray:
    """vcglib's flags ``(m,)`` on the merged mesh, each of the first ``cage_faces`` (the cage's)
    confirmed pair by pair, and a model face's only if a confirmed cage face meets its box."""
    corners = V[F]
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    out = flags.copy()
    out[:cage_faces] = False
    for f in np.flatnonzero(flags[:cage_faces]):
        partners = np.flatnonzero(np.all(lo <= hi[f], axis=1) & np.all(hi >= lo[f], axis=1))
        partners = partners[partners != f]
        shared = np.isin(F[partners], F[f]).any(axis=1)
        out[f] = _any_meets(corners[f], corners[partners[~shared]]) or any(
            _vcglib_pair(V, F[f], F[g]) for g in partners[shared])
    cage_lo, cage_hi = lo[:cage_faces][out[:cage_faces]], hi[:cage_faces][out[:cage_faces]]
    for f in np.flatnonzero(flags[cage_faces:]) + cage_faces:
        out[f] = bool(np.any(np.all(cage_lo <= hi[f], axis=1) & np.all(cage_hi >= lo[f], axis=1)))
    return out


def _vcglib_pair(V: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """vcglib's verdict on faces ``a`` and ``b`` (sharing a vertex), in a mesh of the two alone."""
    used, local = np.unique(np.concatenate([a, b]), return_inverse=True)
    return bool(_selected_self_intersections(V[used], local.reshape(2, 3)).any())


def _any_meets(A: np.ndarray, Bs: np.ndarray) -> bool:
    """Whether triangle ``A`` (3, 3) meets (touching included) any of the triangles ``Bs`` (k, 3, 3)
    that share no vertex with it, by separating axes: the two normals, the nine cross products of
    edges and the six in-plane edge normals (needed when the two are coplanar). Decided in float64
    where the margin is clear, else in exact rational arithmetic."""
    if len(Bs) == 0:
        return False
    axes = _axes(np.broadcast_to(A, Bs.shape), Bs)  # (k, 17, 3)
    gap = _gaps(A[None], Bs, axes)
    scale = np.linalg.norm(axes, axis=2) * (np.abs(Bs).max() + np.abs(A).max())
    tol = 1e-12 * scale
    apart = np.any((gap > tol) & (scale > 0), axis=1)
    if np.any(np.all((gap < -tol) | (scale == 0), axis=1) & ~apart):
        return True
    return any(_meets_exactly(A, B) for B in Bs[~apart])


def _axes(A, B):
    ea = np.roll(A, -1, axis=1) - A  # (k, 3, 3) edges
    eb = np.roll(B, -1, axis=1) - B
    na = np.cross(ea[:, 0], ea[:, 1])
    nb = np.cross(eb[:, 0], eb[:, 1])
    cross = np.cross(ea[:, :, None, :], eb[:, None, :, :]).reshape(len(A), 9, 3)
    return np.concatenate([na[:, None], nb[:, None], cross, np.cross(na[:, None], ea), np.cross(nb[:, None], eb)],
                          axis=1)


def _gaps(A, B, axes):
    """Per pair and axis, the gap between the two triangles' projections (positive: apart)."""
    pa = np.einsum("kij,klj->kil", axes, np.broadcast_to(A, B.shape))
    pb = np.einsum("kij,klj->kil", axes, B)
    return np.maximum(pb.min(axis=2) - pa.max(axis=2), pa.min(axis=2) - pb.max(axis=2))


def _meets_exactly(A: np.ndarray, B: np.ndarray) -> bool:
    """:func:`_any_meets` for one pair, in rational arithmetic."""
    A = [[Fraction(float(x)) for x in p] for p in A]
    B = [[Fraction(float(x)) for x in p] for p in B]
    ea = [_sub(A[(i + 1) % 3], A[i]) for i in range(3)]
    eb = [_sub(B[(i + 1) % 3], B[i]) for i in range(3)]
    na, nb = _cross(ea[0], ea[1]), _cross(eb[0], eb[1])
    axes = [na, nb] + [_cross(u, v) for u in ea for v in eb] + [_cross(na, u) for u in ea] + [_cross(nb, v) for v in eb]
    for axis in axes:
        pa, pb = [_dot(axis, p) for p in A], [_dot(axis, p) for p in B]
        if max(pa) < min(pb) or max(pb) < min(pa):
            return False
    return True


def _sub(p, q):
    return [p[0] - q[0], p[1] - q[1], p[2] - q[2]]


def _dot(p, q):
    return p[0] * q[0] + p[1] * q[1] + p[2] * q[2]


def _cross(p, q):
    return [p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0]]


def audit_cage(cage_V, cage_F, model_V, model_F) -> dict:
    """Check a cage against its model with tools independent of the pipeline.

    Returns
    -------
    dict
        ``watertight``, ``winding_consistent``, ``outward`` (bools), ``cage_faces_intersecting``
        (cage faces meeting the model or the cage), ``model_faces_hit``, ``model_vertices_outside``
        (of ``vertices_checked``: the vertices that faces of the model use), and ``valid``.
    """
    import trimesh

    cage_V, cage_F = np.asarray(cage_V, np.float64), np.asarray(cage_F, np.int64)
    model_V, model_F = np.asarray(model_V, np.float64), np.asarray(model_F, np.int64)
    cage = trimesh.Trimesh(cage_V, cage_F, process=False)
    result = {
        "watertight": bool(cage.is_watertight),
        "winding_consistent": bool(cage.is_winding_consistent),
        "outward": bool(cage.is_watertight and cage.volume > 0),
    }
    merged_V = np.concatenate([cage_V, model_V])
    merged_F = np.concatenate([cage_F, model_F + len(cage_V)])
    selected = _confirmed(_selected_self_intersections(merged_V, merged_F), merged_V, merged_F, len(cage_F))
    model_alone = _selected_self_intersections(model_V, model_F)
    result["cage_faces_intersecting"] = int(selected[: len(cage_F)].sum())
    result["model_faces_hit"] = int((selected[len(cage_F):] & ~model_alone).sum())

    # the model is its triangles: vertices no face uses (raw scans have them) are not enclosed
    referenced = np.unique(model_F)
    n = len(referenced)
    if n * len(cage_F) <= NUMPY_WINDING_BUDGET:
        checked = referenced
    else:
        checked = referenced[np.unique(np.linspace(0, n - 1, WINDING_SAMPLE).astype(np.int64))]
    winding = numpy_winding_numbers(model_V[checked], cage_V, cage_F)
    result["vertices_checked"] = int(len(checked))
    result["model_vertices_outside"] = int((winding < 0.5).sum())
    result["valid"] = bool(
        result["watertight"] and result["winding_consistent"] and result["outward"]
        and result["cage_faces_intersecting"] == 0 and result["model_faces_hit"] == 0
        and result["model_vertices_outside"] == 0
    )
    return result
