"""The envelope start: a closed, manifold outer shell around any triangle set.

The paper's start (decimating the model) needs a model that decimates to a closed manifold: open
surfaces, multi-part and overlapping models, non-manifold scans and flat sheets do not. The
envelope works on all of them, because it uses the model only as a set of triangles:

1. the unsigned distance to the model (its BVH) is sampled near the level set ``d = clearance``
   by Warp's sparse marching cubes (a Lipschitz octree, so the cost grows with the envelope's
   area, not with the grid's volume or the model's size), and the level set is extracted;
2. the level set has an outer sheet and, inside solids and cavities, inner sheets: only the
   sheets that lie inside no other sheet are kept, so cavities are filled;
3. the result is outward-oriented and closed; it is then decimated to the target size like the
   model is in the paper's start (``warpcage.decimate``).

The clearance and the grid follow the target cage size (:func:`envelope_scale`): the grid
resolves the cage's edge length three times over (the shell has about twelve times the cage's
vertices, so decimating it costs little), and the clearance keeps the decimated shell out of the
model except in a few places that step 3 then repairs. The clearance is not kept: once step 3 is
done, the tighten step pulls the cage in to the paper's distance
(:func:`warpcage.tighten.tighten_envelope`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp
import warp.geometry

from .device import DeviceMesh, vec3d_array, vec3i_array
from .device_cleanup import (INT32_MAX, compact_faces, device_signed_volume, distinct_points, drop_unreferenced,
                             renumber_faces, scan_flags)
from .kernels.cleanup import mark_corners, reverse_tris
from .kernels.envelope import (component_boxes, component_roots, faces_in_components, faces_of_component,
                               first_corners, unsigned_distance)
from .kernels.winding import winding_numbers
from .launch import launch_rows
from .geometry import total_area
from .mesh import is_closed
from .queries import component_labels, connected_components, exact_winding, nearest_on
from .transfers import download, upload

CELLS_PER_EDGE = 3.0  # grid cells per target cage edge length
MIN_CLEARANCE_CELLS = 1.0  # clearance in grid cells: every model point is within sqrt(3)/2 cell of a grid
# corner, whose distance is then below the clearance, so no part of the model, however thin, is missed
MAX_SHELL_VERTICES = 80_000  # about this many shell vertices at most: coarser cells for large cages
VERTICES_PER_CELL_AREA = 1.5  # marching cubes vertices per cell^2 of surface (measured on igea)
MAX_CELLS = 1024  # grid cells along the longest side, at most
GRID_SHIFT = np.array([0.382, 0.276, 0.171])  # of a cell: the grid's corner against the model's, per axis


@dataclass
class EnvelopeScale:
    """Grid cell width and clearance of an envelope, in the model's units."""

    cell: float
    clearance: float


def cage_edge_length(area: float, target_vertices: int) -> float:
    """The edge length of a cage of ``target_vertices`` near-equilateral triangles over ``area``: a
    closed mesh of n vertices has about 2n faces, which cover ``2n L^2 sqrt(3) / 4``."""
    return float(np.sqrt(2.0 * area / (max(target_vertices, 4) * np.sqrt(3.0))))


def envelope_scale(area: float, extent: np.ndarray, target_vertices: int, widen: float = 1.0) -> EnvelopeScale:
    """Cell width and clearance for a cage of ``target_vertices`` over a surface of ``area``.

    A closed mesh of n vertices has about 2n faces; near-equilateral faces of side L cover
    ``2n L^2 sqrt(3) / 4``, which gives the target edge length L. The grid resolves L
    ``CELLS_PER_EDGE`` times over, but not finer than a shell of about ``MAX_SHELL_VERTICES``
    vertices (``VERTICES_PER_CELL_AREA`` per ``cell^2`` of surface: the shell's decimation is
    the envelope start's largest cost) nor than
    ``MAX_CELLS`` cells across; the clearance is ``MIN_CLEARANCE_CELLS`` cells, times ``widen``.
    """
    edge = cage_edge_length(area, target_vertices)
    cell = max(edge / CELLS_PER_EDGE, np.sqrt(VERTICES_PER_CELL_AREA * area / MAX_SHELL_VERTICES),
               float(np.max(extent)) / MAX_CELLS)
    return EnvelopeScale(float(cell), float(MIN_CLEARANCE_CELLS * cell * widen))


def level_set(model: DeviceMesh, lower: np.ndarray, upper: np.ndarray,
              scale: EnvelopeScale) -> tuple[wp.array, wp.array]:
    """Every sheet of ``{x : d(x, model) = clearance}`` in the box ``[lower, upper]``, on the
    model's device: ``(k,)`` ``wp.vec3`` points and ``(l,)`` ``wp.vec3i`` faces.

    ``lower``, ``upper`` : (3,) must lie further than the clearance from the model.
    """
    view = model.view
    n = np.maximum(np.ceil((upper - lower) / scale.cell).astype(int), 1) + 1
    upper = lower + (n - 1) * scale.cell
    caps = iter(distance_caps(int(np.max(n)) - 1, scale))
    max_distance = float(np.linalg.norm(upper - lower))

    def distance(points: wp.array) -> wp.array:
        cap = min(next(caps, max_distance), max_distance)
        out = wp.empty(points.shape[0], dtype=float, device=points.device)
        launch_rows(unsigned_distance, points.shape[0], [view, points, cap], [out],
                    rows=("points", "out_distance"), device=points.device)
        return out

    verts, indices = warp.geometry.sparse_marching_cubes(
        distance, int(n[0]), int(n[1]), int(n[2]), lower=wp.vec3(*lower.astype(np.float32)),
        upper=wp.vec3(*upper.astype(np.float32)), threshold=scale.clearance, lipschitz_bound=1.0,
        device=model.device)
    return verts, vec3i_array(indices)


def distance_caps(cells: int, scale: EnvelopeScale) -> list[float]:
    """How far each of the sparse marching cubes' distance queries must see, in the order it asks
    them: the centres of the Lipschitz octree's cells, root first (depth ``0`` to ``D``, ``2**D``
    the grid's cells along its longest side, ``cells``, rounded up), then the leaves' corners.

    A cell of depth ``k`` is dropped where ``|d(centre) - clearance|`` exceeds its half-diagonal
    ``h_k``, so a centre further than ``clearance + h_k`` is dropped whatever its distance: the
    query may stop looking there (``wp.mesh_query_point_no_sign``'s ``max_dist``; the far queries
    of the coarse levels cost several times the near ones). A corner matters beyond its side of the
    level set only on an edge that crosses it, where it is within one cell of it. Each cap is a
    little above that, so the same cells are kept and the same vertices made as with no cap; a
    query asked out of this order gets a cap too large or too small for its level, which keeps
    more cells (never fewer) or, for the corners, places vertices as before up to float rounding.
    """
    depth = max(cells - 1, 0).bit_length()
    half_diagonals = [0.5 * np.sqrt(3.0) * scale.cell * 2.0 ** (depth - k) for k in range(depth + 1)]
    slack = 0.01 * scale.cell
    return [scale.clearance + 1.01 * h + slack for h in half_diagonals] + [scale.clearance + 1.5 * scale.cell]


def outer_sheets(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Keep the connected components of the closed mesh ``(V, F)`` that lie inside no other one.

    Returns
    -------
    V, F : the kept components (unreferenced vertices dropped)
    dropped : number of components dropped (inner sheets of solids, cavities)
    """
    labels = connected_components(F, len(V))
    face_label = labels[F[:, 0]]
    ids, representative = np.unique(face_label, return_index=True)
    if len(ids) == 1:
        return V, F, 0
    low = np.array([V[F[face_label == c]].reshape(-1, 3).min(axis=0) for c in ids])
    high = np.array([V[F[face_label == c]].reshape(-1, 3).max(axis=0) for c in ids])
    keep = np.ones(len(ids), dtype=bool)
    for i in range(len(ids)):
        point = V[F[representative[i], 0]][None]
        for j, d in enumerate(ids):  # only a component whose box holds this one's can hold it
            if i == j or not (np.all(low[j] <= low[i]) and np.all(high[i] <= high[j])):
                continue
            if abs(exact_winding(point, V, F[face_label == d])[0]) >= 0.5:
                keep[i] = False
                break
    kept = np.isin(face_label, ids[keep])
    used, F_kept = np.unique(F[kept], return_inverse=True)
    return V[used], F_kept.reshape(-1, 3), int((~keep).sum())


def weld_coincident(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices at one position (marching cubes puts one on a grid corner that lies exactly
    on the level set for each edge there) and drop the faces that collapse."""
    rows = np.ascontiguousarray(V).view(np.dtype((np.void, V.dtype.itemsize * 3))).reshape(-1)
    _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
    if len(first) == len(V):
        return V, F
    F = inverse.reshape(-1)[F]
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])]
    used, F = np.unique(F, return_inverse=True)
    return V[first][used], F.reshape(-1, 3)


def shell(verts: wp.array, tris: wp.array, model: DeviceMesh | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """The level set's outward shell, made on its device and downloaded once: coincident vertices
    welded (:func:`weld_on_device`), the outer sheets kept (:func:`outer_sheets_on_device`), faces
    flipped if the volume is negative. The same shell as :func:`weld_coincident`,
    :func:`outer_sheets` and the flip on the host, vertex for vertex.

    Parameters
    ----------
    verts : (k,) ``wp.vec3`` array
    tris : (l,) ``wp.vec3i`` array, on the same device

    Returns
    -------
    V : (k', 3) float64 array
    F : (l', 3) int64 array
    dropped : number of inner sheets dropped
    """
    points, tris = weld_on_device(vec3d_array(verts), tris)
    points, tris, dropped = outer_sheets_on_device(points, tris, model)
    if tris.shape[0] and device_signed_volume(points, tris) < 0:
        wp.launch(reverse_tris, dim=tris.shape[0], inputs=[tris], device=tris.device)
    return download(points).reshape(-1, 3), download(tris).reshape(-1, 3).astype(np.int64), dropped


def weld_on_device(points: wp.array, tris: wp.array) -> tuple[wp.array, wp.array]:
    """:func:`weld_coincident` on the device: ``wp.vec3d`` points and ``wp.vec3i`` faces.

    The points are sorted by their bytes (three stable radix sorts of byte-swapped bits, as
    ``np.unique`` sorts rows of raw bytes), so the welded points come in the host's order.
    """
    n = points.shape[0]
    if n == 0 or tris.shape[0] == 0:
        return points, tris
    welded, inverse = distinct_points(points, by_bytes=True)
    if welded.shape[0] == n:
        return points, tris
    welded, tris, _ = drop_unreferenced(welded, renumber_faces(tris, inverse))
    return welded, tris


def outer_sheets_on_device(points: wp.array, tris: wp.array,
                           model: DeviceMesh | None = None) -> tuple[wp.array, wp.array, int]:
    """:func:`outer_sheets` on the device: the components that lie inside no other one, by the
    host's winding numbers. Each component whose box holds others' is gathered once, and the
    first corners of all the components it may hold are tested against it in one launch; only the
    components' boxes and first corners and one winding number per tested pair come back.

    ``model``, where given, closed (``signed``) and with its BVH's winding numbers, is the model
    whose level set this is: a sheet at the clearance inside its material (the inner sheets of a
    solid: tens of small ones) lies inside the sheet around that material, so a sheet whose first
    corner the model's BVH winding number puts inside it is dropped without the exact tests (a
    sheet lies wholly in or out of the material, a clearance from its surface); the same sheets
    are kept."""
    device, n, m = points.device, points.shape[0], tris.shape[0]
    if m == 0:
        return points, tris, 0
    parent = component_labels(tris, n)
    used = wp.zeros(n, dtype=wp.int32, device=device)
    wp.launch(mark_corners, dim=m, inputs=[tris], outputs=[used], device=device)
    is_root = wp.empty(n, dtype=wp.int32, device=device)
    wp.launch(component_roots, dim=n, inputs=[parent, used], outputs=[is_root], device=device)
    rank, k = scan_flags(is_root)
    if k == 1:
        return points, tris, 0
    low = wp.full((k, 3), np.inf, dtype=wp.float64, device=device)
    high = wp.full((k, 3), -np.inf, dtype=wp.float64, device=device)
    first = wp.full(k, INT32_MAX, dtype=wp.int32, device=device)
    wp.launch(component_boxes, dim=m, inputs=[points, tris, parent, rank], outputs=[low, high, first], device=device)
    representatives = wp.empty(k, dtype=wp.vec3d, device=device)
    wp.launch(first_corners, dim=k, inputs=[points, tris, first], outputs=[representatives], device=device)
    low, high = download(low), download(high)
    corners = download(representatives).reshape(-1, 3)
    holds = np.all(low[:, None] <= low[None], axis=2) & np.all(high[None] <= high[:, None], axis=2)
    np.fill_diagonal(holds, False)  # holds[j, i]: only a component whose box holds i's can hold i
    keep = np.ones(k, dtype=np.int32)
    if model is not None and model.signed and model.mesh.support_winding_number:
        keep[nearest_on(model, corners, with_sign=True, normals=False)[2]] = 0
    flags = wp.empty(m, dtype=wp.int32, device=device)
    for j in np.argsort(-holds.sum(axis=1), kind="stable"):
        tested = np.flatnonzero(holds[j] & (keep == 1))
        if len(tested) == 0:
            continue
        wp.launch(faces_of_component, dim=m, inputs=[tris, parent, rank, int(j)], outputs=[flags], device=device)
        faces = compact_faces(tris, flags)
        winding = wp.empty(len(tested), dtype=wp.float64, device=device)
        launch_rows(winding_numbers, len(tested), [upload(corners[tested], wp.vec3d, device), points, faces],
                    [winding], rows=("points", "out_winding"), device=device, min_rows=1)
        keep[tested[np.abs(download(winding)) >= 0.5]] = 0
    wp.launch(faces_in_components, dim=m, inputs=[tris, parent, rank, upload(keep, wp.int32, device)],
              outputs=[flags], device=device)
    points, tris, _ = drop_unreferenced(points, compact_faces(tris, flags))
    return points, tris, int(k - keep.sum())


def envelope(model: DeviceMesh, model_V: np.ndarray, model_F: np.ndarray, target_vertices: int, widen: float = 1.0,
             area: float | None = None):
    """A closed, outward, manifold shell around the model, at a clearance set by the cage size.

    Parameters
    ----------
    model : DeviceMesh of the model (its float32 BVH answers the distance queries)
    model_V : (n, 3) float array
    model_F : (m, 3) int array
    target_vertices : int, size of the cage that will be made from the envelope
    widen : float, clearance as a multiple of the usual one (a wider shell closes the small
        tunnels and gaps of raw scans and thin CAD plates, which a small cage cannot follow)
    area : float, optional; the model's area where known (the clean-up measures it), else summed here

    Returns
    -------
    V : (k, 3) float64 array
    F : (l, 3) int64 array
    record : dict, cell width and clearance (relative to the bounding-box diagonal), grid size,
        sheets dropped, vertices and faces, and whether it is closed (every edge in two faces, once
        each way); the start checks the decimated shell for manifold vertices too
    """
    low, high = model_V.min(axis=0), model_V.max(axis=0)
    diag = float(np.linalg.norm(high - low))
    area = total_area(model_V, model_F) if area is None else float(area)
    # a flat sheet is enclosed by a shell of twice its area; a solid by about its own
    scale = envelope_scale(max(area, 1e-12 * diag * diag), high - low, target_vertices, widen)
    margin = scale.clearance + 2.0 * scale.cell
    # grid planes off the model's bounding planes: an axis-aligned face there would put samples
    # exactly at the clearance, where the level set touches a corner and the sheet pinches
    lower = low - margin - GRID_SHIFT * scale.cell
    V, F, dropped = shell(*level_set(model, lower, high + margin, scale), model)
    record = {
        "cell": scale.cell / diag,
        "clearance": scale.clearance / diag,
        "widen": widen,
        "grid": [int(np.ceil((high[k] - low[k] + 2 * margin) / scale.cell)) for k in range(3)],
        "inner_sheets_dropped": dropped,
        "vertices": len(V),
        "faces": len(F),
        "closed": bool(len(F) >= 4 and is_closed(F)),
    }
    return V, F, record
