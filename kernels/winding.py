"""Generalized winding numbers and closest-point queries.

The exact winding number sums the signed solid angles of all triangles (Van Oosterom and Strackee,
1983) in float64; it decides enclosure. The BVH-accelerated variant of ``wp.Mesh`` (fast winding
numbers, dipole approximation) classifies cage vertices against the model inside the loop.
"""

import warp as wp

from .meshes import MeshView


@wp.func
def solid_angle(p: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> wp.float64:
    """Signed solid angle of triangle ``(a, b, c)`` seen from ``p`` (positive when ``p`` is behind it)."""
    x = a - p
    y = b - p
    z = c - p
    lx = wp.length(x)
    ly = wp.length(y)
    lz = wp.length(z)
    numerator = wp.dot(x, wp.cross(y, z))
    denominator = lx * ly * lz + wp.dot(x, y) * lz + wp.dot(y, z) * lx + wp.dot(z, x) * ly
    return wp.float64(2.0) * wp.atan2(numerator, denominator)


@wp.kernel
def winding_numbers(
    points: wp.array(dtype=wp.vec3d),
    mesh_points: wp.array(dtype=wp.vec3d),
    mesh_tris: wp.array(dtype=wp.vec3i),
    out_winding: wp.array(dtype=wp.float64),
):
    """Exact generalized winding number of each point with respect to the whole mesh."""
    i = wp.tid()
    p = points[i]
    total = wp.float64(0.0)
    for f in range(mesh_tris.shape[0]):
        t = mesh_tris[f]
        total += solid_angle(p, mesh_points[t[0]], mesh_points[t[1]], mesh_points[t[2]])
    out_winding[i] = total / (wp.float64(4.0) * wp.float64(wp.pi))


@wp.kernel
def nearest_points(
    mesh: MeshView,
    points: wp.array(dtype=wp.vec3d),
    max_dist: float,
    with_sign: int,
    out_nearest: wp.array(dtype=wp.vec3d),
    out_normal: wp.array(dtype=wp.vec3d),
    out_inside: wp.array(dtype=wp.int32),
    out_face: wp.array(dtype=wp.int32),
):
    """Closest point on ``mesh`` (its float32 BVH), its face and the face's normal, and whether the point is
    inside: by the BVH winding number when ``with_sign`` is 1 (the mesh needs ``support_winding_number=True``),
    by the angle-weighted pseudo-normal at the closest point when it is 2 (a closed mesh; much cheaper).
    Where nothing is found (an empty mesh): the point itself, a zero normal and face -1."""
    i = wp.tid()
    p64 = points[i]
    p = wp.vec3(float(p64[0]), float(p64[1]), float(p64[2]))
    inside = int(0)
    if with_sign == 1:
        query = wp.mesh_query_point_sign_winding_number(mesh.id, p, max_dist)
        if query.sign < 0.0:
            inside = 1
    elif with_sign == 2:
        query = wp.mesh_query_point_sign_normal(mesh.id, p, max_dist)
        if query.sign < 0.0:
            inside = 1
    else:
        query = wp.mesh_query_point_no_sign(mesh.id, p, max_dist)
    out_inside[i] = inside
    if query.result:
        q = wp.mesh_eval_position(mesh.id, query.face, query.u, query.v)
        n = wp.mesh_eval_face_normal(mesh.id, query.face)
        out_nearest[i] = wp.vec3d(wp.float64(q[0]), wp.float64(q[1]), wp.float64(q[2]))
        out_normal[i] = wp.vec3d(wp.float64(n[0]), wp.float64(n[1]), wp.float64(n[2]))
        out_face[i] = query.face
    else:
        out_nearest[i] = p64
        out_normal[i] = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
        out_face[i] = -1



@wp.func
def nearest_face_distance(mesh: MeshView, p64: wp.vec3d):
    """The face of the closest point to ``p64`` on ``mesh`` (its float32 BVH, as :func:`nearest_points`
    finds it) and the distance to that point, taken in float64; ``-1, 1e30`` where nothing is found
    (an empty mesh)."""
    p = wp.vec3(float(p64[0]), float(p64[1]), float(p64[2]))
    query = wp.mesh_query_point_no_sign(mesh.id, p, 1.0e30)
    if not query.result:
        return int(-1), wp.float64(1.0e30)
    q = wp.mesh_eval_position(mesh.id, query.face, query.u, query.v)
    return query.face, wp.length(p64 - wp.vec3d(wp.float64(q[0]), wp.float64(q[1]), wp.float64(q[2])))


@wp.kernel
def nearest_distances(
    mesh: MeshView,
    points: wp.array(dtype=wp.vec3d),
    out_distance: wp.array(dtype=wp.float64),
    out_face: wp.array(dtype=wp.int32),
):
    """:func:`nearest_face_distance` of each point."""
    i = wp.tid()
    face, distance = nearest_face_distance(mesh, points[i])
    out_face[i] = face
    out_distance[i] = distance


@wp.kernel
def beyond_distance(
    mesh: MeshView,
    points: wp.array(dtype=wp.vec3d),
    distance: wp.float64,
    out_beyond: wp.array(dtype=wp.int32),
):
    """1 where the point's :func:`nearest_face_distance` is more than ``distance`` and a face was
    found, else 0: one flag a point to download where few are far."""
    i = wp.tid()
    face, d = nearest_face_distance(mesh, points[i])
    beyond = int(0)
    if face >= 0 and d > distance:
        beyond = 1
    out_beyond[i] = beyond
