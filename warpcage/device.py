"""Moving ``(V, F)`` between numpy and Warp, the Warp device of a run, and the static BVH of the model.

Kernels take float64 positions (``wp.vec3d``) for their decisions and a float32 ``wp.Mesh`` for the
broad phase; both are made here, once per mesh, on the current Warp device.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from dataclasses import dataclass

import numpy as np
import warp as wp

from .mesh import InputError, numeric_array

#: What Warp's native library prints on stderr, when it starts, on a machine without a CUDA driver.
NO_CUDA_DRIVER_NOTE = "Could not find or load the NVIDIA CUDA driver"

_init_lock = threading.Lock()
_initialized = False


def init_warp() -> None:
    """Initialise Warp once, without its note that no CUDA driver was found.

    Warp 1.20 has no setting to skip CUDA at start-up: ``wp.init()`` always probes the driver and,
    where there is none, its native code writes :data:`NO_CUDA_DRIVER_NOTE` straight to file
    descriptor 2. Only during that call, stderr goes to a temporary file; afterwards every line of
    it but that note is written back to stderr. Whoever asks for a CUDA device is told by
    :func:`resolve_device` instead, in one line.
    """
    global _initialized
    with _init_lock:
        if _initialized:
            return
        try:
            saved = os.dup(2)
        except OSError:  # no stderr to guard
            wp.init()
            _initialized = True
            return
        with tempfile.TemporaryFile() as captured:
            sys.stderr.flush()
            os.dup2(captured.fileno(), 2)
            try:
                wp.init()
                _initialized = True
            finally:
                os.dup2(saved, 2)
                os.close(saved)
                captured.seek(0)
                _echo_all_but_the_note(captured.read())


def _echo_all_but_the_note(output: bytes) -> None:
    """Write ``output`` to stderr, less the lines holding :data:`NO_CUDA_DRIVER_NOTE`."""
    lines = output.decode("utf-8", errors="replace").splitlines(keepends=True)
    kept = "".join(line for line in lines if NO_CUDA_DRIVER_NOTE not in line)
    if kept:
        sys.stderr.write(kept)
        sys.stderr.flush()


def resolve_device(device=None) -> str:
    """The Warp device to run on: ``device`` if given, else CUDA when present, else the CPU.

    Parameters
    ----------
    device : str, wp.Device or None
        ``"cpu"``, ``"cuda"``, ``"cuda:0"``, ...

    Returns
    -------
    str
        The device's alias, e.g. ``"cpu"`` or ``"cuda:0"``.

    Raises
    ------
    InputError
        An unknown device, or a CUDA device where CUDA is not available.
    """
    init_warp()
    if device is None:
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    if isinstance(device, wp.Device):
        return device.alias
    if not isinstance(device, str):
        raise InputError(f"device must be a name such as 'cpu' or 'cuda:0'; got {type(device).__name__}")
    available = ", ".join(str(d) for d in wp.get_devices())
    name = device.strip().lower()
    if name.startswith("cuda") and not wp.is_cuda_available():
        # asked before wp.get_device, which prints native CUDA errors where there is no driver
        raise InputError(f"unknown or unavailable device '{device}': no CUDA driver or GPU found "
                         f"(available: {available})")
    try:
        return str(wp.get_device(name))
    except (ValueError, RuntimeError):
        raise InputError(f"unknown or unavailable device '{device}' (available: {available})") from None


def as_numpy_V(V) -> np.ndarray:
    """Float64 numpy copy of numpy- or Warp-held positions; ``wp.vec3``/``wp.vec3d`` give (n, 3).

    The shape of other inputs is left as it is, for :func:`warpcage.mesh.check_arrays` to judge.

    Raises
    ------
    InputError
        ``V`` is not an array of numbers.
    """
    if isinstance(V, wp.array):
        V = V.numpy()
        V = V.reshape(-1, 3) if V.ndim == 1 and V.size % 3 == 0 else V
    return numeric_array(V, "V", np.float64)


def as_numpy_F(F) -> np.ndarray:
    """Numpy array of numpy- or Warp-held triangle indices; flat ones (length 3m) become (m, 3).

    Raises
    ------
    InputError
        ``F`` is not an array of numbers.
    """
    if isinstance(F, wp.array):
        F = F.numpy()
    F = numeric_array(F, "F")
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
