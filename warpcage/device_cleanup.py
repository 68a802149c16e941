"""The input clean-up on the Warp device: :func:`warpcage.mesh.clean_mesh` for ``wp.array`` input.

The same steps as the host's, in the same order and with the same formulas, so that both give the
same mesh (vertices bit for bit, faces index for index) and the same record:

1. exact duplicate vertices merged: three stable radix sorts of the coordinates (``z``, ``y``,
   then ``x``; ``-0.0`` keyed as ``0.0``) give the lexicographic order of ``np.lexsort``, a scan of
   the flags "differs from the one before" numbers the distinct points, each placed at its run's
   first (smallest-index) point;
2. faces with a repeated vertex dropped (a scan compacts the rest, in order);
3. duplicate faces (same three vertices, any orientation) dropped, the first kept: two stable radix
   sorts of the sorted corners, then a compaction;
4. closedness: the ``3m`` directed edges sorted, each checked for a twin and for its reverse;
5. volume and area as sums over the faces (``wp.utils.array_sum``); a negative volume of a closed
   mesh flips every face; zero-area faces (twice-area at most ``1e-14`` diagonal²) dropped;
6. unreferenced vertices dropped (a scan renumbers the used ones), flatness from the second
   moments.

Only counts and a few sums come back to the host (each a counted download of a few bytes). The
sums of the volume and area are taken in another order than numpy's, so they agree to rounding,
not bit for bit; a closed mesh's orientation and the flatness test depend on them only at a
volume or a spread of exactly zero.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .device import all_indices, vec3d_array, vec3i_array
from .kernels.arrays import bounds
from .kernels.cleanup import (axis_keys, bit_run_starts, byte_order_keys, compact_points, compact_tris,
                              corner_volumes, count_non_finite, count_unpaired_edges, directed_edge_keys, face_keys,
                              face_measures, first_of_equal_faces, index_bounds, into_frame, mark_corners,
                              nonzero_area, point_run_starts, renumber_by_positions, renumber_corners, reverse_tris,
                              scatter_distinct_points, second_moments)
from .mesh import CleanupRecord, InputError
from .transfers import download

INT32_MAX = np.iinfo(np.int32).max


def device_arrays(V, F) -> tuple[wp.array, wp.array] | None:
    """``(V, F)`` as ``wp.vec3d`` points and ``wp.vec3i`` faces on ``V``'s device, when both are
    ``wp.array``s of a layout the device clean-up reads (``vec3``/``vec3d``, or float ``(n, 3)``;
    ``vec3i``, or ``int32`` flat or ``(m, 3)``) on one device; None otherwise (the host path
    then reads them and says what is wrong)."""
    if not (isinstance(V, wp.array) and isinstance(F, wp.array)) or V.device != F.device:
        return None
    if V.dtype in (wp.float32, wp.float64) and V.ndim == 2 and V.shape[1] == 3 and V.is_contiguous:
        V = V.view(wp.vec3 if V.dtype == wp.float32 else wp.vec3d).reshape(-1)
    if V.dtype not in (wp.vec3, wp.vec3d) or V.ndim != 1 or V.shape[0] == 0:
        return None
    if F.dtype == wp.int32 and F.is_contiguous and (F.ndim == 1 and F.shape[0] % 3 == 0 or
                                                    F.ndim == 2 and F.shape[1] == 3):
        F = vec3i_array(F)
    if F.dtype != wp.vec3i or F.ndim != 1 or F.shape[0] == 0:
        return None
    return vec3d_array(V), F


def clean_device_mesh(V: wp.array, F: wp.array) -> tuple[wp.array, wp.array, CleanupRecord]:
    """:func:`warpcage.mesh.clean_mesh` on ``V``'s device.

    Parameters
    ----------
    V : (n,) ``wp.array`` of ``wp.vec3d``
    F : (m,) ``wp.array`` of ``wp.vec3i``, on the same device (see :func:`device_arrays`)

    Returns
    -------
    V : (n',) ``wp.vec3d`` array, only referenced vertices, in lexicographic order
    F : (m',) ``wp.vec3i`` array
    record : CleanupRecord, as the host's (volume and area to rounding)

    Raises
    ------
    InputError
        The host's messages: non-finite coordinates, indices out of range, no extent, nothing left.
    """
    _check(V, F)
    record = CleanupRecord(input_vertices=V.shape[0], input_faces=F.shape[0])
    points, inverse = distinct_points(V)
    record.merged_vertices = V.shape[0] - points.shape[0]
    low, high = _bounds(points)
    diag = float(np.linalg.norm(high - low))
    if diag == 0.0:
        raise InputError("all vertices coincide: the mesh has no extent")
    tris = renumber_faces(F, inverse)
    topo_degenerate = F.shape[0] - tris.shape[0]
    unique = _distinct_faces(tris, points.shape[0])
    record.duplicate_faces = tris.shape[0] - unique.shape[0]
    tris = unique
    closed = tris.shape[0] > 0 and is_closed_device(tris, points.shape[0])
    double_area, volume6 = _measures(points, tris)
    volume = _sum(volume6) / 6.0 if closed else 0.0
    if volume < 0.0:
        wp.launch(reverse_tris, dim=tris.shape[0], inputs=[tris], device=tris.device)
        record.reoriented, volume = True, -volume
    tris, kept_area, zero_area = _nonzero_area(tris, double_area, 1e-14 * diag * diag)
    record.degenerate_faces = topo_degenerate + zero_area
    if tris.shape[0] == 0:
        raise InputError("every face is degenerate (zero area)")
    points, tris, record.unreferenced_vertices = drop_unreferenced(points, tris)
    record.closed = is_closed_device(tris, points.shape[0]) if zero_area else closed
    if record.closed:
        record.volume = volume if not zero_area else device_signed_volume(points, tris)
    record.area = 0.5 * kept_area
    record.flat = _is_planar(points)
    return points, tris, record


def to_unit_frame(points: wp.array, centre: np.ndarray, scale: float) -> wp.array:
    """``(points - centre) / scale`` on the points' device, bit for bit numpy's (``wp.vec3d``)."""
    out = wp.empty(points.shape[0], dtype=wp.vec3d, device=points.device)
    wp.launch(into_frame, dim=points.shape[0], inputs=[points, wp.vec3d(*centre), float(scale)], outputs=[out],
              device=points.device)
    return out


def is_closed_device(tris: wp.array, num_vertices: int) -> bool:
    """:func:`warpcage.topology.is_closed_oriented` for ``wp.vec3i`` faces: no edge from a vertex to
    itself, every directed edge once, and its reverse present."""
    device, count = tris.device, 3 * tris.shape[0]
    if count == 0:
        return True
    base = max(int(num_vertices), 1)
    keys = wp.empty(2 * count, dtype=wp.int64, device=device)
    values = wp.zeros(2 * count, dtype=wp.int32, device=device)
    wp.launch(directed_edge_keys, dim=tris.shape[0], inputs=[tris, base], outputs=[keys], device=device)
    wp.utils.radix_sort_pairs(keys, values, count)
    bad = wp.zeros(1, dtype=wp.int32, device=device)
    wp.launch(count_unpaired_edges, dim=count, inputs=[keys, count, base], outputs=[bad], device=device)
    return int(download(bad)[0]) == 0


def _check(V: wp.array, F: wp.array) -> None:
    """The host's :func:`warpcage.mesh.check_arrays` on the device: finite points, indices in range."""
    device = V.device
    bad = wp.zeros(1, dtype=wp.int32, device=device)
    wp.launch(count_non_finite, dim=V.shape[0], inputs=[V], outputs=[bad], device=device)
    extremes = wp.full(2, INT32_MAX, dtype=wp.int32, device=device)
    extremes[1:].fill_(-INT32_MAX - 1)
    wp.launch(index_bounds, dim=F.shape[0], inputs=[F], outputs=[extremes], device=device)
    non_finite, (low, high) = int(download(bad)[0]), download(extremes)
    if non_finite:
        raise InputError(f"{non_finite} vertices have non-finite (NaN or infinite) coordinates")
    if low < 0 or high >= V.shape[0]:
        raise InputError(f"face indices out of range: found {int(low)}..{int(high)} with {V.shape[0]} vertices")


def scan_flags(flags: wp.array) -> tuple[wp.array, int]:
    """Inclusive scan of ``int32`` flags, and their total (one number comes back)."""
    positions = wp.empty_like(flags)
    wp.utils.array_scan(flags, positions, inclusive=True)
    return positions, int(download(positions[flags.shape[0] - 1:])[0]) if flags.shape[0] else 0


def _sum(values: wp.array) -> float:
    return float(wp.utils.array_sum(values)) if values.shape[0] else 0.0


def _bounds(points: wp.array) -> tuple[np.ndarray, np.ndarray]:
    box = wp.full(6, np.inf, dtype=wp.float64, device=points.device)
    box[3:].fill_(-np.inf)
    wp.launch(bounds, dim=points.shape[0], inputs=[points], outputs=[box], device=points.device)
    low, high = np.split(download(box), 2)
    return low, high


def distinct_points(V: wp.array, by_bytes: bool = False) -> tuple[wp.array, wp.array]:
    """The distinct points of ``V`` (``wp.vec3d``) in sorted order, and each input point's index
    among them (``wp.int32``): three stable radix sorts, least significant coordinate first.

    By value (the clean-up: ``-0.0`` and ``0.0`` are one point, as :func:`warpcage.mesh.clean_mesh`
    merges them), or with ``by_bytes`` by the coordinates' raw bytes, as ``np.unique`` sorts rows
    viewed as bytes (the envelope's weld, which keeps the host weld's order)."""
    device, n = V.device, V.shape[0]
    bits = V.view(wp.float64).view(wp.uint64) if by_bytes else None  # (n, 3)
    keys = wp.empty(2 * n, dtype=wp.uint64 if by_bytes else wp.float64, device=device)
    values = wp.empty(2 * n, dtype=wp.int32, device=device)
    order = all_indices(n, device)
    for axis in (2, 1, 0):  # least significant first: stable sorts give the lexicographic order
        keys_of, rows = (byte_order_keys, bits) if by_bytes else (axis_keys, V)
        wp.launch(keys_of, dim=n, inputs=[rows, order, axis], outputs=[keys, values], device=device)
        wp.utils.radix_sort_pairs(keys, values, n)
        wp.copy(order, values, count=n)
    starts = wp.empty(n, dtype=wp.int32, device=device)
    wp.launch(bit_run_starts if by_bytes else point_run_starts, dim=n, inputs=[bits if by_bytes else V, order],
              outputs=[starts], device=device)
    runs, count = scan_flags(starts)
    points = wp.empty(count, dtype=wp.vec3d, device=device)
    inverse = wp.empty(n, dtype=wp.int32, device=device)
    wp.launch(scatter_distinct_points, dim=n, inputs=[V, order, starts, runs], outputs=[points, inverse],
              device=device)
    return points, inverse


def compact_faces(tris: wp.array, keep: wp.array) -> wp.array:
    """The faces whose ``keep`` flag is 1, in order."""
    positions, count = scan_flags(keep)
    out = wp.empty(count, dtype=wp.vec3i, device=tris.device)
    wp.launch(compact_tris, dim=tris.shape[0], inputs=[tris, keep, positions], outputs=[out], device=tris.device)
    return out


def renumber_faces(F: wp.array, inverse: wp.array) -> wp.array:
    """The faces on the distinct points, less those with a repeated vertex."""
    renumbered = wp.empty_like(F)
    keep = wp.empty(F.shape[0], dtype=wp.int32, device=F.device)
    wp.launch(renumber_corners, dim=F.shape[0], inputs=[F, inverse], outputs=[renumbered, keep], device=F.device)
    return compact_faces(renumbered, keep)


def _distinct_faces(tris: wp.array, num_vertices: int) -> wp.array:
    """The first face of each set on the same three vertices, in order."""
    device, m = tris.device, tris.shape[0]
    if m == 0:
        return tris
    keys = wp.empty(2 * m, dtype=wp.int64, device=device)
    values = wp.empty(2 * m, dtype=wp.int32, device=device)
    order = all_indices(m, device)
    for major in (0, 1):
        wp.launch(face_keys, dim=m, inputs=[tris, order, major, max(num_vertices, 1)], outputs=[keys, values],
                  device=device)
        wp.utils.radix_sort_pairs(keys, values, m)
        wp.copy(order, values, count=m)
    keep = wp.empty(m, dtype=wp.int32, device=device)
    wp.launch(first_of_equal_faces, dim=m, inputs=[tris, order], outputs=[keep], device=device)
    return compact_faces(tris, keep)


def _measures(points: wp.array, tris: wp.array) -> tuple[wp.array, wp.array]:
    double_area = wp.empty(tris.shape[0], dtype=wp.float64, device=tris.device)
    volume6 = wp.empty(tris.shape[0], dtype=wp.float64, device=tris.device)
    if tris.shape[0]:
        wp.launch(face_measures, dim=tris.shape[0], inputs=[points, tris], outputs=[double_area, volume6],
                  device=tris.device)
    return double_area, volume6


def _nonzero_area(tris: wp.array, double_area: wp.array, threshold: float) -> tuple[wp.array, float, int]:
    """The faces of twice-area above ``threshold``, their summed twice-area, how many were dropped."""
    m = tris.shape[0]
    if m == 0:
        return tris, 0.0, 0
    keep = wp.empty(m, dtype=wp.int32, device=tris.device)
    kept_area = wp.empty(m, dtype=wp.float64, device=tris.device)
    wp.launch(nonzero_area, dim=m, inputs=[double_area, threshold], outputs=[keep, kept_area], device=tris.device)
    kept = compact_faces(tris, keep)
    return kept, _sum(kept_area), m - kept.shape[0]


def drop_unreferenced(points: wp.array, tris: wp.array) -> tuple[wp.array, wp.array, int]:
    """The points some face refers to, in order, the faces renumbered onto them (in place), and
    how many points were dropped."""
    device = points.device
    used = wp.zeros(points.shape[0], dtype=wp.int32, device=device)
    wp.launch(mark_corners, dim=tris.shape[0], inputs=[tris], outputs=[used], device=device)
    positions, count = scan_flags(used)
    if count == points.shape[0]:
        return points, tris, 0
    kept = wp.empty(count, dtype=wp.vec3d, device=device)
    wp.launch(compact_points, dim=points.shape[0], inputs=[points, used, positions], outputs=[kept], device=device)
    wp.launch(renumber_by_positions, dim=tris.shape[0], inputs=[tris, positions], device=device)
    return kept, tris, points.shape[0] - count


def device_signed_volume(points: wp.array, tris: wp.array) -> float:
    """:func:`warpcage.geometry.signed_volume` of ``wp.vec3d`` points and ``wp.vec3i`` faces."""
    terms = wp.empty(tris.shape[0], dtype=wp.float64, device=tris.device)
    wp.launch(corner_volumes, dim=tris.shape[0], inputs=[points, tris], outputs=[terms], device=tris.device)
    return _sum(terms) / 6.0


def _is_planar(points: wp.array) -> bool:
    """:func:`warpcage.mesh.is_planar` from the points' second moments, summed on the device."""
    n, device = points.shape[0], points.device
    mean = np.asarray(wp.utils.array_sum(points), dtype=np.float64) / n
    diagonal = wp.empty(n, dtype=wp.vec3d, device=device)
    off = wp.empty(n, dtype=wp.vec3d, device=device)
    wp.launch(second_moments, dim=n, inputs=[points, wp.vec3d(*mean)], outputs=[diagonal, off], device=device)
    (xx, yy, zz), (xy, xz, yz) = np.asarray(wp.utils.array_sum(diagonal)), np.asarray(wp.utils.array_sum(off))
    eigenvalues = np.linalg.eigvalsh(np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]))
    return bool(np.sqrt(max(eigenvalues[0], 0.0)) <= 1e-9 * np.sqrt(max(eigenvalues[-1], 1e-300)))
