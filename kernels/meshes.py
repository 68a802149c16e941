"""The meshes that kernels read, as one argument each.

:class:`MeshView` bundles what a kernel needs of a triangle mesh on the device: the float32 BVH
(``id``) for the broad phase, the float64 positions and the faces for every decision, the broad
phase's padding and whether inside/outside means anything. :class:`warpcage.device.DeviceMesh`
and :class:`warpcage.device.DeviceCage` hand one out (``.view``), so a kernel takes ``model`` and
``cage`` instead of four or five arguments for each.

This module holds no kernel: Warp compiles the struct into each kernel module that uses it.
"""

import warp as wp


@wp.struct
class MeshView:
    """A triangle mesh on the device, as kernels take it.

    Attributes
    ----------
    id : wp.uint64
        The ``wp.Mesh`` (float32 BVH) of the mesh, for ``wp.mesh_query_*``.
    points : wp.array(dtype=wp.vec3d)
        Positions ``(n,)`` in float64.
    tris : wp.array(dtype=wp.vec3i)
        Faces ``(m,)``.
    pad : float
        Broad-phase padding of the BVH's boxes (covers their float32 rounding).
    is_signed : wp.int32
        1 where inside/outside means something (a closed mesh), 0 where only distances do.
    """

    id: wp.uint64
    points: wp.array(dtype=wp.vec3d)
    tris: wp.array(dtype=wp.vec3i)
    pad: float
    is_signed: wp.int32  # not "signed": a C++ keyword
