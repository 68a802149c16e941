"""Mean value and Green coordinates of points with respect to a closed triangle cage, and the
deformation they define.

Binding (one thread per model point, a loop over all cage faces, float64 throughout):

- :func:`mean_value_coordinates`: Ju, Schaefer and Warren, *Mean value coordinates for closed
  triangular meshes* (SIGGRAPH 2005), the paper's robust pseudo-code. Two changes keep it accurate
  to rounding close to the cage: the angles are ``2 atan2(|a - b|, |a + b|)`` instead of
  ``2 asin(|a - b| / 2)``, and the sines of the spherical angles come from the determinant,
  ``s_i = det(u) / (sin θ_{i+1} sin θ_{i-1})``, instead of ``sqrt(1 - c_i²)``, which loses all
  digits where the point nears a face. The paper's two special cases are decided geometrically:
  a point within ``eps`` of a face (the ``|π - h| < ε`` branch) gets the barycentric
  coordinates of its closest point on that face, and a face seen edge-on from a point beside it
  (the ``|s_i| ≤ ε`` branch) is skipped, as its weights vanish there.
- :func:`green_coordinates`: Lipman, Levin and Cohen-Or, *Green coordinates* (SIGGRAPH 2008),
  vertex coordinates φ and face coordinates ψ. ψ is the paper's sum of ``GCTriInt`` (with the
  ``- sqrt(c) β`` term of its published correction, and its log and cot terms written without
  cancellation). φ is the same double-layer integral as the paper's, written with the face's
  solid angle and edge integrals, which keeps it accurate near the face's plane where the
  paper's quotient ``(N·w) / (N·v)`` cancels. A point on the cage gets the limit from inside:
  the double layer's jump ``1 - Σφ`` added to its face's barycentric coordinates.

Both report, per point, whether it lies inside the cage (generalized winding number ≥ 1/2), on
it, or outside.

Deformation (one launch, no host round trip, so it can sit in a simulation step or a CUDA graph):
:func:`deform_mvc` and :func:`deform_green`, built on the ``@wp.func`` helpers
:func:`deform_point_mvc`, :func:`deform_point_green` and :func:`green_face_vector`, which user
kernels can call directly. The deformed cage may be ``wp.vec3`` or ``wp.vec3d``, and so may the
output.
"""

from typing import Any

import warp as wp

from .winding import solid_angle

INSIDE = wp.constant(0)
ON_CAGE = wp.constant(1)
OUTSIDE = wp.constant(2)

#: A face is skipped when the point lies this close to its plane, relative to its distance from
#: the face (an edge-on face: its weights are below this ratio, and their formula is unstable).
EDGE_ON = wp.constant(wp.float64(1.0e-7))

_PI = wp.constant(wp.float64(3.141592653589793))


# Shared geometry
# --------------------------------------------------------------------------------------------


@wp.func
def _angle(a: wp.vec3d, b: wp.vec3d) -> wp.float64:
    """Angle between unit vectors ``a`` and ``b``, accurate for all angles."""
    return wp.float64(2.0) * wp.atan2(wp.length(a - b), wp.length(a + b))


@wp.func
def _closest_barycentric(p: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> wp.vec3d:
    """Barycentric coordinates of the point of triangle ``(a, b, c)`` closest to ``p``
    (Ericson, *Real-Time Collision Detection*, 5.1.5)."""
    zero = wp.float64(0.0)
    one = wp.float64(1.0)
    ab = b - a
    ac = c - a
    d1 = wp.dot(ab, p - a)
    d2 = wp.dot(ac, p - a)
    if d1 <= zero and d2 <= zero:
        return wp.vec3d(one, zero, zero)
    d3 = wp.dot(ab, p - b)
    d4 = wp.dot(ac, p - b)
    if d3 >= zero and d4 <= d3:
        return wp.vec3d(zero, one, zero)
    vc = d1 * d4 - d3 * d2
    if vc <= zero and d1 >= zero and d3 <= zero:
        v = d1 / (d1 - d3)
        return wp.vec3d(one - v, v, zero)
    d5 = wp.dot(ab, p - c)
    d6 = wp.dot(ac, p - c)
    if d6 >= zero and d5 <= d6:
        return wp.vec3d(zero, zero, one)
    vb = d5 * d2 - d1 * d6
    if vb <= zero and d2 >= zero and d6 <= zero:
        w = d2 / (d2 - d6)
        return wp.vec3d(one - w, zero, w)
    va = d3 * d6 - d5 * d4
    if va <= zero and d4 - d3 >= zero and d5 - d6 >= zero:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return wp.vec3d(zero, one - w, w)
    v = vb / (va + vb + vc)
    w = vc / (va + vb + vc)
    return wp.vec3d(one - v - w, v, w)


@wp.func
def _face_case(x: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d, eps: wp.float64):
    """How a face is treated for point ``x``: 0 regular; 1 ``x`` lies on it (within ``eps``), with
    the barycentric coordinates of its closest point; 2 seen edge-on from beside it, skipped."""
    n = wp.normalize(wp.cross(b - a, c - a))
    height = wp.abs(wp.dot(x - a, n))
    nearest = wp.min(wp.min(wp.length(a - x), wp.length(b - x)), wp.length(c - x))
    bary = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
    if height > eps and height > EDGE_ON * nearest:
        return 0, bary
    bary = _closest_barycentric(x, a, b, c)
    distance = wp.length(x - (bary[0] * a + bary[1] * b + bary[2] * c))
    if distance <= eps:
        return 1, bary
    if height <= EDGE_ON * distance:
        return 2, bary
    return 0, bary


@wp.func
def _clear_row(out: wp.array2d(dtype=Any), row: int):
    for j in range(out.shape[1]):
        out[row, j] = out.dtype(0.0)


@wp.func
def _side(total_solid_angle: wp.float64) -> int:
    """INSIDE or OUTSIDE by the generalized winding number, the total solid angle over 4π."""
    if total_solid_angle >= wp.float64(2.0) * _PI:
        return INSIDE
    return OUTSIDE


# Mean value coordinates
# --------------------------------------------------------------------------------------------


@wp.func
def _mvc_face(x: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> wp.vec3d:
    """Unnormalized mean value weights of the corners of face ``(a, b, c)`` at ``x``."""
    d = wp.vec3d(wp.length(a - x), wp.length(b - x), wp.length(c - x))
    u0 = (a - x) / d[0]
    u1 = (b - x) / d[1]
    u2 = (c - x) / d[2]
    theta = wp.vec3d(_angle(u1, u2), _angle(u2, u0), _angle(u0, u1))
    sin_t = wp.vec3d(wp.sin(theta[0]), wp.sin(theta[1]), wp.sin(theta[2]))
    cos_t = wp.vec3d(wp.cos(theta[0]), wp.cos(theta[1]), wp.cos(theta[2]))
    det = wp.dot(u0, wp.cross(u1, u2))
    w = wp.vec3d()
    for i in range(3):
        i1 = (i + 1) % 3
        i2 = (i + 2) % 3
        # cosines of the spherical angles at the corners after and before i
        c1 = (cos_t[i1] - cos_t[i2] * cos_t[i]) / (sin_t[i2] * sin_t[i])
        c2 = (cos_t[i2] - cos_t[i] * cos_t[i1]) / (sin_t[i] * sin_t[i1])
        w[i] = (theta[i] - c1 * theta[i2] - c2 * theta[i1]) * sin_t[i] / (d[i] * det)
    return w


@wp.kernel
def mean_value_coordinates(
    points: wp.array(dtype=wp.vec3d),
    cage_points: wp.array(dtype=wp.vec3d),
    cage_tris: wp.array(dtype=wp.vec3i),
    eps: wp.float64,
    row0: int,
    out_weights: wp.array2d(dtype=wp.float64),
    out_status: wp.array(dtype=wp.int32),
):
    """Mean value coordinates of ``points[i]`` into row ``row0 + i`` of ``out_weights``
    (#points, #cage vertices), which must hold zeros; status INSIDE / ON_CAGE / OUTSIDE."""
    i = wp.tid()
    row = row0 + i
    x = points[i]
    total = wp.float64(0.0)
    solid = wp.float64(0.0)
    for f in range(cage_tris.shape[0]):
        t = cage_tris[f]
        a = cage_points[t[0]]
        b = cage_points[t[1]]
        c = cage_points[t[2]]
        case, bary = _face_case(x, a, b, c, eps)
        if case == 1:  # on the cage: linear interpolation on the face
            _clear_row(out_weights, row)
            for k in range(3):
                out_weights[row, t[k]] = bary[k]
            out_status[i] = ON_CAGE
            return
        solid += solid_angle(x, a, b, c)
        if case == 0:
            w = _mvc_face(x, a, b, c)
            for k in range(3):
                out_weights[row, t[k]] = out_weights[row, t[k]] + w[k]
            total += w[0] + w[1] + w[2]
    for j in range(out_weights.shape[1]):
        out_weights[row, j] = out_weights[row, j] / total
    out_status[i] = _side(solid)


# Green coordinates
# --------------------------------------------------------------------------------------------


@wp.func
def _gc_tri_int(p: wp.vec3d, v1: wp.vec3d, v2: wp.vec3d, eta: wp.vec3d) -> wp.float64:
    """The paper's ``GCTriInt``: ``-1/(4π)`` times the integral of ``1 / |ξ - η|`` over the
    triangle ``(p, v1, v2)`` where ``η`` projects onto ``p`` in the triangle's plane."""
    zero = wp.float64(0.0)
    e = v2 - v1
    double_area = wp.length(wp.cross(v1 - p, v2 - p))
    if double_area <= wp.float64(1.0e-15) * (wp.length_sq(v1 - p) + wp.length_sq(v2 - p)):
        return zero  # degenerate: p on the line through v1, v2
    alpha = wp.atan2(wp.length(wp.cross(e, p - v1)), wp.dot(e, p - v1))
    beta = wp.atan2(double_area, wp.dot(v1 - p, v2 - p))
    lam = wp.length_sq(wp.cross(e, p - v1)) / wp.length_sq(e)  # squared distance of p to the line
    c = wp.length_sq(p - eta)
    sqrt_c = wp.sqrt(c)
    sqrt_lam = wp.sqrt(lam)
    integral = wp.vec2d()
    for k in range(2):
        theta = _PI - alpha - wp.float64(k) * beta
        s = wp.sin(theta)
        half_s = wp.sin(theta * wp.float64(0.5))
        half_c = wp.cos(theta * wp.float64(0.5))
        # the paper's S² / (1 - C)² is cot²(θ/2); its 1 - 2cC / D is (c(1 - C) + λ + r) / D
        root = wp.sqrt(lam * lam + lam * c * s * s)
        ratio = ((wp.float64(2.0) * c * half_s * half_s + lam + root)
                 / (wp.float64(2.0) * c * half_c * half_c + lam + root))
        log_term = wp.log(wp.float64(2.0) * sqrt_lam * (half_c * half_c) / (half_s * half_s) * ratio)
        atan_term = wp.float64(2.0) * sqrt_c * wp.atan2(sqrt_c * wp.cos(theta), wp.sqrt(lam + s * s * c))
        integral[k] = -wp.sign(s) * wp.float64(0.5) * (atan_term + sqrt_lam * log_term)
    return -wp.abs(integral[0] - integral[1] - sqrt_c * beta) / (wp.float64(4.0) * _PI)


@wp.func
def _edge_integral(a: wp.vec3d, b: wp.vec3d) -> wp.float64:
    """Integral of ``1 / |ξ|`` along the segment ``a b``, ``log((r_a + r_b + L) / (r_a + r_b - L))``,
    with the denominator written without cancellation."""
    ra = wp.length(a)
    rb = wp.length(b)
    s = ra + rb + wp.length(b - a)
    return wp.log(s * s / (ra * rb * wp.length_sq(a / ra + b / rb)))


@wp.func
def _green_face(v0: wp.vec3d, v1: wp.vec3d, v2: wp.vec3d, n: wp.vec3d, omega: wp.float64):
    """Green coordinates of one face, corners ``v0, v1, v2`` relative to the point, unit outward
    normal ``n``, signed solid angle ``omega``: the face coordinate ψ (the paper's sum of
    ``GCTriInt`` over the three triangles the point's projection ``p`` makes with the edges) and
    the corners' vertex coordinates φ.

    φ_k, the double layer ``∫ Γ_k ∂G/∂n``, is written as ``(Γ_k(p) Ω + h ∇Γ_k · ∮ m / r) / 4π``
    (``h`` the point's height under the face, ``m`` the edges' outward normals), which is the
    paper's value without its cancellation where the point nears the face's plane."""
    origin = wp.vec3d()
    h = wp.dot(v0, n)
    p = h * n
    v = wp.mat33d(v0[0], v0[1], v0[2], v1[0], v1[1], v1[2], v2[0], v2[1], v2[2])
    double_area = wp.dot(wp.cross(v1 - v0, v2 - v0), n)
    signed = wp.float64(0.0)
    edges = wp.vec3d()
    for k in range(3):
        a = v[k]
        b = v[(k + 1) % 3]
        signed += wp.sign(wp.dot(wp.cross(a - p, b - p), n)) * _gc_tri_int(p, a, b, origin)
        edges += wp.cross(b - a, n) / wp.length(b - a) * _edge_integral(a, b)
    phi = wp.vec3d()
    for k in range(3):
        a = v[(k + 1) % 3]
        b = v[(k + 2) % 3]
        bary = wp.dot(wp.cross(a - p, b - p), n) / double_area
        phi[k] = (bary * omega + h * wp.dot(wp.cross(b - a, n), edges) / double_area) / (wp.float64(4.0) * _PI)
    return wp.abs(signed), phi


@wp.kernel
def green_coordinates(
    points: wp.array(dtype=wp.vec3d),
    cage_points: wp.array(dtype=wp.vec3d),
    cage_tris: wp.array(dtype=wp.vec3i),
    eps: wp.float64,
    row0: int,
    out_phi: wp.array2d(dtype=Any),
    out_psi: wp.array2d(dtype=Any),
    out_status: wp.array(dtype=wp.int32),
):
    """Green coordinates of ``points[i]``: vertex coordinates into row ``row0 + i`` of ``out_phi``
    (#points, #cage vertices), which must hold zeros, and face coordinates into ``out_psi``
    (#points, #cage faces), float32 or float64 (the sums in float64); the cage must be outward
    oriented."""
    i = wp.tid()
    row = row0 + i
    x = points[i]
    solid = wp.float64(0.0)
    on_face = int(-1)
    on_bary = wp.vec3d()
    for f in range(cage_tris.shape[0]):
        t = cage_tris[f]
        a = cage_points[t[0]]
        b = cage_points[t[1]]
        c = cage_points[t[2]]
        case, bary = _face_case(x, a, b, c, eps)
        if case == 1 and on_face < 0:
            on_face = f
            on_bary = bary
        omega = solid_angle(x, a, b, c)
        solid += omega
        psi, phi = _green_face(a - x, b - x, c - x, wp.normalize(wp.cross(b - a, c - a)), omega)
        out_psi[row, f] = out_psi.dtype(psi)
        if case != 1:  # faces seen edge-on are accurate in this form: no need to skip them
            for k in range(3):
                out_phi[row, t[k]] = out_phi[row, t[k]] + out_phi.dtype(phi[k])
    if on_face >= 0:  # the limit from inside: add the jump of the double layer
        total = wp.float64(0.0)
        for j in range(out_phi.shape[1]):
            total += wp.float64(out_phi[row, j])
        t = cage_tris[on_face]
        for k in range(3):
            out_phi[row, t[k]] = out_phi[row, t[k]] + out_phi.dtype((wp.float64(1.0) - total) * on_bary[k])
        out_status[i] = ON_CAGE
    else:
        out_status[i] = _side(solid)


@wp.kernel
def green_exterior(
    points: wp.array(dtype=wp.vec3d),
    rows: wp.array(dtype=wp.int32),
    cage_points: wp.array(dtype=wp.vec3d),
    cage_tris: wp.array(dtype=wp.vec3i),
    out_phi: wp.array2d(dtype=Any),
    out_psi: wp.array2d(dtype=Any),
):
    """Green coordinates of ``points[i]``, outside the cage, continued across the cage face
    nearest to it (Lipman et al. 2008, section 4): row ``rows[i]`` of ``out_phi`` / ``out_psi``
    gets ``φ += α`` on the face's corners and ``ψ += α_4`` on the face, where
    ``x = Σ α_k v_k + α_4 n`` (``α_k`` the barycentric coordinates of the point's projection on
    the face's plane, ``α_4`` its height). Outside, ``Σ φ v + Σ ψ n = 0`` for any similarity of
    the cage, so the sum follows the similarity exactly."""
    i = wp.tid()
    x = points[i]
    row = rows[i]
    best = int(0)
    best_d = wp.float64(1.0e300)
    for f in range(cage_tris.shape[0]):
        t = cage_tris[f]
        a = cage_points[t[0]]
        b = cage_points[t[1]]
        c = cage_points[t[2]]
        bary = _closest_barycentric(x, a, b, c)
        d = wp.length_sq(x - (bary[0] * a + bary[1] * b + bary[2] * c))
        if d < best_d:
            best_d = d
            best = f
    t = cage_tris[best]
    a = cage_points[t[0]]
    b = cage_points[t[1]]
    c = cage_points[t[2]]
    normal = wp.cross(b - a, c - a)
    double_area = wp.length(normal)
    n = normal / double_area
    h = wp.dot(x - a, n)
    q = x - h * n
    alpha0 = wp.dot(wp.cross(b - q, c - q), n) / double_area
    alpha1 = wp.dot(wp.cross(c - q, a - q), n) / double_area
    alpha = wp.vec3d(alpha0, alpha1, wp.float64(1.0) - alpha0 - alpha1)
    for k in range(3):
        out_phi[row, t[k]] = out_phi[row, t[k]] + out_phi.dtype(alpha[k])
    out_psi[row, best] = out_psi[row, best] + out_psi.dtype(h)


# Deformation
# --------------------------------------------------------------------------------------------


@wp.func
def as_vec3d(p: Any) -> wp.vec3d:
    """A ``wp.vec3`` or ``wp.vec3d`` as ``wp.vec3d``."""
    return wp.vec3d(wp.float64(p[0]), wp.float64(p[1]), wp.float64(p[2]))


@wp.func
def deform_point_mvc(weights: wp.array2d(dtype=Any), i: int, cage: wp.array(dtype=Any)) -> wp.vec3d:
    """Position of model point ``i``: the cage vertices weighted by row ``i`` of ``weights``
    (#points, #cage vertices), e.g. mean value coordinates."""
    x = wp.vec3d()
    for j in range(cage.shape[0]):
        x += wp.float64(weights[i, j]) * as_vec3d(cage[j])
    return x


@wp.func
def green_face_vector(cage: wp.array(dtype=Any), tri: wp.vec3i, rest: wp.vec4d) -> wp.vec3d:
    """``s_j n_j`` of a deformed face: its unit normal times Lipman et al.'s stretch factor.

    ``rest`` holds the rest face's ``(|u|², |v|², u·v, sqrt(8) area)`` with ``u, v`` its edges
    from corner 0 (see ``green_rest_frames`` in ``warpcage.deform``)."""
    a = as_vec3d(cage[tri[0]])
    u = as_vec3d(cage[tri[1]]) - a
    v = as_vec3d(cage[tri[2]]) - a
    normal = wp.cross(u, v)
    length = wp.length(normal)
    if length == wp.float64(0.0):
        return wp.vec3d()
    stretch = wp.length_sq(u) * rest[1] - wp.float64(2.0) * wp.dot(u, v) * rest[2] + wp.length_sq(v) * rest[0]
    return normal * (wp.sqrt(wp.max(stretch, wp.float64(0.0))) / (rest[3] * length))


@wp.func
def deform_point_green(
    phi: wp.array2d(dtype=Any),
    psi: wp.array2d(dtype=Any),
    i: int,
    cage: wp.array(dtype=Any),
    tris: wp.array(dtype=wp.vec3i),
    rest: wp.array(dtype=wp.vec4d),
) -> wp.vec3d:
    """Position of model point ``i`` by Green coordinates: ``Σ φ_ij v_j + Σ ψ_ik s_k n_k``."""
    x = deform_point_mvc(phi, i, cage)
    for k in range(tris.shape[0]):
        x += wp.float64(psi[i, k]) * green_face_vector(cage, tris[k], rest[k])
    return x


@wp.kernel
def green_face_vectors(cage: wp.array(dtype=Any), tris: wp.array(dtype=wp.vec3i), rest: wp.array(dtype=wp.vec4d),
                       out: wp.array(dtype=wp.vec3d)):
    """``out[k]`` = ``s_k n_k`` of deformed face ``k`` (:func:`green_face_vector`), once per deformation."""
    k = wp.tid()
    out[k] = green_face_vector(cage, tris[k], rest[k])


@wp.kernel
def deform_green_faces(
    phi: wp.array2d(dtype=Any),
    psi: wp.array2d(dtype=Any),
    cage: wp.array(dtype=Any),
    face_vectors: wp.array(dtype=wp.vec3d),
    out: wp.array(dtype=Any),
):
    """``out[i]`` = ``Σ φ_ij v_j + Σ ψ_ik f_k`` with the deformed faces' vectors ``f_k`` =
    ``s_k n_k`` computed once (:func:`green_face_vectors`): :func:`deform_green`'s result, without
    recomputing every face's vector for every point."""
    i = wp.tid()
    x = deform_point_mvc(phi, i, cage)
    for k in range(face_vectors.shape[0]):
        x += wp.float64(psi[i, k]) * face_vectors[k]
    out[i] = out.dtype(x)


@wp.kernel
def deform_mvc(weights: wp.array2d(dtype=Any), cage: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    """``out[i]`` = row ``i`` of ``weights`` applied to the deformed ``cage``."""
    i = wp.tid()
    out[i] = out.dtype(deform_point_mvc(weights, i, cage))


@wp.kernel
def deform_green(
    phi: wp.array2d(dtype=Any),
    psi: wp.array2d(dtype=Any),
    cage: wp.array(dtype=Any),
    tris: wp.array(dtype=wp.vec3i),
    rest: wp.array(dtype=wp.vec4d),
    out: wp.array(dtype=Any),
):
    """``out[i]`` = model point ``i`` moved by Green coordinates to the deformed ``cage``."""
    i = wp.tid()
    out[i] = out.dtype(deform_point_green(phi, psi, i, cage, tris, rest))


# compile every combination of float32 / float64 weights, cage and output at once, with the module
for _w in (wp.float32, wp.float64):
    _weights = wp.array2d(dtype=_w)
    wp.overload(green_coordinates, {"out_phi": _weights, "out_psi": _weights})
    wp.overload(green_exterior, {"out_phi": _weights, "out_psi": _weights})
    for _cage in (wp.vec3, wp.vec3d):
        if _w is wp.float32:
            wp.overload(green_face_vectors, {"cage": wp.array(dtype=_cage)})
        for _out in (wp.vec3, wp.vec3d):
            _io = {"cage": wp.array(dtype=_cage), "out": wp.array(dtype=_out)}
            wp.overload(deform_mvc, {"weights": _weights, **_io})
            wp.overload(deform_green, {"phi": _weights, "psi": _weights, **_io})
            wp.overload(deform_green_faces, {"phi": _weights, "psi": _weights, **_io})
