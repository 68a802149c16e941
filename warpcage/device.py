"""Moving ``(V, F)`` between numpy and Warp, and the static BVH of the model.

Kernels take float64 positions (``wp.vec3d``) for their decisions and a float32 ``wp.Mesh`` for the
broad phase; both are made here, once per mesh, on the current Warp device.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp


def resolve_device(device: str | None) -> str:
    """The Warp device to run on: ``device`` if given, else CUDA when present, else the CPU."""
    wp.init()
    if device is None:
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    try:
        return str(wp.get_device(device))
    except Exception:
        available = ", ".join(str(d) for d in wp.get_devices())
        raise ValueError(f"unknown or unavailable device '{device}' (available: {available})") from None


def as_numpy_V(V) -> np.ndarray:
    """``(n, 3)`` float64 numpy copy of numpy- or Warp-held positions."""
    if isinstance(V, wp.array):
        V = V.numpy()
    return np.asarray(V, dtype=np.float64).reshape(-1, 3)


def as_numpy_F(F) -> np.ndarray:
    """``(m, 3)`` integer numpy array of numpy- or Warp-held triangle indices (flat or 2D)."""
    if isinstance(F, wp.array):
        F = F.numpy()
    F = np.asarray(F)
    return F.reshape(-1, 3) if F.ndim == 1 and F.size % 3 == 0 else F


def vec3d_array(V: np.ndarray) -> wp.array:
    return wp.array(np.ascontiguousarray(V, dtype=np.float64), dtype=wp.vec3d)


def vec3i_array(F: np.ndarray) -> wp.array:
    return wp.array(np.ascontiguousarray(F, dtype=np.int32), dtype=wp.vec3i)


def int_array(values: np.ndarray) -> wp.array:
    return wp.array(np.ascontiguousarray(values, dtype=np.int32), dtype=wp.int32)


@dataclass
class DeviceMesh:
    """A triangle mesh on the device: float32 BVH plus float64 positions and vec3i faces."""

    mesh: wp.Mesh
    points: wp.array  # (n,) vec3d
    tris: wp.array  # (m,) vec3i
    num_vertices: int
    num_faces: int
    pad: float  # broad-phase padding, covers float32 rounding of the BVH boxes
    signed: bool = True  # inside/outside is meaningful (closed); on an open model only distances are

    @property
    def id(self):
        return self.mesh.id


def device_mesh(V: np.ndarray, F: np.ndarray, winding: bool = False) -> DeviceMesh:
    """Upload ``V`` (n, 3) and ``F`` (m, 3) and build their BVH on the current device."""
    V = np.asarray(V, dtype=np.float64)
    points32 = wp.array(V.astype(np.float32), dtype=wp.vec3)
    indices = wp.array(np.ascontiguousarray(F, dtype=np.int32).reshape(-1), dtype=wp.int32)
    mesh = wp.Mesh(points=points32, indices=indices, support_winding_number=winding)
    scale = float(np.abs(V).max()) if len(V) else 1.0
    extent = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) if len(V) else 1.0
    pad = 4.0 * float(np.finfo(np.float32).eps) * max(scale, 1e-30) + 1e-7 * extent
    return DeviceMesh(mesh, vec3d_array(V), vec3i_array(F), len(V), len(F), pad)
