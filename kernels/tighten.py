"""Kernels of the tighten step: candidate positions of many cage vertices, moved together.

A vertex's candidate is tested with its star (the faces around it) in place, its neighbours where
they are now; the driver (:func:`warpcage.tighten.pull_together`) moves every vertex to its
furthest clear candidate at once and then re-tests the faces whose corners moved together.
"""

import warp as wp

from .intersect import _box_high, _box_low, first_face_met
from .winding import nearest_face_distance
from .meshes import MeshView
from .quality import is_sliver


@wp.func
def _corner_or(p: wp.vec3d, corner: int, moved: int, apex: wp.vec3d) -> wp.vec3d:
    if corner == moved:
        return apex
    return p


@wp.func
def _star_clear(
    model: MeshView,
    cage: MeshView,
    touch: float,
    star_faces: wp.array(dtype=wp.int32),
    first_face: int,
    end_face: int,
    v: int,
    apex: wp.vec3d,
) -> bool:
    """Whether vertex ``v`` can stand at ``apex``: no face of its star (``star_faces[first_face:
    end_face]``) becomes a sliver or meets the model, and ``apex`` is further than ``touch`` from
    it; the model's broad phase is padded by ``model.pad``. (An apex inside a closed model needs
    no test of its own: the star's other corners are cage vertices, outside it, so each of its
    faces would cross the model's surface, which the face test finds.)"""
    for j in range(first_face, end_face):
        t = cage.tris[star_faces[j]]
        a = _corner_or(cage.points[t[0]], t[0], v, apex)
        b = _corner_or(cage.points[t[1]], t[1], v, apex)
        c = _corner_or(cage.points[t[2]], t[2], v, apex)
        if is_sliver(a, b, c) or first_face_met(model, a, b, c, t, model.pad) >= 0:
            return False
    apex32 = wp.vec3(float(apex[0]), float(apex[1]), float(apex[2]))
    query = wp.mesh_query_point_no_sign(model.id, apex32, touch)
    if query.result:
        if wp.length(wp.mesh_eval_position(model.id, query.face, query.u, query.v) - apex32) <= touch:
            return False
    return True


@wp.kernel
def furthest_clear(
    model: MeshView,
    cage: MeshView,
    touch: float,
    vertices: wp.array(dtype=wp.int32),
    star_offsets: wp.array(dtype=wp.int32),
    star_faces: wp.array(dtype=wp.int32),
    targets: wp.array(dtype=wp.vec3d),
    num_steps: int,
    first_vertex: int,
    out_steps: wp.array(dtype=wp.int32),
):
    """For each vertex ``vertices[i]`` (thread ``i - first_vertex``): the largest ``k`` in
    ``1..num_steps`` such that the vertex can stand ``k / num_steps`` of the way to ``targets[i]``
    (:func:`_star_clear`, its neighbours where they are), or 0. Tried from the target back, so a
    vertex that can go all the way costs one test."""
    i = first_vertex + wp.tid()
    v = vertices[i]
    start = cage.points[v]
    found = int(0)
    for step in range(num_steps):
        k = num_steps - step
        apex = start + (targets[i] - start) * (wp.float64(k) / wp.float64(num_steps))
        if _star_clear(model, cage, touch, star_faces, star_offsets[i], star_offsets[i + 1], v, apex):
            found = k
            break
    out_steps[i] = found


@wp.func
def _distance_to(mesh: MeshView, p: wp.vec3d) -> wp.float64:
    """Distance from ``p`` to ``mesh`` (its float32 BVH; the difference taken in float64)."""
    _, distance = nearest_face_distance(mesh, p)
    return distance


@wp.kernel
def trace_inward(
    model: MeshView,
    starts: wp.array(dtype=wp.vec3d),
    inward: wp.array(dtype=wp.vec3d),
    fallback: wp.array(dtype=wp.vec3d),
    clearance: wp.float64,
    reach: wp.float64,
    num_steps: int,
    out_targets: wp.array(dtype=wp.vec3d),
):
    """Sphere tracing from ``starts[i]`` along ``inward[i]`` to ``clearance`` from the model:
    ``num_steps`` steps, each the point's distance less ``clearance`` (so no point of the way comes
    nearer), ``reach`` times the starting distance in all at most; ``fallback[i]`` where the end
    is still further than twice ``clearance`` (the ray passed the model by)."""
    i = wp.tid()
    p = starts[i]
    d = _distance_to(model, p)
    left = reach * d
    zero = wp.float64(0.0)
    for _ in range(num_steps):
        step = wp.max(wp.min(d - clearance, left), zero)
        p = p + step * inward[i]
        left = left - step
        d = _distance_to(model, p)
    if d > wp.float64(2.0) * clearance:
        p = fallback[i]
    out_targets[i] = p


@wp.func
def _triple(a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> wp.float64:
    return wp.dot(a, wp.cross(b, c))


@wp.func
def _in_box(p: wp.vec3d, low: wp.vec3d, high: wp.vec3d) -> bool:
    return (p[0] >= low[0] and p[1] >= low[1] and p[2] >= low[2]
            and p[0] <= high[0] and p[1] <= high[1] and p[2] <= high[2])


@wp.kernel
def tets_hold_no_vertex(
    model: MeshView,
    a: wp.array(dtype=wp.vec3d),
    b: wp.array(dtype=wp.vec3d),
    c: wp.array(dtype=wp.vec3d),
    apex: wp.array(dtype=wp.vec3d),
    out_clear: wp.array(dtype=wp.int32),
):
    """1 where no vertex of the model lies strictly inside the tetrahedron ``a[i] b[i] c[i]
    apex[i]`` (the space a split face's new vertex sweeps on its way to ``apex``), else 0; a flat
    tetrahedron holds nothing. The model's faces whose boxes meet the tetrahedron's (its BVH) give
    the vertices to test; each is tested in float64 by its barycentric coordinates (Cramer's rule)."""
    i = wp.tid()
    out_clear[i] = 1
    d = apex[i]
    e0 = a[i] - d
    e1 = b[i] - d
    e2 = c[i] - d
    det = _triple(e0, e1, e2)
    if det == wp.float64(0.0):
        return
    low = wp.min(wp.min(a[i], b[i]), wp.min(c[i], d))
    high = wp.max(wp.max(a[i], b[i]), wp.max(c[i], d))
    query = wp.mesh_query_aabb(model.id, _box_low(low, low, low, model.pad), _box_high(high, high, high, model.pad))
    zero = wp.float64(0.0)
    one = wp.float64(1.0)
    face = int(0)
    while wp.mesh_query_next(query, face):
        t = model.tris[face]
        for k in range(3):
            p = model.points[t[k]]
            if not _in_box(p, low, high):
                continue
            q = p - d
            w0 = _triple(q, e1, e2) / det
            w1 = _triple(e0, q, e2) / det
            w2 = _triple(e0, e1, q) / det
            if w0 > zero and w1 > zero and w2 > zero and w0 + w1 + w2 < one:
                out_clear[i] = 0
                return
