"""Kernels of the envelope start: the unsigned distance to the model at grid points.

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
