"""Array plumbing on the device: precision conversions, index ranges and bounds.

They let a mesh's positions and faces be uploaded once and everything else (the float32 points of
its BVH, the flat index buffer, the list of all faces) be made where the data already is.
"""

import warp as wp


@wp.kernel
def to_float32(points: wp.array(dtype=wp.vec3d), out: wp.array(dtype=wp.vec3)):
    """``out[i]`` = ``points[i]`` rounded to float32 (to nearest, as numpy's ``astype``)."""
    i = wp.tid()
    p = points[i]
    out[i] = wp.vec3(wp.float32(p[0]), wp.float32(p[1]), wp.float32(p[2]))


@wp.kernel
def to_float64(points: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.vec3d)):
    i = wp.tid()
    p = points[i]
    out[i] = wp.vec3d(wp.float64(p[0]), wp.float64(p[1]), wp.float64(p[2]))


@wp.kernel
def index_range(out: wp.array(dtype=wp.int32)):
    """``out[i] = i``."""
    i = wp.tid()
    out[i] = i


@wp.kernel
def bounds(points: wp.array(dtype=wp.vec3d), out: wp.array(dtype=wp.float64)):
    """Per axis minimum into ``out[0:3]`` and maximum into ``out[3:6]`` (``out`` starts at
    +inf / -inf); min and max do not depend on the order of the atomic updates."""
    i = wp.tid()
    p = points[i]
    for k in range(3):
        wp.atomic_min(out, k, p[k])
        wp.atomic_max(out, k + 3, p[k])
