"""Kernel of the start planner: the model's local thickness, by rays cast inwards.

The thickness at a surface point is the distance along the inward normal to the next surface (the
shape diameter along one ray). A model whose parts are thin against the cage's edge length defeats
the paper's offset, and the planner then starts from the envelope (:mod:`warpcage.starts`).
"""

import warp as wp

from .meshes import MeshView


@wp.kernel
def inward_thickness(
    mesh: MeshView,
    points: wp.array(dtype=wp.vec3),
    normals: wp.array(dtype=wp.vec3),
    max_distance: float,
    out_thickness: wp.array(dtype=float),
):
    """For each point on the surface with its outward unit normal: the distance to the first face hit
    by the ray from it along the inward normal (``max_distance`` when none is). The ray starts a
    thousandth of ``max_distance`` inside, past the point's own face."""
    i = wp.tid()
    n = normals[i]
    eps = 1.0e-3 * max_distance
    query = wp.mesh_query_ray(mesh.id, points[i] - n * eps, -n, max_distance)
    if query.result:
        out_thickness[i] = query.t + eps
    else:
        out_thickness[i] = max_distance
