"""Triangle quality of a cage: slivers, degenerate faces and vertices at one position.

A cage for deformation must have no degenerate triangle (coordinates divide by areas) and no
two vertices at one place. Each count here fails verification; the figures go into the report.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .device import vec3d_array, vec3i_array
from .kernels.quality import MIN_ANGLE_DEGREES, triangle_quality

ALTITUDE_TOLERANCE = 1e-6  # a triangle lower than this (of the model's bounding-box diagonal) is degenerate
DUPLICATE_TOLERANCE = 1e-9  # vertices closer than this (of the diagonal) share a position


def _shifted_cells(V: np.ndarray, tolerance: float):
    """Integer cells of ``V`` (n, 3) on the 8 grids of cell ``2 * tolerance`` shifted by 0 or 1
    cell-half along each axis: two points closer than ``tolerance`` per coordinate share a cell
    of at least one of them. Yields ``(n,)`` uint64 keys, one array per grid: each cell's three
    integers hashed into one (sorting them is many times faster than sorting the triples). Two
    cells that hash alike would count as one, which only ever finds a point too many on top of
    another (the chance is about ``n**2 / 2**64``)."""
    cell = 2.0 * tolerance
    primes = np.array([0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9], dtype=np.uint64)
    for shift in np.ndindex(2, 2, 2):
        cells = np.floor(V / cell + 0.5 * np.asarray(shift)).astype(np.int64).view(np.uint64)
        yield (cells * primes).sum(axis=1, dtype=np.uint64)  # wraps around, as a hash should


def duplicate_positions(V: np.ndarray, tolerance: float) -> int:
    """Number of vertices of ``V`` (n, 3) that share a cell of :func:`_shifted_cells` with an
    earlier one: each vertex within ``tolerance`` (per coordinate) of an earlier one counts (and a
    pair up to twice that far apart may)."""
    if len(V) < 2:
        return 0
    duplicate = np.zeros(len(V), dtype=bool)
    for keys in _shifted_cells(V, tolerance):
        _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        duplicate |= first[inverse.reshape(-1)] != np.arange(len(V))
    return int(duplicate.sum())


def coincident(points: np.ndarray, V: np.ndarray, tolerance: float) -> np.ndarray:
    """``(k,)`` bool: whether each of ``points`` (k, 3) shares a cell of :func:`_shifted_cells` with a
    vertex of ``V`` (n, 3) or with another of ``points``. Moves use it to refuse an end position on
    top of another vertex."""
    both = np.concatenate([np.asarray(V, dtype=np.float64), np.asarray(points, dtype=np.float64)])
    clash = np.zeros(len(points), dtype=bool)
    for keys in _shifted_cells(both, tolerance):
        _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
        clash |= counts[inverse.reshape(-1)][len(V):] > 1
    return clash


def cage_quality(V: np.ndarray, F: np.ndarray, diag: float, points=None, tris=None, device=None) -> dict:
    """Triangle quality of the mesh ``(V, F)``, lengths relative to ``diag``; ``points`` and
    ``tris``, when given, are its device copies (``wp.vec3d``, ``wp.vec3i``) and the work is done on
    their device, else on ``device`` (default the current one).

    Returns
    -------
    dict
        ``min_angle`` (degrees), ``max_edge_ratio`` (longest over shortest edge of a face),
        ``min_altitude`` (of ``diag``), the stated ``min_angle_allowed``, and the counts that fail
        verification: ``sliver_faces`` (an angle below it), ``degenerate_faces`` (an altitude
        below ``ALTITUDE_TOLERANCE``), ``duplicate_vertices``.
    """
    n = len(F)
    device = points.device if points is not None else wp.get_device(device)
    angle = wp.empty(n, dtype=wp.float64, device=device)
    altitude = wp.empty(n, dtype=wp.float64, device=device)
    ratio = wp.empty(n, dtype=wp.float64, device=device)
    if n:
        wp.launch(triangle_quality, dim=n, inputs=[points if points is not None else vec3d_array(V, device),
                  tris if tris is not None else vec3i_array(F, device)], outputs=[angle, altitude, ratio],
                  device=device)
    angle, altitude, ratio = angle.numpy(), altitude.numpy() / diag, ratio.numpy()
    degenerate = altitude < ALTITUDE_TOLERANCE
    return {
        "min_angle": float(angle.min()) if n else 0.0,
        "max_edge_ratio": float(ratio.max()) if n else 0.0,
        "min_altitude": float(altitude.min()) if n else 0.0,
        "min_angle_allowed": MIN_ANGLE_DEGREES,
        "sliver_faces": int((~degenerate & (angle < MIN_ANGLE_DEGREES)).sum()),
        "degenerate_faces": int(degenerate.sum()),
        "duplicate_vertices": duplicate_positions(np.asarray(V, dtype=np.float64), DUPLICATE_TOLERANCE * diag),
    }
