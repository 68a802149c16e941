"""The binding's weights, computed chunk by chunk of model points, on every CPU core or the GPU.

Each model point's row of weights is independent of the others, so a chunk of rows is one launch
(:func:`warpcage.launch.launch_rows` spreads it over the CPU's cores, bit for bit the same result
as one thread), and the chunks report progress. Memory is the weights returned plus one chunk's
temporaries.

Precision (measured in ``tests/test_coordinates.py`` and ``docs/benchmarks/deform/``):

- ``"float32"`` (the default): float32 weights. Mean value coordinates come from the vectorized
  float32 kernel (:mod:`warpcage.kernels.fast_mvc`), which falls back to float64 near the cage's
  faces, edges and corners; Green coordinates are computed in float64 and stored in float32.
  The deformation then differs from float64's by about 1e-7 of the cage's size: the precision
  of float32 positions themselves.
- ``"float64"``: float64 weights from the float64 kernels, accurate to rounding (1e-12).
"""

from __future__ import annotations

import time

import numpy as np
import warp as wp

from .device import vec3d_array, vec3i_array
from .geometry import bbox_diagonal
from .kernels import coordinates as kc
from .kernels import fast_mvc as kf
from .launch import MIN_COSTLY_ROWS_PER_CHUNK, launch_rows

PRECISIONS = ("float32", "float64")
#: Points closer to the cage than this (relative to the cage's bounding-box diagonal) are taken
#: to lie on it and get the linear interpolation of its closest face.
ON_CAGE_TOLERANCE = 1e-10
#: Model points per launch on the CPU (bounds the temporaries, sets the progress steps) ...
CPU_CHUNK = 16384
#: ... and on CUDA, where a launch needs many threads to fill the GPU.
CUDA_CHUNK = 1 << 18
#: Progress is reported once binding has run this many seconds.
PROGRESS_AFTER = 2.0


def face_table(cage_V: np.ndarray, cage_F: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """The per-face data of the float32 kernel, computed once per cage: ``(9 * m,)`` float32, rows
    (each of ``m`` values, one per face) the corners ``a, b, c`` relative to ``origin``, x, y, z
    each: every block of faces is read with contiguous vector loads."""
    table = (cage_V[cage_F] - origin).reshape(-1, 9).T
    assert table.shape[0] == kf.FACE_ROWS
    return np.ascontiguousarray(table, dtype=np.float32).ravel()


def coordinates(points: np.ndarray, cage_V: np.ndarray, cage_F: np.ndarray, method: str, precision: str,
                chunk_size: int | None, device, progress=None):
    """Coordinates of ``points`` (n, 3) with respect to the outward-oriented cage, on ``device``.

    Returns
    -------
    weights : wp.array2d, shape (n, #cage vertices), float32 or float64 as ``precision`` says
    face_weights : wp.array2d, shape (n, #cage faces), or None (mean value coordinates)
    status : (n,) int32 numpy: ``kernels.coordinates.INSIDE``, ``ON_CAGE`` or ``OUTSIDE``
    """
    device = wp.get_device(device)
    n, green = len(points), method == "green"
    dtype = wp.float32 if precision == "float32" else wp.float64
    chunk = chunk_size or (CUDA_CHUNK if device.is_cuda else CPU_CHUNK)
    weights = wp.zeros((n, len(cage_V)), dtype=dtype, device=device)
    face_weights = wp.zeros((n, len(cage_F)), dtype=dtype, device=device) if green else None
    launch = _chunk_launcher(cage_V, cage_F, method, precision, min(chunk, n), device)
    status = np.empty(n, dtype=np.int32)
    report = _Progress(n, progress)
    for start in range(0, n, chunk):
        end = min(start + chunk, n)
        part = (weights[start:end], face_weights[start:end] if green else None)
        status[start:end] = launch(points[start:end], *part)
        report.done(end)
    if green:
        _green_exterior(points, np.flatnonzero(status == int(kc.OUTSIDE)), cage_V, cage_F, weights, face_weights,
                        device)
    return weights, face_weights, status


def _chunk_launcher(cage_V, cage_F, method: str, precision: str, chunk: int, device):
    """A function ``(points, weights, face_weights) -> status`` that binds one chunk of points into
    the given rows; the cage goes to the device once."""
    eps = wp.float64(ON_CAGE_TOLERANCE * bbox_diagonal(cage_V))  # typed: the kernels are generic
    cage_points, tris = vec3d_array(cage_V, device), vec3i_array(cage_F, device)
    if method == "green":
        kernel, fixed = kc.green_coordinates, [cage_points, tris, eps, 0]
        names = ("points", "out_phi", "out_psi", "out_status")
    elif precision == "float64":
        kernel, fixed = kc.mean_value_coordinates, [cage_points, tris, eps, 0]
        names = ("points", "out_weights", "out_status")
    else:
        origin = 0.5 * (cage_V.min(0) + cage_V.max(0))
        table = wp.array(face_table(cage_V, cage_F, origin), dtype=wp.float32, device=device)
        near_corner = wp.float32(kf.NEAR_CORNER * bbox_diagonal(cage_V))
        scratch = wp.empty((chunk, 4 * int(kf.BLOCK)), dtype=wp.float32, device=device)
        kernel = kf.fast_mean_value_coordinates
        fixed = [cage_points, tris, table, wp.vec3d(*origin), eps, near_corner, 0]
        names = ("points", "scratch", "out_weights", "out_status")

    def launch(points: np.ndarray, weights, face_weights) -> np.ndarray:
        k = len(points)
        status = wp.empty(k, dtype=wp.int32, device=device)
        inputs = [vec3d_array(points, device), *fixed]
        if kernel is kf.fast_mean_value_coordinates:
            inputs.append(scratch[:k])
        outputs = [weights, face_weights, status] if face_weights is not None else [weights, status]
        launch_rows(kernel, k, inputs, outputs, rows=names, device=device, min_rows=MIN_COSTLY_ROWS_PER_CHUNK)
        return status.numpy()

    return launch


def _green_exterior(points, outside, cage_V, cage_F, phi, psi, device) -> None:
    """Continue the Green coordinates of the points ``outside`` (indices) across their nearest face."""
    if len(outside) == 0:
        return
    rows = wp.array(outside.astype(np.int32), dtype=wp.int32, device=device)
    wp.launch(kc.green_exterior, dim=len(outside),
              inputs=[vec3d_array(points[outside], device), rows, vec3d_array(cage_V, device),
                      vec3i_array(cage_F, device)], outputs=[phi, psi], device=device)


class _Progress:
    """Calls ``progress`` with a line per chunk once :data:`PROGRESS_AFTER` seconds have passed."""

    def __init__(self, total: int, progress):
        self.total, self.progress, self.start = total, progress, time.perf_counter()

    def done(self, count: int) -> None:
        elapsed = time.perf_counter() - self.start
        if self.progress is not None and elapsed >= PROGRESS_AFTER:
            self.progress(f"bind: {count} of {self.total} points ({100 * count // self.total}%), {elapsed:.1f} s")
