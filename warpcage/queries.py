"""Batch geometric queries on the device: faces and segments against a mesh, nearest points, exact
winding numbers and connected components.

Each is one kernel launch over all of its inputs (the components a few); the callers (the starts,
step 3, tightening and verification) pass only what changed or what they must check. A query
against a :class:`~warpcage.device.DeviceMesh` runs on the mesh's device; the others on
``device`` (default the current one). Inputs may be numpy arrays (uploaded) or ``wp.array``s
already on the device (used in place, e.g. a :class:`~warpcage.device.DeviceCage`'s ``points``
and ``tris``); results come back as numpy, one download per array asked for.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .device import DeviceMesh, all_indices, device_mesh, int_array, vec3d_array, vec3i_array
from .kernels.components import hook_faces, jump_pointers
from .kernels.intersect import faces_vs_mesh, segments_vs_mesh
from .kernels.tighten import tets_hold_no_vertex
from .kernels.winding import beyond_distance, nearest_distances, nearest_points, winding_numbers
from .launch import MIN_COSTLY_ROWS_PER_CHUNK, launch_rows
from .transfers import download, empty_together, upload, upload_together


def faces_hitting(target: DeviceMesh, V, F, which=None, skip_shared: bool = False,
                  points: wp.array | None = None, tris: wp.array | None = None) -> np.ndarray:
    """For faces ``F[which]`` (all faces when ``which`` is None): index of a face of ``target``
    each intersects, or -1.

    ``V`` (n, 3) and ``F`` (m, 3) may be numpy or device arrays; ``points`` and ``tris``, when
    given, are their device copies (``V`` and ``F`` are then not read).
    """
    if which is not None and len(which) == 0:
        return np.zeros(0, dtype=np.int64)
    device = target.device
    points = vec3d_array(V, device) if points is None else points
    tris = vec3i_array(F, device) if tris is None else tris
    which = all_indices(tris.shape[0], device) if which is None else int_array(which, device)
    out = wp.empty(which.shape[0], dtype=wp.int32, device=device)
    if which.shape[0]:
        launch_rows(faces_vs_mesh, which.shape[0], [target.view, points, tris, which, int(skip_shared)], [out],
                    rows=("which", "out_face"), device=device, min_rows=MIN_COSTLY_ROWS_PER_CHUNK)
    return download(out).astype(np.int64)


def segments_hitting(target: DeviceMesh, V, segments: np.ndarray) -> np.ndarray:
    """For segments ``(k, 2)`` between vertices of ``V`` (numpy or device): a face of ``target``
    crossed, or -1."""
    if len(segments) == 0:
        return np.zeros(0, dtype=np.int64)
    device = target.device
    out = wp.empty(len(segments), dtype=wp.int32, device=device)
    wp.launch(segments_vs_mesh, dim=len(segments),
              inputs=[target.view, vec3d_array(V, device), upload(segments, wp.vec2i, device)],
              outputs=[out], device=device)
    return download(out).astype(np.int64)


def tets_holding_no_vertex(target: DeviceMesh, corners: np.ndarray, apex: np.ndarray) -> np.ndarray:
    """``(s,)`` bool: whether no vertex of ``target`` lies strictly inside the tetrahedron of each
    triangle ``corners`` (s, 3, 3) and the point ``apex`` (s, 3); a flat one holds none. Its faces'
    BVH finds the vertices to test, so the cost follows the tetrahedra, not the model's size."""
    if len(apex) == 0:
        return np.ones(0, dtype=bool)
    device = target.device
    corners = np.asarray(corners, dtype=np.float64)
    out = wp.empty(len(apex), dtype=wp.int32, device=device)
    a, b, c, d = upload_together([(x, wp.vec3d) for x in (corners[:, 0], corners[:, 1], corners[:, 2], apex)], device)
    launch_rows(tets_hold_no_vertex, len(apex), [target.view, a, b, c, d], [out],
                rows=("a", "b", "c", "apex", "out_clear"), device=device, min_rows=MIN_COSTLY_ROWS_PER_CHUNK)
    return download(out) > 0


def nearest_on(target: DeviceMesh, points, with_sign: bool | str, normals: bool = True):
    """Closest points ``(k, 3)`` on ``target`` to ``points`` (numpy or device), their face normals
    ``(k, 3)`` (None unless ``normals``) and inside flags ``(k,)`` (all False unless ``with_sign``,
    and where ``target`` is not ``signed``: an open model has no inside). ``with_sign`` True signs
    by the BVH winding number; ``"normal"`` by the pseudo-normal at the closest point, several
    times cheaper and sound only for a closed ``target``."""
    with_sign = (2 if with_sign == "normal" else int(bool(with_sign))) if target.signed else 0
    k = len(points)
    if k == 0:
        return np.zeros((0, 3)), np.zeros((0, 3)) if normals else None, np.zeros(0, dtype=bool)
    both, (nearest, normal), inside, _ = _nearest(target, points, with_sign)
    if normals:
        nearest, normal = np.split(download(both).reshape(2 * k, 3), 2)
    else:
        nearest, normal = download(nearest), None
    return nearest, normal, download(inside).astype(bool) if with_sign else np.zeros(k, dtype=bool)


def nearest_face_points(target: DeviceMesh, points) -> tuple[np.ndarray, np.ndarray]:
    """The face of ``target`` nearest each of ``points`` (numpy or device, ``k``): ``(k,)`` int64
    face indices and the ``(k, 3)`` closest points on them."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    _, (nearest, _), _, face = _nearest(target, points, 0)
    return download(face).astype(np.int64), download(nearest).reshape(-1, 3)


def points_beyond(target: DeviceMesh, points, distance: float) -> np.ndarray:
    """``(k,)`` bool: whether the nearest point of ``target`` to each of ``points`` (numpy or device)
    is further than ``distance``; one flag a point comes back, not its nearest point (a large
    model's vertices against a cage, where few are far)."""
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    device = target.device
    out = wp.empty(len(points), dtype=wp.int32, device=device)
    launch_rows(beyond_distance, len(points), [target.view, vec3d_array(points, device), float(distance)], [out],
                rows=("points", "out_beyond"), device=device)
    return download(out) > 0


def distances_to(target: DeviceMesh, points) -> np.ndarray:
    """``(k,)`` distances from ``points`` (numpy or device) to ``target``: the lengths
    :func:`nearest_on` would give, with one float a point downloaded instead of three."""
    return nearest_faces(target, points)[1]


def nearest_faces(target: DeviceMesh, points, faces: bool = False) -> tuple[np.ndarray | None, np.ndarray]:
    """For ``points`` (numpy or device, ``k``): the face of ``target`` nearest each (``(k,)`` int64,
    downloaded where ``faces``, else None) and the ``(k,)`` distance to it (1e30 where ``target``
    has no face)."""
    if len(points) == 0:
        return (np.zeros(0, dtype=np.int64) if faces else None), np.zeros(0)
    device = target.device
    distance = wp.empty(len(points), dtype=wp.float64, device=device)
    face = wp.empty(len(points), dtype=wp.int32, device=device)
    launch_rows(nearest_distances, len(points), [target.view, vec3d_array(points, device)], [distance, face],
                rows=("points", "out_distance", "out_face"), device=device)
    return (download(face).astype(np.int64) if faces else None), download(distance)


def _nearest(target: DeviceMesh, points, with_sign: int):
    """One launch of ``nearest_points`` for ``k > 0`` points: the device arrays ``(both, (nearest,
    normal), inside, face)``, ``both`` holding nearest points and normals together (one download
    for the two)."""
    k, device = len(points), target.device
    both, (nearest, normal) = empty_together([(k, wp.vec3d), (k, wp.vec3d)], device)
    inside = wp.empty(k, dtype=wp.int32, device=device)
    face = wp.empty(k, dtype=wp.int32, device=device)
    launch_rows(nearest_points, k, [target.view, vec3d_array(points, device), 1.0e30, with_sign],
                [nearest, normal, inside, face], rows=("points", "out_nearest", "out_normal", "out_inside", "out_face"),
                device=device)
    return both, (nearest, normal), inside, face


def cage_self_hits(cage: DeviceMesh, which=None) -> np.ndarray:
    """For faces ``which`` of ``cage`` (all when None): another of its faces each intersects (not
    counting neighbours), or -1; against the cage's own BVH."""
    return faces_hitting(cage, None, None, which, skip_shared=True, points=cage.points, tris=cage.tris)


def self_hits(V, F, which=None, device=None) -> np.ndarray:
    """:func:`cage_self_hits` of the mesh ``(V, F)``, uploading it to ``device`` (default the
    current one) and building its BVH there."""
    return cage_self_hits(device_mesh(V, F, device=device), which)


def exact_winding(points: np.ndarray, V: np.ndarray, F: np.ndarray, device=None) -> np.ndarray:
    """Exact generalized winding numbers ``(k,)`` of ``points`` (k, 3) for the mesh ``(V, F)``
    (numpy, all of them), computed on ``device`` (default the current one)."""
    device = wp.get_device(device)
    out = wp.empty(len(points), dtype=wp.float64, device=device)
    if len(points):
        launch_rows(winding_numbers, len(points), [vec3d_array(points, device), vec3d_array(V, device),
                    wp.array(np.ascontiguousarray(F, dtype=np.int32), dtype=wp.vec3i, device=device)], [out],
                    rows=("points", "out_winding"), device=device)
    return out.numpy()


def connected_components(F: np.ndarray, num_vertices: int, device=None) -> np.ndarray:
    """Component label per vertex ``(num_vertices,)``: the least vertex index of its component
    (vertices linked by edges of ``F``); computed on ``device`` (default the current one)."""
    device = wp.get_device(device)
    tris = vec3i_array(np.asarray(F).reshape(-1, 3), device)
    return download(component_labels(tris, num_vertices)).astype(np.int64)


def component_labels(tris: wp.array, num_vertices: int) -> wp.array:
    """:func:`connected_components` of faces already on the device (``wp.vec3i``), on their device:
    the labels as ``wp.int32``."""
    device = tris.device
    parent = all_indices(num_vertices, device)
    if tris.shape[0] == 0:
        return parent
    changed = wp.zeros(1, dtype=wp.int32, device=device)
    while True:
        changed.zero_()
        wp.launch(hook_faces, dim=tris.shape[0], inputs=[tris, parent, changed], device=device)
        if not download(changed)[0]:
            return parent
        while True:  # jump until every vertex points at a root
            changed.zero_()
            wp.launch(jump_pointers, dim=num_vertices, inputs=[parent, changed], device=device)
            if not download(changed)[0]:
                break
