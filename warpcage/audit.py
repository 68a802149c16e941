"""An independent audit of a cage, for tests and benchmarks.

It shares no code with :mod:`warpcage.verify`: topology comes from trimesh, intersections from
vcglib's triangle-triangle test (pymeshlab's per-face self-intersection selection on the cage and the
model put together), and enclosure from a plain numpy winding number. A cage that the pipeline calls
valid must pass it too; the benchmark applies it to every method alike.
"""

from __future__ import annotations

import numpy as np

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

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(V, np.float64), face_matrix=np.asarray(F, np.int32)))
    ms.compute_selection_by_self_intersections_per_face()
    return np.asarray(ms.current_mesh().face_selection_array(), dtype=bool)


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
    selected = _selected_self_intersections(merged_V, merged_F)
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
