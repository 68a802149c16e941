"""Triangle quality: the smallest angle and the altitude of a triangle, and the sliver test.

One definition serves every place that judges triangles: the moves of step 3 and of the tighten
step refuse a candidate that would make a sliver (:func:`is_sliver`, in ``evaluate_fans``),
verification counts the slivers of the final cage (:func:`triangle_quality`), and the host's
:func:`warpcage.geometry.smallest_angles` computes the same angle for the sliver flips and the
tighten step's re-test. ``tests/test_quality.py`` checks that all three agree just above and just
below ``MIN_ANGLE_DEGREES``.
"""

import math

import warp as wp

MIN_ANGLE_DEGREES = 1.0  # no valid cage has a triangle with a smaller angle
SIN_MIN_ANGLE = wp.constant(wp.float64(math.sin(math.radians(MIN_ANGLE_DEGREES))))
# a constant: ``180.0 / math.pi`` written in a kernel is divided in float32 (7 digits)
DEGREES_PER_RADIAN = wp.constant(wp.float64(180.0 / math.pi))


@wp.func
def _two_longest(a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> wp.vec2d:
    """Lengths of the two longest edges of (a, b, c): (middle, longest)."""
    x = wp.length(b - a)
    y = wp.length(c - b)
    z = wp.length(a - c)
    longest = wp.max(wp.max(x, y), z)
    shortest = wp.min(wp.min(x, y), z)
    return wp.vec2d(x + y + z - longest - shortest, longest)


@wp.func
def is_sliver(a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> bool:
    """Whether the smallest angle of (a, b, c) is below ``MIN_ANGLE_DEGREES`` (or it is degenerate).

    The smallest angle lies between the two longest edges, and its sine is twice the area over
    their product.
    """
    twice_area = wp.length(wp.cross(b - a, c - a))
    edges = _two_longest(a, b, c)
    return twice_area <= SIN_MIN_ANGLE * edges[0] * edges[1]


@wp.kernel
def triangle_quality(
    points: wp.array(dtype=wp.vec3d),
    tris: wp.array(dtype=wp.vec3i),
    out_min_angle: wp.array(dtype=wp.float64),
    out_altitude: wp.array(dtype=wp.float64),
    out_edge_ratio: wp.array(dtype=wp.float64),
):
    """Per triangle: smallest angle (degrees), smallest altitude, longest over shortest edge."""
    f = wp.tid()
    t = tris[f]
    a = points[t[0]]
    b = points[t[1]]
    c = points[t[2]]
    twice_area = wp.length(wp.cross(b - a, c - a))
    edges = _two_longest(a, b, c)
    shortest = wp.length(b - a) + wp.length(c - b) + wp.length(a - c) - edges[0] - edges[1]
    sine = wp.float64(0.0)
    if edges[0] * edges[1] > wp.float64(0.0):
        sine = wp.min(twice_area / (edges[0] * edges[1]), wp.float64(1.0))
    out_min_angle[f] = wp.asin(sine) * DEGREES_PER_RADIAN
    out_altitude[f] = wp.float64(0.0)
    out_edge_ratio[f] = wp.float64(1.0e30)
    if edges[1] > wp.float64(0.0):
        out_altitude[f] = twice_area / edges[1]
    if shortest > wp.float64(0.0):
        out_edge_ratio[f] = edges[1] / shortest
