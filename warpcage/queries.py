"""Batch geometric queries on the current Warp device, numpy in and out.

Each is one kernel launch over all of its inputs; the callers (step 3 and verification) pass only
what changed or what they must check.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .device import DeviceMesh, device_mesh, int_array, vec3d_array, vec3i_array
from .kernels.intersect import faces_vs_mesh, segments_vs_mesh
from .kernels.winding import nearest_points


def faces_hitting(target: DeviceMesh, V: np.ndarray, F: np.ndarray, which: np.ndarray, skip_shared: bool = False,
                  points: wp.array | None = None, tris: wp.array | None = None) -> np.ndarray:
    """For faces ``F[which]``: index of a face of ``target`` each intersects, or -1."""
    which = np.asarray(which, dtype=np.int64)
    out = wp.empty(len(which), dtype=wp.int32)
    if len(which):
        wp.launch(
            faces_vs_mesh,
            dim=len(which),
            inputs=[target.id, target.points, target.tris,
                    points if points is not None else vec3d_array(V),
                    tris if tris is not None else vec3i_array(F),
                    int_array(which), int(skip_shared), target.pad],
            outputs=[out],
        )
    return out.numpy().astype(np.int64)


def segments_hitting(target: DeviceMesh, V: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """For segments ``(k, 2)`` between vertices of ``V``: a face of ``target`` crossed, or -1."""
    out = wp.empty(len(segments), dtype=wp.int32)
    if len(segments):
        wp.launch(
            segments_vs_mesh,
            dim=len(segments),
            inputs=[target.id, target.points, target.tris, vec3d_array(V),
                    wp.array(np.ascontiguousarray(segments, dtype=np.int32), dtype=wp.vec2i), target.pad],
            outputs=[out],
        )
    return out.numpy().astype(np.int64)


def nearest_on(target: DeviceMesh, points: np.ndarray, with_sign: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points ``(k, 3)``, their face normals ``(k, 3)`` and inside flags ``(k,)``.

    The inside flags are all false where ``target`` is not ``signed`` (an open model has no inside).
    """
    with_sign = with_sign and target.signed
    k = len(points)
    nearest = wp.empty(k, dtype=wp.vec3d)
    normal = wp.empty(k, dtype=wp.vec3d)
    inside = wp.empty(k, dtype=wp.int32)
    if k:
        wp.launch(nearest_points, dim=k, inputs=[target.id, vec3d_array(points), 1.0e30, int(with_sign)],
                  outputs=[nearest, normal, inside])
    return nearest.numpy(), normal.numpy(), inside.numpy().astype(bool)


def self_hits(V, F, which) -> np.ndarray:
    """For faces ``F[which]``: another cage face each intersects (not counting neighbours), or -1."""
    cage = device_mesh(V, F)
    return faces_hitting(cage, V, F, which, skip_shared=True, points=cage.points, tris=cage.tris)
