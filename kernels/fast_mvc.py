"""Mean value coordinates at the speed of the hardware: float32 math where it is accurate, the
float64 kernel's math where it is not.

The float64 binding (:func:`warpcage.kernels.coordinates.mean_value_coordinates`) costs about
160-180 ns per point and cage face on a CPU core: ten transcendental functions in float64, one face
at a time. Here each point's faces are evaluated :data:`BLOCK` at a time by a native loop
(``@wp.func_native``) that the CPU compiler vectorizes, 16 faces per AVX-512 instruction: float32,
square roots, divisions and a polynomial arctangent only (Cephes' ``atanf``, 1.5e-7), over the
cage's corners laid out once per cage, one row per coordinate (:func:`warpcage.weights.face_table`),
so that a block is read with contiguous vector loads. The same loop then adds the trusted faces'
corner weights into the point's row and lists the others, which the Warp loop evaluates again with
the float64 functions of :mod:`.coordinates` (``_face_case``, ``_mvc_face``, ``solid_angle``):

- a spherical triangle this degenerate: ``|det(u0, u1, u2)|`` below :data:`NEAR_DEGENERATE` times
  its squared perimeter (the point nearly in the face's plane, near the face or seeing it
  edge-on, where the formula is ``0 / 0`` and the geometric decisions of ``_face_case`` are
  needed);
- an edge seen at almost 180 degrees (``|u + v|`` below :data:`NEAR_EDGE`: the point is nearly on
  it);
- a corner nearer than :data:`NEAR_CORNER` times the cage's size.

About 0.3% of the pairs take that path on igea in a 1000-face cage. A point found outside the cage
(its solid angles summing below 2π) is bound again wholly in float64: outside, the weights' total
cancels and float32 is not enough.

Per face, with ``u_k`` the corners' directions, ``d_k`` their distances, ``t_k`` the angle of the
edge opposite corner ``k``, ``s = sin t``, ``g = 1 - cos t``, the weight of corner 0 is
``(t0 s0 + q1 e0 + q2 e2) / (det d0)`` with ``q = t / s``, ``e0 = c12 c20 - c01`` (the corners'
cosines, computed from ``g``) and cyclically: Ju et al.'s mean vector written in the basis of the
corner directions, the scale of ``_mvc_face``. Every input is computed without cancellation:
``u_a - u_b`` from the edge vector and ``d_b - d_a = -E · (P_a + P_b) / (d_a + d_b)``, the angles
from ``|u_a - u_b|`` and ``|u_a + u_b|``, the cosines' products from ``g``, the determinant from the
differences. The weights are summed in float32 (each vertex has a few faces), the total and the
solid angle in float64.

The same kernel runs on CUDA (the native loop is then an ordinary loop per thread).
"""

import platform

import warp as wp

from .coordinates import INSIDE, ON_CAGE, OUTSIDE, _clear_row, _face_case, _mvc_face, _side
from .winding import solid_angle

#: Faces per native block: one row of ``scratch`` holds ``4 * BLOCK`` floats per point.
BLOCK = wp.constant(64)
#: Rows of the face table (:func:`warpcage.weights.face_table`): corners a, b, c, x, y, z each.
FACE_ROWS = 9
#: A face is evaluated in float64 when its spherical triangle is this degenerate: ``|det(u)|``
#: below this times the square of its perimeter (seen edge-on, or the point near its plane).
NEAR_DEGENERATE = 1.0e-3
#: ... or when one edge is seen at an angle whose supplement is below about this (radians).
NEAR_EDGE = 1.0e-2
#: ... or when a corner is nearer than this times the cage's size.
NEAR_CORNER = 1.0e-4

# 512-bit vectors on x86 CPUs that have them (LLVM prefers 256 by default): 16 faces per instruction
if platform.machine().lower() in ("x86_64", "amd64"):
    wp.set_module_options({"cpu_compiler_flags": (wp.config.cpu_compiler_flags or "-march=native")
                           + " -mprefer-vector-width=512"})

_SNIPPET = r"""
#define WC_MIN(a, b) ((a) < (b) ? (a) : (b))
#define WC_MAX(a, b) ((a) > (b) ? (a) : (b))
#define WC_ABS(a) ((a) < 0.0f ? -(a) : (a))
const int m = (nf - first) < 64 ? (nf - first) : 64;
const float* __restrict__ fd = (const float*)faces.data;
float* __restrict__ out = (float*)((char*)scratch.data + (size_t)slot * (size_t)scratch.strides[0]);
const float x = p[0], y = p[1], z = p[2];
const float near_degenerate = NEAR_DEGENERATE_F, near_edge = NEAR_EDGE_F, near_corner = near_corner_in;
#if !defined(__CUDA_ARCH__)
#pragma clang loop vectorize(enable)
#endif
for (int j = 0; j < m; ++j) {
    const int f = first + j;
    /* corners relative to the point (P), their distances (d) and reciprocals (r) */
#define WC_CORNER(k) \
    const float P##k##x = fd[(3 * k) * nf + f] - x, P##k##y = fd[(3 * k + 1) * nf + f] - y; \
    const float P##k##z = fd[(3 * k + 2) * nf + f] - z; \
    const float d##k = sqrtf(P##k##x * P##k##x + P##k##y * P##k##y + P##k##z * P##k##z), r##k = 1.0f / d##k;
    WC_CORNER(0) WC_CORNER(1) WC_CORNER(2)
    /* per edge k (corners a, b): D = u_a - u_b without cancellation, from the edge vector
       E = P_a - P_b and d_b - d_a = -E . (P_a + P_b) / (d_a + d_b); |u_a - u_b| (mm), |u_a + u_b|
       (pp), the angle t = 2 atan(mm / pp) (Cephes' atanf reduction and polynomial, selects
       only), s = sin t and g = 1 - cos t */
#define WC_EDGE(k, a, b) \
    const float E##k##x = P##a##x - P##b##x, E##k##y = P##a##y - P##b##y, E##k##z = P##a##z - P##b##z; \
    const float dd##k = -(E##k##x * (P##a##x + P##b##x) + E##k##y * (P##a##y + P##b##y) \
                          + E##k##z * (P##a##z + P##b##z)) / (d##a + d##b); \
    const float D##k##x = (E##k##x * d##b + P##b##x * dd##k) * (r##a * r##b); \
    const float D##k##y = (E##k##y * d##b + P##b##y * dd##k) * (r##a * r##b); \
    const float D##k##z = (E##k##z * d##b + P##b##z * dd##k) * (r##a * r##b); \
    const float S##k##x = P##a##x * r##a + P##b##x * r##b, S##k##y = P##a##y * r##a + P##b##y * r##b; \
    const float S##k##z = P##a##z * r##a + P##b##z * r##b; \
    const float mm2_##k = D##k##x * D##k##x + D##k##y * D##k##y + D##k##z * D##k##z; \
    const float mm##k = sqrtf(mm2_##k), pp##k = sqrtf(S##k##x * S##k##x + S##k##y * S##k##y + S##k##z * S##k##z); \
    const bool big##k = mm##k > 2.414213562373095f * pp##k, mid##k = mm##k > 0.4142135623730951f * pp##k; \
    const float u##k = (big##k ? -pp##k : (mid##k ? mm##k - pp##k : mm##k)) \
        / (big##k ? mm##k : (mid##k ? mm##k + pp##k : pp##k)); \
    const float uu##k = u##k * u##k; \
    const float t##k = 2.0f * ((big##k ? 1.5707963267948966f : (mid##k ? 0.7853981633974483f : 0.0f)) \
        + ((((8.05374449538e-2f * uu##k - 1.38776856032e-1f) * uu##k + 1.99777106478e-1f) * uu##k \
            - 3.33329491539e-1f) * uu##k * u##k + u##k)); \
    const float s##k = 0.5f * mm##k * pp##k, g##k = 0.5f * mm2_##k;
    WC_EDGE(0, 1, 2) WC_EDGE(1, 2, 0) WC_EDGE(2, 0, 1)
#undef WC_CORNER
#undef WC_EDGE
    const float pmin = WC_MIN(WC_MIN(pp0, pp1), pp2);
    const float t[3] = {t0, t1, t2}, s[3] = {s0, s1, s2}, g[3] = {g0, g1, g2}, r[3] = {r0, r1, r2};
    const float d[3] = {d0, d1, d2};
    const float P[1][3] = {{P0x, P0y, P0z}};
    const float D[3][3] = {{D0x, D0y, D0z}, {D1x, D1y, D1z}, {D2x, D2y, D2z}};
    /* det(u0, u1, u2) = u0 . ((u1 - u0) x (u2 - u0)) = u0 . (D1 x -D2) */
    const float det = r[0] * (P[0][0] * (D[2][2] * D[1][1] - D[2][1] * D[1][2])
                              + P[0][1] * (D[2][0] * D[1][2] - D[2][2] * D[1][0])
                              + P[0][2] * (D[2][1] * D[1][0] - D[2][0] * D[1][1]));
    /* c_i c_j - c_k with c = 1 - g */
    const float e0 = g[2] - g[0] - g[1] + g[0] * g[1];
    const float e1 = g[0] - g[1] - g[2] + g[1] * g[2];
    const float e2 = g[1] - g[2] - g[0] + g[2] * g[0];
    const float q0 = t[0] / s[0], q1 = t[1] / s[1], q2 = t[2] / s[2];
    const float kd = 1.0f / det;  /* the scale of _mvc_face (which the float64 path uses) */
    /* solid angle 2 atan2(det, 1 + c01 + c12 + c20), the same reduction over the full circle */
    const float den = 4.0f - g[0] - g[1] - g[2], ay = WC_ABS(det), ax = WC_ABS(den);
    const float lo = WC_MIN(ay, ax), hi = WC_MAX(ay, ax);
    const bool sa_mid = lo > 0.4142135623730951f * hi;
    const float v = (sa_mid ? lo - hi : lo) / WC_MAX(sa_mid ? lo + hi : hi, 1e-30f);
    const float qv = v * v;
    float angle = (sa_mid ? 0.7853981633974483f : 0.0f) + ((((8.05374449538e-2f * qv - 1.38776856032e-1f) * qv
                   + 1.99777106478e-1f) * qv - 3.33329491539e-1f) * qv * v + v);
    angle = ay > ax ? 1.5707963267948966f - angle : angle;
    angle = den < 0.0f ? 3.141592653589793f - angle : angle;
    angle = det < 0.0f ? -angle : angle;
    const float spread = t[0] + t[1] + t[2];
    const bool exact = WC_ABS(det) <= near_degenerate * spread * spread || pmin <= near_edge
                       || WC_MIN(WC_MIN(d[0], d[1]), d[2]) <= near_corner;
    out[j] = exact ? NAN : (t[0] * s[0] + q1 * e0 + q2 * e2) * kd * r[0];
    out[64 + j] = (t[1] * s[1] + q2 * e1 + q0 * e0) * kd * r[1];
    out[128 + j] = (t[2] * s[2] + q0 * e2 + q1 * e1) * kd * r[2];
    out[192 + j] = 2.0f * angle;
}
/* add the trusted faces into the point's row; list the others (face indices, then -1) */
const int* __restrict__ tri = (const int*)tris.data;
float* __restrict__ wrow = (float*)((char*)weights.data + (size_t)row * (size_t)weights.strides[0]);
double solid = 0.0;
int flagged = 0;
for (int j = 0; j < m; ++j) {
    const float w0 = out[j], w1 = out[64 + j], w2 = out[128 + j], om = out[192 + j];
    if (w0 != w0) {
        out[flagged++] = (float)(first + j);
        continue;
    }
    const int* corners = tri + 3 * (first + j);
    wrow[corners[0]] += w0;
    wrow[corners[1]] += w1;
    wrow[corners[2]] += w2;
    solid += (double)om;
}
if (flagged < 64)
    out[flagged] = -1.0f;
return solid;
#undef WC_MIN
#undef WC_MAX
#undef WC_ABS
""".replace("NEAR_DEGENERATE_F", f"{NEAR_DEGENERATE!r}f").replace("NEAR_EDGE_F", f"{NEAR_EDGE!r}f")


@wp.func_native(_SNIPPET)
def _face_block(p: wp.vec3, faces: wp.array(dtype=wp.float32), tris: wp.array(dtype=wp.vec3i), nf: int, first: int,
                scratch: wp.array2d(dtype=wp.float32), slot: int, near_corner_in: wp.float32,
                weights: wp.array2d(dtype=wp.float32), row: int) -> wp.float64:
    """Mean value weights of faces ``first .. first + BLOCK`` seen from ``p`` (relative to the table's
    origin), in float32: the faces the float32 math can be trusted on are added into row ``row``
    of ``weights``; the others are listed in row ``slot`` of ``scratch`` (their indices, then -1
    if fewer than BLOCK). Returns the trusted faces' solid angles, summed."""
    ...


@wp.func
def _exact_face(x: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d, eps: wp.float64):
    """The float64 kernel's treatment of one face: its case (``_face_case``), the barycentric
    coordinates of the point's closest point, the solid angle and the corner weights."""
    case, bary = _face_case(x, a, b, c, eps)
    w = wp.vec3d()
    if case == 0:
        w = _mvc_face(x, a, b, c)
    return case, bary, solid_angle(x, a, b, c), w


@wp.kernel(enable_backward=False)
def fast_mean_value_coordinates(
    points: wp.array(dtype=wp.vec3d),
    cage_points: wp.array(dtype=wp.vec3d),
    cage_tris: wp.array(dtype=wp.vec3i),
    faces: wp.array(dtype=wp.float32),
    origin: wp.vec3d,
    eps: wp.float64,
    near_corner: wp.float32,
    row0: int,
    scratch: wp.array2d(dtype=wp.float32),
    out_weights: wp.array2d(dtype=wp.float32),
    out_status: wp.array(dtype=wp.int32),
):
    """Mean value coordinates of ``points[i]`` into row ``row0 + i`` of ``out_weights``
    (#points, #cage vertices), which must hold zeros; status INSIDE / ON_CAGE / OUTSIDE.
    ``faces`` is the cage's face table relative to ``origin``; ``scratch`` (#points, 4 BLOCK) the
    points' working rows."""
    i = wp.tid()
    row = row0 + i
    x = points[i]
    rel = x - origin
    xs = wp.vec3(wp.float32(rel[0]), wp.float32(rel[1]), wp.float32(rel[2]))
    nf = cage_tris.shape[0]
    solid = wp.float64(0.0)
    on_face = int(-1)
    on_bary = wp.vec3d()
    for start in range(0, nf, BLOCK):
        solid += _face_block(xs, faces, cage_tris, nf, start, scratch, i, near_corner, out_weights, row)
        for j in range(BLOCK):  # the float64 path: near a face's plane, an edge or a corner
            f = int(scratch[i, j])
            if f < 0:
                break
            t = cage_tris[f]
            case, bary, omega, w = _exact_face(x, cage_points[t[0]], cage_points[t[1]], cage_points[t[2]], eps)
            if case == 1 and on_face < 0:
                on_face = f
                on_bary = bary
            solid += omega
            for k in range(3):
                out_weights[row, t[k]] = out_weights[row, t[k]] + wp.float32(w[k])
    if on_face >= 0:  # on the cage: linear interpolation on the face
        _clear_row(out_weights, row)
        t = cage_tris[on_face]
        for k in range(3):
            out_weights[row, t[k]] = wp.float32(on_bary[k])
        out_status[i] = ON_CAGE
        return
    side = _side(solid)
    if side == OUTSIDE:  # the weights' total cancels outside: float32 is not enough, start again in float64
        _clear_row(out_weights, row)
        for f in range(nf):
            t = cage_tris[f]
            case, bary, omega, w = _exact_face(x, cage_points[t[0]], cage_points[t[1]], cage_points[t[2]], eps)
            for k in range(3):
                out_weights[row, t[k]] = out_weights[row, t[k]] + wp.float32(w[k])
    total = wp.float64(0.0)
    for j in range(out_weights.shape[1]):
        total += wp.float64(out_weights[row, j])
    for j in range(out_weights.shape[1]):
        out_weights[row, j] = wp.float32(wp.float64(out_weights[row, j]) / total)
    out_status[i] = side


__all__ = ["BLOCK", "FACE_ROWS", "INSIDE", "ON_CAGE", "OUTSIDE", "fast_mean_value_coordinates"]
