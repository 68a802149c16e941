"""Kernels of the envelope start: the unsigned distance to the model at grid points, and the
steps that make the marching-cubes level set a shell on the device: the boxes and faces of its
connected components for keeping the outer sheets (its coincident vertices are welded by the
clean-up's kernels, :func:`warpcage.device_cleanup.distinct_points`).

The distance is taken from the model's float32 BVH (``wp.Mesh``): the envelope is only a start,
every decision of validity is made later, in float64, against the model itself.
"""

import warp as wp

from .meshes import MeshView


@wp.kernel
def unsigned_distance(
    mesh: MeshView,
    points: wp.array(dtype=wp.vec3),
    max_distance: float,
    out_distance: wp.array(dtype=float),
):
    """Distance from each point to the nearest model triangle, capped at ``max_distance``.

    The capped distance is still 1-Lipschitz, which is all the Lipschitz octree of the sparse
    marching cubes needs.
    """
    i = wp.tid()
    p = points[i]
    query = wp.mesh_query_point_no_sign(mesh.id, p, max_distance)
    if query.result:
        nearest = wp.mesh_eval_position(mesh.id, query.face, query.u, query.v)
        out_distance[i] = wp.min(wp.length(nearest - p), max_distance)
    else:
        out_distance[i] = max_distance


@wp.kernel
def component_roots(parent: wp.array(dtype=wp.int32), used: wp.array(dtype=wp.int32),
                    out_is_root: wp.array(dtype=wp.int32)):
    """1 for a vertex that a face uses and that is its component's label (its least vertex), else 0."""
    i = wp.tid()
    out_is_root[i] = wp.where(parent[i] == i and used[i] == 1, 1, 0)


@wp.kernel
def component_boxes(
    points: wp.array(dtype=wp.vec3d),
    tris: wp.array(dtype=wp.vec3i),
    parent: wp.array(dtype=wp.int32),
    rank: wp.array(dtype=wp.int32),
    out_low: wp.array2d(dtype=wp.float64),
    out_high: wp.array2d(dtype=wp.float64),
    out_first_face: wp.array(dtype=wp.int32),
):
    """Per component (``rank[label] - 1``: components in the order of their labels) the box of its
    faces' corners (``out_low``/``out_high`` start at +inf/-inf) and its first face (``out_first_face``
    starts at the int32 maximum); min and max do not depend on the order of the atomic updates."""
    f = wp.tid()
    t = tris[f]
    c = rank[parent[t[0]]] - 1
    wp.atomic_min(out_first_face, c, f)
    for k in range(3):
        p = points[t[k]]
        for axis in range(3):
            wp.atomic_min(out_low, c, axis, p[axis])
            wp.atomic_max(out_high, c, axis, p[axis])


@wp.kernel
def first_corners(points: wp.array(dtype=wp.vec3d), tris: wp.array(dtype=wp.vec3i),
                  faces: wp.array(dtype=wp.int32), out_points: wp.array(dtype=wp.vec3d)):
    """The first corner of face ``faces[i]``."""
    i = wp.tid()
    out_points[i] = points[tris[faces[i]][0]]


@wp.kernel
def faces_of_component(tris: wp.array(dtype=wp.vec3i), parent: wp.array(dtype=wp.int32),
                       rank: wp.array(dtype=wp.int32), component: int, out_keep: wp.array(dtype=wp.int32)):
    """``out_keep[f]`` 1 for the faces of component ``component``, else 0."""
    f = wp.tid()
    out_keep[f] = wp.where(rank[parent[tris[f][0]]] - 1 == component, 1, 0)


@wp.kernel
def faces_in_components(
    tris: wp.array(dtype=wp.vec3i),
    parent: wp.array(dtype=wp.int32),
    rank: wp.array(dtype=wp.int32),
    chosen: wp.array(dtype=wp.int32),
    out_keep: wp.array(dtype=wp.int32),
):
    """``out_keep[f]`` = ``chosen[c]`` for face ``f`` of component ``c``."""
    f = wp.tid()
    out_keep[f] = chosen[rank[parent[tris[f][0]]] - 1]
