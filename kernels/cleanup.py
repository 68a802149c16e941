"""Kernels of the input clean-up on the device (:mod:`warpcage.device_cleanup`).

Each kernel is one elementwise step between Warp's radix sorts and scans: keys to sort by, flags
of the first row of each run of equal sorted rows, scatters and compactions by scanned flags, and
the per-face measures (twice the area, the volume terms). Every decision is made in float64, with
the host clean-up's formulas (:func:`warpcage.mesh.clean_mesh`), so both give the same mesh.
"""

import warp as wp


@wp.kernel
def count_non_finite(points: wp.array(dtype=wp.vec3d), out_count: wp.array(dtype=wp.int32)):
    """``out_count[0]`` += 1 for each point with a NaN or infinite coordinate."""
    p = points[wp.tid()]
    if not (wp.isfinite(p[0]) and wp.isfinite(p[1]) and wp.isfinite(p[2])):
        wp.atomic_add(out_count, 0, 1)


@wp.kernel
def index_bounds(tris: wp.array(dtype=wp.vec3i), out_bounds: wp.array(dtype=wp.int32)):
    """Smallest face index into ``out_bounds[0]``, largest into ``out_bounds[1]`` (start them at
    the int32 maximum and minimum)."""
    t = tris[wp.tid()]
    for k in range(3):
        wp.atomic_min(out_bounds, 0, t[k])
        wp.atomic_max(out_bounds, 1, t[k])


@wp.kernel
def axis_keys(
    points: wp.array(dtype=wp.vec3d),
    order: wp.array(dtype=wp.int32),
    axis: int,
    out_keys: wp.array(dtype=wp.float64),
    out_values: wp.array(dtype=wp.int32),
):
    """One pass of the lexicographic sort of the points: coordinate ``axis`` of ``points[order[i]]``
    as the key (``-0.0`` as ``0.0``: numpy's comparisons hold them equal), ``order[i]`` as the value."""
    i = wp.tid()
    x = points[order[i]][axis]
    if x == wp.float64(0.0):
        x = wp.float64(0.0)
    out_keys[i] = x
    out_values[i] = order[i]


@wp.kernel
def point_run_starts(points: wp.array(dtype=wp.vec3d), order: wp.array(dtype=wp.int32),
                     out_starts: wp.array(dtype=wp.int32)):
    """1 where sorted point ``i`` differs from sorted point ``i - 1`` (and at 0), else 0."""
    i = wp.tid()
    start = 1
    if i > 0:
        p = points[order[i]]
        q = points[order[i - 1]]
        if p[0] == q[0] and p[1] == q[1] and p[2] == q[2]:
            start = 0
    out_starts[i] = start


@wp.func
def byte_swapped(x: wp.uint64) -> wp.uint64:
    """``x`` with its eight bytes in reverse order: the unsigned order of the result is the order
    in which ``memcmp`` sorts ``x``'s little-endian bytes."""
    out = wp.uint64(0)
    for k in range(8):
        out = (out << wp.uint64(8)) | ((x >> wp.uint64(8 * k)) & wp.uint64(255))
    return out


@wp.kernel
def byte_order_keys(
    bits: wp.array2d(dtype=wp.uint64),
    order: wp.array(dtype=wp.int32),
    axis: int,
    out_keys: wp.array(dtype=wp.uint64),
    out_values: wp.array(dtype=wp.int32),
):
    """One pass of the sort of float64 rows ``(n, 3)`` (seen as their bits) by their bytes, as
    ``np.unique`` sorts rows viewed as raw bytes: the key of coordinate ``axis`` of row ``order[i]``."""
    i = wp.tid()
    out_keys[i] = byte_swapped(bits[order[i], axis])
    out_values[i] = order[i]


@wp.kernel
def bit_run_starts(bits: wp.array2d(dtype=wp.uint64), order: wp.array(dtype=wp.int32),
                   out_starts: wp.array(dtype=wp.int32)):
    """1 where sorted row ``i`` differs in any bit from sorted row ``i - 1`` (and at 0), else 0."""
    i = wp.tid()
    start = 1
    if i > 0:
        a = order[i]
        b = order[i - 1]
        if bits[a, 0] == bits[b, 0] and bits[a, 1] == bits[b, 1] and bits[a, 2] == bits[b, 2]:
            start = 0
    out_starts[i] = start


@wp.kernel
def scatter_distinct_points(
    points: wp.array(dtype=wp.vec3d),
    order: wp.array(dtype=wp.int32),
    starts: wp.array(dtype=wp.int32),
    runs: wp.array(dtype=wp.int32),
    out_points: wp.array(dtype=wp.vec3d),
    out_inverse: wp.array(dtype=wp.int32),
):
    """Each point's run (``runs``: the inclusive scan of ``starts``) as its new index; the run's
    first point (the smallest index: the sort is stable) as the run's position."""
    i = wp.tid()
    run = runs[i] - 1
    out_inverse[order[i]] = run
    if starts[i] == 1:
        out_points[run] = points[order[i]]


@wp.kernel
def renumber_corners(
    tris: wp.array(dtype=wp.vec3i),
    inverse: wp.array(dtype=wp.int32),
    out_tris: wp.array(dtype=wp.vec3i),
    out_keep: wp.array(dtype=wp.int32),
):
    """Each corner through ``inverse``; ``out_keep`` 0 for a face with a repeated vertex."""
    i = wp.tid()
    t = tris[i]
    a = inverse[t[0]]
    b = inverse[t[1]]
    c = inverse[t[2]]
    out_tris[i] = wp.vec3i(a, b, c)
    keep = 1
    if a == b or b == c or c == a:
        keep = 0
    out_keep[i] = keep


@wp.kernel
def compact_tris(
    tris: wp.array(dtype=wp.vec3i),
    keep: wp.array(dtype=wp.int32),
    positions: wp.array(dtype=wp.int32),
    out_tris: wp.array(dtype=wp.vec3i),
):
    """The faces with ``keep`` 1 in their order (``positions``: the inclusive scan of ``keep``)."""
    i = wp.tid()
    if keep[i] == 1:
        out_tris[positions[i] - 1] = tris[i]


@wp.func
def sorted_corners(t: wp.vec3i) -> wp.vec3i:
    """The three indices of a face in ascending order."""
    a = wp.min(t[0], wp.min(t[1], t[2]))
    c = wp.max(t[0], wp.max(t[1], t[2]))
    b = t[0] + t[1] + t[2] - a - c
    return wp.vec3i(a, b, c)


@wp.kernel
def face_keys(
    tris: wp.array(dtype=wp.vec3i),
    order: wp.array(dtype=wp.int32),
    major: int,
    base: wp.int64,
    out_keys: wp.array(dtype=wp.int64),
    out_values: wp.array(dtype=wp.int32),
):
    """One pass of the sort of the faces' sorted corners ``(a, b, c)``: the key is ``c`` (first
    pass, ``major`` 0), then ``a * base + b`` (``major`` 1), of face ``order[i]``."""
    i = wp.tid()
    s = sorted_corners(tris[order[i]])
    if major == 0:
        out_keys[i] = wp.int64(s[2])
    else:
        out_keys[i] = wp.int64(s[0]) * base + wp.int64(s[1])
    out_values[i] = order[i]


@wp.kernel
def first_of_equal_faces(tris: wp.array(dtype=wp.vec3i), order: wp.array(dtype=wp.int32),
                         out_keep: wp.array(dtype=wp.int32)):
    """``out_keep[f]`` 1 for the first face (smallest index) of each set of faces on the same three
    vertices, in the order sorted by their sorted corners; 0 for the others."""
    i = wp.tid()
    keep = 1
    if i > 0:
        s = sorted_corners(tris[order[i]])
        r = sorted_corners(tris[order[i - 1]])
        if s[0] == r[0] and s[1] == r[1] and s[2] == r[2]:
            keep = 0
    out_keep[order[i]] = keep


@wp.kernel
def directed_edge_keys(tris: wp.array(dtype=wp.vec3i), base: wp.int64, out_keys: wp.array(dtype=wp.int64)):
    """Key ``a * base + b`` of each directed edge ``(a, b)``; edge ``k`` of face ``f`` at ``3 f + k``."""
    f = wp.tid()
    t = tris[f]
    for k in range(3):
        out_keys[3 * f + k] = wp.int64(t[k]) * base + wp.int64(t[(k + 1) % 3])


@wp.kernel
def count_unpaired_edges(keys: wp.array(dtype=wp.int64), count: int, base: wp.int64,
                         out_count: wp.array(dtype=wp.int32)):
    """``out_count[0]`` += 1 for each sorted directed edge key equal to the one before it, or whose
    reverse ``(b, a)`` is not among the keys: 0 means closed and consistently oriented."""
    i = wp.tid()
    key = keys[i]
    if i > 0:
        if keys[i - 1] == key:
            wp.atomic_add(out_count, 0, 1)
            return
    a = key / base
    b = key - a * base
    if a == b:  # a face with a repeated vertex: its edge (a, a) is its own reverse
        wp.atomic_add(out_count, 0, 1)
        return
    reverse = b * base + a
    low = int(0)
    high = count
    while low < high:  # the first key >= reverse
        mid = (low + high) / 2
        if keys[mid] < reverse:
            low = mid + 1
        else:
            high = mid
    if low == count or keys[low] != reverse:
        wp.atomic_add(out_count, 0, 1)


@wp.kernel
def face_measures(
    points: wp.array(dtype=wp.vec3d),
    tris: wp.array(dtype=wp.vec3i),
    out_double_area: wp.array(dtype=wp.float64),
    out_volume: wp.array(dtype=wp.float64),
):
    """Twice each face's area, ``|(b - a) x (c - a)|``, and six times its volume term,
    ``a . (b - a) x (c - a)`` (the host clean-up's formulas)."""
    i = wp.tid()
    t = tris[i]
    a = points[t[0]]
    u = points[t[1]] - a
    v = points[t[2]] - a
    # np.cross's formula, component by component
    n = wp.vec3d(u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
    out_double_area[i] = wp.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    out_volume[i] = a[0] * n[0] + a[1] * n[1] + a[2] * n[2]


@wp.kernel
def corner_volumes(points: wp.array(dtype=wp.vec3d), tris: wp.array(dtype=wp.vec3i),
                   out_volume: wp.array(dtype=wp.float64)):
    """Six times each face's signed volume term ``a . b x c`` (:func:`warpcage.geometry.signed_volume`)."""
    i = wp.tid()
    t = tris[i]
    a = points[t[0]]
    b = points[t[1]]
    c = points[t[2]]
    out_volume[i] = a[0] * (b[1] * c[2] - b[2] * c[1]) + a[1] * (b[2] * c[0] - b[0] * c[2]) + \
        a[2] * (b[0] * c[1] - b[1] * c[0])


@wp.kernel
def reverse_tris(tris: wp.array(dtype=wp.vec3i)):
    """Each face ``(a, b, c)`` as ``(c, b, a)``, in place: the orientation flipped."""
    i = wp.tid()
    t = tris[i]
    tris[i] = wp.vec3i(t[2], t[1], t[0])


@wp.kernel
def nonzero_area(double_area: wp.array(dtype=wp.float64), threshold: wp.float64,
                 out_keep: wp.array(dtype=wp.int32), out_kept_area: wp.array(dtype=wp.float64)):
    """``out_keep`` 1 for a face of twice-area above ``threshold``; its twice-area (else 0) kept."""
    i = wp.tid()
    if double_area[i] <= threshold:
        out_keep[i] = 0
        out_kept_area[i] = wp.float64(0.0)
    else:
        out_keep[i] = 1
        out_kept_area[i] = double_area[i]


@wp.kernel
def mark_corners(tris: wp.array(dtype=wp.vec3i), out_used: wp.array(dtype=wp.int32)):
    """``out_used[v]`` = 1 for every vertex a face refers to (start it at 0)."""
    t = tris[wp.tid()]
    for k in range(3):
        out_used[t[k]] = 1


@wp.kernel
def compact_points(
    points: wp.array(dtype=wp.vec3d),
    used: wp.array(dtype=wp.int32),
    positions: wp.array(dtype=wp.int32),
    out_points: wp.array(dtype=wp.vec3d),
):
    """The points with ``used`` 1, in their order (``positions``: the inclusive scan of ``used``)."""
    i = wp.tid()
    if used[i] == 1:
        out_points[positions[i] - 1] = points[i]


@wp.kernel
def renumber_by_positions(tris: wp.array(dtype=wp.vec3i), positions: wp.array(dtype=wp.int32)):
    """Each corner ``v`` as ``positions[v] - 1``, in place (its index among the used vertices)."""
    i = wp.tid()
    t = tris[i]
    tris[i] = wp.vec3i(positions[t[0]] - 1, positions[t[1]] - 1, positions[t[2]] - 1)


@wp.kernel
def second_moments(
    points: wp.array(dtype=wp.vec3d),
    mean: wp.vec3d,
    out_diagonal: wp.array(dtype=wp.vec3d),
    out_off_diagonal: wp.array(dtype=wp.vec3d),
):
    """Per point, the terms of ``(V - mean).T @ (V - mean)``: ``(xx, yy, zz)`` and ``(xy, xz, yz)``."""
    i = wp.tid()
    d = points[i] - mean
    out_diagonal[i] = wp.vec3d(d[0] * d[0], d[1] * d[1], d[2] * d[2])
    out_off_diagonal[i] = wp.vec3d(d[0] * d[1], d[0] * d[2], d[1] * d[2])


@wp.kernel
def into_frame(points: wp.array(dtype=wp.vec3d), centre: wp.vec3d, scale: wp.float64,
               out_points: wp.array(dtype=wp.vec3d)):
    """``(p - centre) / scale`` per coordinate: the unit frame of the pipeline, as numpy computes it."""
    i = wp.tid()
    p = points[i]
    out_points[i] = wp.vec3d((p[0] - centre[0]) / scale, (p[1] - centre[1]) / scale, (p[2] - centre[2]) / scale)
