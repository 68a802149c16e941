"""Intersection predicates and BVH queries.

Broad phase: the float32 BVH of a ``wp.Mesh`` with padded boxes. Decision: orientation tests in
float64 on float64 copies of the vertex positions, closed (touching counts as intersecting), so a
"clear" answer is conservative. An orientation within ``ORIENT_TOLERANCE`` of zero, relative to
the product of the edge lengths that bound it, counts as zero: float64 rounding is far below that,
so the answer does not depend on the order in which a triangle's vertices are given; a segment end
within ``COPLANAR_TOLERANCE`` of a triangle's plane is on it (2D tests decide), which keeps
near-coplanar neighbours, common on flat CAD faces, from reading as intersecting.

Shared vertices: when both sides come from one mesh (cage self-intersection) an edge is not tested
against a triangle that shares one of its vertices (they touch there by construction); two
triangles sharing a vertex or an edge then intersect beyond it through an edge that shares nothing
with the other, which is tested, or by lying in one plane with an edge of one entering the angle of
the other at the shared vertex (an overlap, or a fold of 180 degrees), which is tested too.
"""

import warp as wp

from .meshes import MeshView
from .quality import is_sliver

# ---------------------------------------------------------------------------------------------
# Predicates
# ---------------------------------------------------------------------------------------------


ORIENT_TOLERANCE = wp.constant(wp.float64(1.0e-12))  # an orientation this small (relative) is 0
COPLANAR_TOLERANCE = wp.constant(wp.float64(1.0e-10))  # a segment end this close (relative) is on the plane


@wp.func
def _orient(a: wp.vec3d, b: wp.vec3d, c: wp.vec3d, d: wp.vec3d) -> wp.float64:
    """Six times the signed volume of the tetrahedron (a, b, c, d), 0 within rounding."""
    u = a - d
    v = b - d
    w = c - d
    value = wp.dot(u, wp.cross(v, w))
    if wp.abs(value) <= ORIENT_TOLERANCE * wp.length(u) * wp.length(v) * wp.length(w):
        return wp.float64(0.0)
    return value


@wp.func
def _on_plane(p: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> wp.float64:
    """Signed distance-like value of ``p`` to the plane of (a, b, c): 0 when within
    ``COPLANAR_TOLERANCE`` of the triangle's size, else the orientation."""
    u = p - a
    n = wp.cross(b - a, c - a)
    value = wp.dot(u, n)
    size = wp.max(wp.max(wp.length(b - a), wp.length(c - a)), wp.length(c - b))
    if wp.abs(value) <= COPLANAR_TOLERANCE * wp.length(n) * wp.max(size, wp.length(u)):
        return wp.float64(0.0)
    return value


@wp.func
def _orient2(a: wp.vec2d, b: wp.vec2d, c: wp.vec2d) -> wp.float64:
    u = b - a
    v = c - a
    value = u[0] * v[1] - u[1] * v[0]
    if wp.abs(value) <= ORIENT_TOLERANCE * wp.length(u) * wp.length(v):
        return wp.float64(0.0)
    return value


@wp.func
def _drop_axis(p: wp.vec3d, axis: int) -> wp.vec2d:
    if axis == 0:
        return wp.vec2d(p[1], p[2])
    if axis == 1:
        return wp.vec2d(p[0], p[2])
    return wp.vec2d(p[0], p[1])


@wp.func
def _normal_axis(a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> int:
    """The axis along which the triangle's normal is largest: projecting it away keeps the area."""
    n = wp.cross(b - a, c - a)
    if wp.abs(n[0]) >= wp.abs(n[1]) and wp.abs(n[0]) >= wp.abs(n[2]):
        return 0
    if wp.abs(n[1]) >= wp.abs(n[2]):
        return 1
    return 2


@wp.func
def _segments_meet_2d(p: wp.vec2d, q: wp.vec2d, a: wp.vec2d, b: wp.vec2d) -> bool:
    zero = wp.float64(0.0)
    d1 = _orient2(a, b, p)
    d2 = _orient2(a, b, q)
    d3 = _orient2(p, q, a)
    d4 = _orient2(p, q, b)
    if ((d1 > zero and d2 > zero) or (d1 < zero and d2 < zero)) or (
        (d3 > zero and d4 > zero) or (d3 < zero and d4 < zero)
    ):
        return False
    if d1 == zero and d2 == zero and d3 == zero and d4 == zero:
        # collinear: overlap of the 1D intervals on the longer axis
        ax = 0
        if wp.abs(q[1] - p[1]) + wp.abs(b[1] - a[1]) > wp.abs(q[0] - p[0]) + wp.abs(b[0] - a[0]):
            ax = 1
        return wp.max(wp.min(p[ax], q[ax]), wp.min(a[ax], b[ax])) <= wp.min(wp.max(p[ax], q[ax]), wp.max(a[ax], b[ax]))
    return True


@wp.func
def _point_in_triangle_2d(p: wp.vec2d, a: wp.vec2d, b: wp.vec2d, c: wp.vec2d) -> bool:
    zero = wp.float64(0.0)
    s1 = _orient2(a, b, p)
    s2 = _orient2(b, c, p)
    s3 = _orient2(c, a, p)
    return (s1 >= zero and s2 >= zero and s3 >= zero) or (s1 <= zero and s2 <= zero and s3 <= zero)


@wp.func
def _coplanar_segment_hits_triangle(p: wp.vec3d, q: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> bool:
    axis = _normal_axis(a, b, c)
    p2 = _drop_axis(p, axis)
    q2 = _drop_axis(q, axis)
    a2 = _drop_axis(a, axis)
    b2 = _drop_axis(b, axis)
    c2 = _drop_axis(c, axis)
    if _point_in_triangle_2d(p2, a2, b2, c2):
        return True
    return _segments_meet_2d(p2, q2, a2, b2) or _segments_meet_2d(p2, q2, b2, c2) or _segments_meet_2d(p2, q2, c2, a2)


@wp.func
def _coplanar_point_in_triangle(p: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> bool:
    axis = _normal_axis(a, b, c)
    return _point_in_triangle_2d(_drop_axis(p, axis), _drop_axis(a, axis), _drop_axis(b, axis), _drop_axis(c, axis))


@wp.func
def segment_hits_triangle(p: wp.vec3d, q: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> bool:
    """Closed segment [p, q] against closed triangle (a, b, c); touching counts.

    An end within ``COPLANAR_TOLERANCE`` of the plane is on it: both ends on it is the coplanar
    case (2D overlap), one end on it meets the triangle only at that end. Otherwise the segment
    crosses the plane, and meets the triangle when the three edge orientations agree.
    """
    zero = wp.float64(0.0)
    s1 = _on_plane(p, a, b, c)
    s2 = _on_plane(q, a, b, c)
    if s1 == zero and s2 == zero:
        return _coplanar_segment_hits_triangle(p, q, a, b, c)
    if s1 == zero:
        return _coplanar_point_in_triangle(p, a, b, c)
    if s2 == zero:
        return _coplanar_point_in_triangle(q, a, b, c)
    if (s1 > zero and s2 > zero) or (s1 < zero and s2 < zero):
        return False
    t1 = _orient(p, q, a, b)
    t2 = _orient(p, q, b, c)
    t3 = _orient(p, q, c, a)
    return (t1 >= zero and t2 >= zero and t3 >= zero) or (t1 <= zero and t2 <= zero and t3 <= zero)


@wp.func
def _shares(i: int, j: int, t: wp.vec3i) -> bool:
    return i == t[0] or i == t[1] or i == t[2] or j == t[0] or j == t[1] or j == t[2]


@wp.func
def _corner(p0: wp.vec3d, p1: wp.vec3d, p2: wp.vec3d, k: int) -> wp.vec3d:
    if k == 0:
        return p0
    if k == 1:
        return p1
    return p2


@wp.func
def _in_wedge(p: wp.vec3d, v: wp.vec3d, e1: wp.vec3d, e2: wp.vec3d, axis: int) -> bool:
    """Whether the direction ``p - v``, in the plane of the wedge at ``v`` between the directions
    ``e1 - v`` and ``e2 - v`` (a triangle's angle, below 180 degrees), lies in the closed wedge."""
    o = _drop_axis(v, axis)
    q = _drop_axis(p, axis)
    x = _drop_axis(e1, axis)
    y = _drop_axis(e2, axis)
    side = _orient2(o, x, y)
    s1 = _orient2(o, x, q)
    s2 = _orient2(o, q, y)
    zero = wp.float64(0.0)
    if side > zero:
        return s1 >= zero and s2 >= zero
    return s1 <= zero and s2 <= zero


@wp.func
def _overlap_beyond_shared(
    a0: wp.vec3d, a1: wp.vec3d, a2: wp.vec3d, ia: wp.vec3i,
    b0: wp.vec3d, b1: wp.vec3d, b2: wp.vec3d, ib: wp.vec3i,
) -> bool:
    """Whether an edge of A from a vertex it shares with B runs into B's angle there, in B's plane.

    Faces of one mesh that share a vertex meet there by construction; they overlap beyond it
    exactly when (coplanar) one's edge from the shared vertex enters the other's angle, or when a
    non-shared edge crosses the other face, which the edge tests find. An edge both faces share
    is skipped: a fold of 180 degrees shows as the other edge entering the angle.
    """
    axis = _normal_axis(b0, b1, b2)
    for i in range(3):
        for j in range(3):
            if ia[i] == ib[j]:
                v = _corner(a0, a1, a2, i)
                e1 = _corner(b0, b1, b2, (j + 1) % 3)
                e2 = _corner(b0, b1, b2, (j + 2) % 3)
                for step in range(1, 3):
                    k = (i + step) % 3
                    shared = ia[k] == ib[0] or ia[k] == ib[1] or ia[k] == ib[2]
                    p = _corner(a0, a1, a2, k)
                    if not shared and _on_plane(p, b0, b1, b2) == wp.float64(0.0):
                        if _in_wedge(p, v, e1, e2, axis):
                            return True
    return False


@wp.func
def triangles_intersect(
    a0: wp.vec3d, a1: wp.vec3d, a2: wp.vec3d, ia: wp.vec3i,
    b0: wp.vec3d, b1: wp.vec3d, b2: wp.vec3d, ib: wp.vec3i,
    skip_shared: int,
) -> bool:
    """Closed triangle-triangle test as six edge-triangle tests.

    With ``skip_shared`` set, the triangles are faces of one mesh: an edge is skipped against a
    triangle it shares a vertex id with (they touch there by construction), and faces that share
    vertices are tested for overlap beyond them instead (:func:`_overlap_beyond_shared`); ids are
    ignored otherwise.
    """
    if skip_shared == 0 or not _shares(ia[0], ia[1], ib):
        if segment_hits_triangle(a0, a1, b0, b1, b2):
            return True
    if skip_shared == 0 or not _shares(ia[1], ia[2], ib):
        if segment_hits_triangle(a1, a2, b0, b1, b2):
            return True
    if skip_shared == 0 or not _shares(ia[2], ia[0], ib):
        if segment_hits_triangle(a2, a0, b0, b1, b2):
            return True
    if skip_shared == 0 or not _shares(ib[0], ib[1], ia):
        if segment_hits_triangle(b0, b1, a0, a1, a2):
            return True
    if skip_shared == 0 or not _shares(ib[1], ib[2], ia):
        if segment_hits_triangle(b1, b2, a0, a1, a2):
            return True
    if skip_shared == 0 or not _shares(ib[2], ib[0], ia):
        if segment_hits_triangle(b2, b0, a0, a1, a2):
            return True
    if skip_shared != 0:
        return _overlap_beyond_shared(a0, a1, a2, ia, b0, b1, b2, ib) or _overlap_beyond_shared(
            b0, b1, b2, ib, a0, a1, a2, ia
        )
    return False


@wp.func
def _box_low(a: wp.vec3d, b: wp.vec3d, c: wp.vec3d, pad: float) -> wp.vec3:
    lo = wp.min(wp.min(a, b), c)
    return wp.vec3(float(lo[0]) - pad, float(lo[1]) - pad, float(lo[2]) - pad)


@wp.func
def _box_high(a: wp.vec3d, b: wp.vec3d, c: wp.vec3d, pad: float) -> wp.vec3:
    hi = wp.max(wp.max(a, b), c)
    return wp.vec3(float(hi[0]) + pad, float(hi[1]) + pad, float(hi[2]) + pad)


@wp.func
def triangle_hits_mesh(
    mesh: MeshView,
    owner: wp.array(dtype=wp.int32),
    self_owner: int,
    a: wp.vec3d, b: wp.vec3d, c: wp.vec3d, ids: wp.vec3i,
    skip_shared: int,
    pad: float,
) -> int:
    """Index of a face of ``mesh`` that the triangle (a, b, c) intersects, or -1; the broad phase
    pads the triangle's box by ``pad``.

    Faces whose ``owner`` equals ``self_owner`` (>= 0) are ignored: they are being replaced.
    """
    query = wp.mesh_query_aabb(mesh.id, _box_low(a, b, c, pad), _box_high(a, b, c, pad))
    face = int(0)
    while wp.mesh_query_next(query, face):
        if self_owner >= 0 and owner[face] == self_owner:
            continue
        t = mesh.tris[face]
        if triangles_intersect(a, b, c, ids, mesh.points[t[0]], mesh.points[t[1]], mesh.points[t[2]], t, skip_shared):
            return face
    return -1


# ---------------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------------


@wp.kernel
def faces_vs_mesh(
    mesh: MeshView,
    points: wp.array(dtype=wp.vec3d),
    tris: wp.array(dtype=wp.vec3i),
    which: wp.array(dtype=wp.int32),
    skip_shared: int,
    out_face: wp.array(dtype=wp.int32),
):
    """For faces ``tris[which[i]]``: the index of a face of ``mesh`` it intersects, or -1.

    Between two meshes (``skip_shared`` 0) pairs apart by more than ``mesh.pad`` are passed over
    first (:func:`first_face_met`); within one mesh every candidate goes to
    :func:`triangle_hits_mesh`.
    """
    i = wp.tid()
    f = which[i]
    t = tris[f]
    if skip_shared == 0:
        out_face[i] = first_face_met(mesh, points[t[0]], points[t[1]], points[t[2]], t, mesh.pad)
    else:
        out_face[i] = triangle_hits_mesh(
            mesh, which, -1, points[t[0]], points[t[1]], points[t[2]], t, skip_shared, mesh.pad,
        )


@wp.kernel
def segments_vs_mesh(
    mesh: MeshView,
    points: wp.array(dtype=wp.vec3d),
    segments: wp.array(dtype=wp.vec2i),
    out_face: wp.array(dtype=wp.int32),
):
    """For segments between ``points``: a face of ``mesh`` that the segment crosses, or -1."""
    i = wp.tid()
    s = segments[i]
    p = points[s[0]]
    q = points[s[1]]
    pad = mesh.pad
    query = wp.mesh_query_aabb(mesh.id, _box_low(p, q, p, pad), _box_high(p, q, p, pad))
    face = int(0)
    out_face[i] = -1
    while wp.mesh_query_next(query, face):
        t = mesh.tris[face]
        if segment_hits_triangle(p, q, mesh.points[t[0]], mesh.points[t[1]], mesh.points[t[2]]):
            out_face[i] = face
            return


# what rules a candidate apex out (bits of ``evaluate_fans``'s flags); 0 is a clear candidate
HITS_MODEL = wp.constant(1)
HITS_CAGE = wp.constant(2)
FOLDS = wp.constant(4)
APEX_INSIDE = wp.constant(8)


@wp.struct
class FanArrays:
    """The fans of one launch of :func:`evaluate_fans`, on the device.

    Fan ``s`` replaces the cage faces whose ``owner`` is ``s`` by the triangles ``(x, y, apex)``
    for its pairs ``pairs[offsets[s]:offsets[s + 1]]``; its apex is the cage vertex ``apex_id[s]``
    (or -1 for a new one). Per pair ``j``: the unit normal of the face outside the fan across
    ``(x, y)`` (``outer_normal``) and the cosine below which a new triangle folds over it
    (``fold_cos``).
    """

    owner: wp.array(dtype=wp.int32)
    apex_id: wp.array(dtype=wp.int32)
    offsets: wp.array(dtype=wp.int32)
    pairs: wp.array(dtype=wp.vec2i)
    outer_normal: wp.array(dtype=wp.vec3d)
    fold_cos: wp.array(dtype=wp.float64)


@wp.struct
class ApexCandidates:
    """Where :func:`evaluate_fans` tries each fan's apex: candidate ``(s, d, k)`` at
    ``start[i] + (k + 1) * step[s] * dirs[i]``, ``i = s * num_dirs + d``, ``k < num_steps``."""

    start: wp.array(dtype=wp.vec3d)
    dirs: wp.array(dtype=wp.vec3d)
    step: wp.array(dtype=wp.float64)
    num_dirs: int
    num_steps: int


@wp.kernel
def evaluate_fans(
    model: MeshView,
    cage: MeshView,
    fans: FanArrays,
    candidates: ApexCandidates,
    touch: float,
    first_candidate: int,
    out_bad_area: wp.array(dtype=wp.float64),
    out_flags: wp.array(dtype=wp.int32),
):
    """Test every candidate apex position of every fan against the model and the cage.

    The fans are ``fans`` (:class:`FanArrays`), their apex positions ``candidates``
    (:class:`ApexCandidates`). Outputs per candidate: flags, and the area of its triangles that
    intersect the model. Both meshes' broad phases are padded by ``cage.pad``. Flags:

    - ``FOLDS``: a triangle folded over its outer neighbour (the cosine of their normals at most
      ``fans.fold_cos[j]``), or a sliver (an angle below ``MIN_ANGLE_DEGREES``, :mod:`.quality`);
    - ``HITS_CAGE``: a triangle meets the rest of the cage;
    - ``HITS_MODEL``: a triangle meets the model;
    - ``APEX_INSIDE``: the apex is inside the model (by the model's fast winding number, when
      ``model.is_signed``; the model needs ``support_winding_number=True``) or within ``touch`` of it.

    A candidate is usable when none but ``HITS_MODEL`` is set. ``FOLDS`` or ``HITS_CAGE`` ends
    its test (``HITS_MODEL`` and the area are then partial: nothing reads them for an unusable
    candidate), and ``APEX_INSIDE`` is only tested when neither is set.

    Thread ``i`` tests candidate ``first_candidate + i`` (a launch split across CPU cores,
    :func:`warpcage.launch.launch_rows`).
    """
    num_dirs = candidates.num_dirs
    num_steps = candidates.num_steps
    c = first_candidate + wp.tid()
    s = c // (num_dirs * num_steps)
    d = (c // num_steps) % num_dirs
    k = c % num_steps
    i = s * num_dirs + d
    apex = candidates.start[i] + candidates.dirs[i] * (wp.float64(k + 1) * candidates.step[s])
    pad = cage.pad
    flags = int(0)
    bad_area = wp.float64(0.0)
    for j in range(fans.offsets[s], fans.offsets[s + 1]):
        pair = fans.pairs[j]
        x = cage.points[pair[0]]
        y = cage.points[pair[1]]
        ids = wp.vec3i(pair[0], pair[1], fans.apex_id[s])
        normal = wp.cross(y - x, apex - x)
        length = wp.length(normal)
        if is_sliver(x, y, apex) or wp.dot(normal, fans.outer_normal[j]) <= fans.fold_cos[j] * length:
            flags = flags | FOLDS
            break
        if triangle_hits_mesh(cage, fans.owner, s, x, y, apex, ids, 1, pad) >= 0:
            flags = flags | HITS_CAGE
            break
        if first_face_met(model, x, y, apex, ids, pad) >= 0:
            flags = flags | HITS_MODEL
            bad_area += wp.float64(0.5) * length
    if (flags & (HITS_CAGE | FOLDS)) == 0:  # only a usable candidate needs the (costlier) sign query
        apex32 = wp.vec3(float(apex[0]), float(apex[1]), float(apex[2]))
        query = wp.mesh_query_point_sign_winding_number(model.id, apex32, 1.0e30)
        if query.sign < 0.0 and model.is_signed != 0:
            flags = flags | APEX_INSIDE
        elif query.result:
            if wp.length(wp.mesh_eval_position(model.id, query.face, query.u, query.v) - apex32) <= touch:
                flags = flags | APEX_INSIDE
    out_bad_area[c] = bad_area
    out_flags[c] = flags


# ---------------------------------------------------------------------------------------------
# Two meshes: candidates apart by a margin are passed over before the exact test
# ---------------------------------------------------------------------------------------------


@wp.func
def _beyond_plane(a: wp.vec3d, b: wp.vec3d, c: wp.vec3d, p: wp.vec3d, q: wp.vec3d, r: wp.vec3d, margin: float) -> bool:
    """Whether ``p``, ``q`` and ``r`` all lie more than ``margin`` from the plane of (a, b, c), on
    the same side (never for a degenerate (a, b, c))."""
    n = wp.cross(b - a, c - a)
    m = wp.float64(margin) * wp.length(n)
    if m == wp.float64(0.0):
        return False
    dp = wp.dot(p - a, n)
    dq = wp.dot(q - a, n)
    dr = wp.dot(r - a, n)
    return (dp > m and dq > m and dr > m) or (dp < -m and dq < -m and dr < -m)


@wp.func
def first_face_met(
    mesh: MeshView,
    a: wp.vec3d, b: wp.vec3d, c: wp.vec3d, ids: wp.vec3i,
    pad: float,
) -> int:
    """Index of a face of ``mesh`` that the triangle (a, b, c) of another mesh intersects, or -1:
    the same face as :func:`triangle_hits_mesh` with ``skip_shared`` 0 and no owners.

    A candidate whose three vertices lie more than ``pad`` beyond the triangle's plane, on one
    side, or with the triangle beyond its own plane, cannot meet it: :func:`triangles_intersect`
    would say so too, its tolerances (1e-10 of the triangles' sizes) being far below ``pad``. Most
    candidates of a cage face offset from the model are such, and this test is a few dot products
    against the twelve plane tests of the exact one.
    """
    query = wp.mesh_query_aabb(mesh.id, _box_low(a, b, c, pad), _box_high(a, b, c, pad))
    face = int(0)
    while wp.mesh_query_next(query, face):
        t = mesh.tris[face]
        p = mesh.points[t[0]]
        q = mesh.points[t[1]]
        r = mesh.points[t[2]]
        if _beyond_plane(a, b, c, p, q, r, pad) or _beyond_plane(p, q, r, a, b, c, pad):
            continue
        if triangles_intersect(a, b, c, ids, p, q, r, t, 0):
            return face
    return -1
