"""Step 1's quadric edge collapse on the Warp device (``decimator="warp"``), in parallel rounds.

The alternative to pymeshlab's sequential collapse (:func:`warpcage.decimate.decimate`): every round
costs the edges' collapses at once, takes an independent set of the cheap ones (no two within one
face of each other, so that each collapse's checks hold whatever the others do) and applies them
together, until the mesh has the target's faces. The kernels are in :mod:`warpcage.kernels.collapse`;
here the rounds are driven from the host, with the mesh kept on the device and two small downloads
per round (the costs' histogram, the number of edges taken).

- Costs: per-vertex quadrics (area-weighted planes of the faces around it, and a small point
  quadric at the vertex), summed over an edge's two ends and evaluated at the optimal position, or
  where that is not valid at the best valid one of the midpoint and the ends; divided by the
  quality of the worst face made where that is below ``QUALITY`` (pymeshlab's ``qualitythr``).
  After the first round only the edges with an end next to a moved vertex are costed again.
- Checks: the link condition and the valence of the vertices left (a closed manifold stays one,
  its genus too), no face turned by 90 degrees or more (``FLIP_COS``), no new sliver
  (:func:`warpcage.kernels.quality.is_sliver`, the cage's own limit; the model's own slivers may stay).
- Order: a round takes only edges whose cost is within the ``QUANTILE`` of the candidates' costs
  (the threshold rises as the cheap edges go); the last round takes only as many as the target
  needs, cheapest first. Ties go to the lower half-edge index: the result is the same on every run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import warp as wp

from .device import all_indices, vec3d_array, vec3i_array
from .device_cleanup import compact_faces, drop_unreferenced, scan_flags
from .geometry import unit_frame
from .kernels.collapse import (HISTOGRAM_BINS, Choices, Limits, Quadrics, Surface, collapse_edges, corner_keys,
                               cost_histogram, edge_costs, remap_faces, restore_remap, ring_best, select_edges,
                               spread_marks, star_offsets, taken_list, vertex_best, vertex_quadrics)
from .kernels.collapse import HISTOGRAM_LOG2_LOW, HISTOGRAM_PER_UNIT
from .launch import launch_rows
from .mesh import InputError
from .topology import is_closed_manifold
from .transfers import download, upload

FLIP_COS = 0.0  # a face's normal may turn by less than 90 degrees in a collapse (pymeshlab's preservenormal)
QUALITY = 0.3  # below this quality (2 area / longest edge^2) a collapse's error is divided by it (qualitythr)
SHAPELY_QUALITY = 0.6  # ... for the envelope's decimation for shape (pymeshlab's there)
ERROR_FLOOR = 1e-20  # least error of a collapse, in the unit frame (diagonal 1)
# weight of the point quadric at each vertex, times its faces' area (1e-3 gave twice pymeshlab's distance on CAD models)
REGULARISER = 1e-7
QUANTILE = 0.01  # a round takes edges whose cost is within this quantile of the candidates' costs (0.05: 1.8 times
# pymeshlab's distance on the hook, 1.1 at 0.01, for 40% more time; a quantile growing with faces / target, up to
# 0.1: 30% less time, but 1.2 times pymeshlab's distance in the median of seven shared models, 1.0 fixed)
MIN_CANDIDATES = 32  # ... but at least this many candidates (the last rounds of a small mesh: 8% less time)
COMPACT_BELOW = 0.6  # the dead faces are dropped when fewer than this share of the face array lives
COSTLY_ROWS = 1024  # half-edges per CPU thread below which the costs are one launch
MAX_ROUNDS = 1000


@dataclass
class CollapseRecord:
    """What a decimation did: rounds run, collapses made (in all and per round), and whether it
    stopped short of the target (no valid collapse left)."""

    rounds: int = 0
    collapses: int = 0
    stuck: bool = False
    per_round: list = field(default_factory=list)


def warp_decimate(V: np.ndarray, F: np.ndarray, target_face_count: int, device=None,
                  record: CollapseRecord | None = None, quality: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Quadric edge collapse of the closed manifold ``(V, F)`` to ``target_face_count`` faces (one
    more where the target is odd: a closed mesh has an even number), on ``device`` (default the
    current one). It works on a copy in the unit frame (diagonal 1), so that a model and its scaled
    copy give the same result up to that scale. Stops short where no valid collapse is left
    (``record.stuck``). ``quality``: the face quality under which collapses cost more (default
    ``QUALITY``; ``SHAPELY_QUALITY`` for the envelope's decimation for shape).

    Returns
    -------
    V : (n, 3) float64 array
    F : (m, 3) int64 array

    Raises
    ------
    InputError
        ``(V, F)`` is not a closed, consistently oriented manifold.
    """
    V, F = np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)
    target = max(int(target_face_count), 4)
    if target >= len(F):
        return V, F
    if not is_closed_manifold(F, len(V)):
        raise InputError("the warp decimator needs a closed, consistently oriented manifold mesh")
    record = CollapseRecord() if record is None else record
    centre, scale = unit_frame(V)
    device = wp.get_device(device)
    mesh = _Mesh(vec3d_array((V - centre) / scale, device), vec3i_array(F.astype(np.int32), device))
    collapse_to(mesh, target, record, limits(QUALITY if quality is None else quality))
    points, tris = mesh.finish()
    return download(points) * scale + centre, download(tris).astype(np.int64)


def limits(quality: float = QUALITY) -> Limits:
    """The checks and cost settings of every collapse, as the kernels take them."""
    out = Limits()
    out.flip_cos, out.quality, out.floor, out.regulariser = FLIP_COS, quality, ERROR_FLOOR, REGULARISER
    return out


class _Mesh:
    """The mesh on the device while it is decimated: positions, faces, which faces live, the
    vertex quadrics and the identity map ``remap`` that each round's collapses bend and restore."""

    def __init__(self, points: wp.array, tris: wp.array):
        self.device = points.device
        self.points, self.tris = points, tris
        self.alive = wp.full(tris.shape[0], 1, dtype=wp.int32, device=self.device)
        self.faces = tris.shape[0]  # living faces
        n = points.shape[0]
        self.remap = all_indices(n, self.device)
        self.quadrics = Quadrics()
        self.quadrics.A = wp.empty(n, dtype=wp.mat33d, device=self.device)
        self.quadrics.b = wp.empty(n, dtype=wp.vec3d, device=self.device)
        self.quadrics.c = wp.empty(n, dtype=wp.float64, device=self.device)
        self.choices = None  # the half-edges' costs, kept from round to round
        self.dirty = wp.full(n, 1, dtype=wp.int32, device=self.device)  # vertices whose edges are costed again

    def surface(self) -> Surface:
        """The mesh with its ``vertex -> faces`` lists of the living faces, sorted by vertex then
        face (a stable radix sort of the corners)."""
        device, m, n = self.device, self.tris.shape[0], self.points.shape[0]
        out = Surface()
        out.points, out.tris, out.alive = self.points, self.tris, self.alive
        keys = wp.empty(6 * m, dtype=wp.int32, device=device)
        values = wp.empty(6 * m, dtype=wp.int32, device=device)
        wp.launch(corner_keys, dim=m, inputs=[out, n], outputs=[keys, values], device=device)
        wp.utils.radix_sort_pairs(keys, values, 3 * m)
        out.star_offsets = wp.empty(n + 1, dtype=wp.int32, device=device)
        wp.launch(star_offsets, dim=n + 1, inputs=[keys, 3 * m], outputs=[out.star_offsets], device=device)
        out.star_faces = values
        return out

    def compact(self) -> None:
        """Drop the dead faces (the half-edge arrays shrink with them: every edge is costed again)."""
        self.tris = compact_faces(self.tris, self.alive)
        self.alive = wp.full(self.tris.shape[0], 1, dtype=wp.int32, device=self.device)
        self.choices = None
        self.dirty.fill_(1)

    def half_edges(self) -> Choices:
        """The per-half-edge arrays: those of the round before, or new ones after a compaction."""
        if self.choices is None:
            half_edges = 3 * self.tris.shape[0]
            self.choices = Choices()
            self.choices.cost = wp.empty(half_edges, dtype=wp.float64, device=self.device)
            self.choices.target = wp.empty(half_edges, dtype=wp.vec3d, device=self.device)
            self.choices.taken = wp.empty(half_edges, dtype=wp.int32, device=self.device)
            self.dirty.fill_(1)
        return self.choices

    def mark_dirty(self, surface: Surface, moved: wp.array) -> None:
        """``dirty``: the ``moved`` vertices and their neighbours (on the faces after the round)."""
        self.dirty.zero_()
        wp.launch(spread_marks, dim=self.tris.shape[0], inputs=[surface, moved], outputs=[self.dirty],
                  device=self.device)

    def finish(self) -> tuple[wp.array, wp.array]:
        """The living faces on the vertices they use (in index order)."""
        self.compact()
        points, tris, _ = drop_unreferenced(self.points, self.tris)
        return points, tris


def collapse_to(mesh: _Mesh, target: int, record: CollapseRecord, settings: Limits) -> None:
    """Rounds of collapses on ``mesh`` until it has ``target`` faces (or one more), or none is left
    to make."""
    first = True
    while mesh.faces - target >= 2 and record.rounds < MAX_ROUNDS:
        surface = mesh.surface()
        if first:
            wp.launch(vertex_quadrics, dim=mesh.points.shape[0], inputs=[surface, settings],
                      outputs=[mesh.quadrics], device=mesh.device)
            first = False
        made = _round(mesh, surface, settings, target)
        record.rounds += 1
        record.collapses += made
        record.per_round.append(made)
        if made == 0:
            record.stuck = True
            break
        if mesh.faces < COMPACT_BELOW * mesh.tris.shape[0]:
            mesh.compact()


def _round(mesh: _Mesh, surface: Surface, settings: Limits, target: int) -> int:
    """One round: the costs, the independent set under the threshold (under none where the
    threshold leaves no edge), at most the collapses the target needs; returns how many were made."""
    device, half_edges = mesh.device, 3 * mesh.tris.shape[0]
    choices = mesh.half_edges()
    launch_rows(edge_costs, half_edges, [surface, mesh.quadrics, settings, mesh.dirty, 0], [choices], rows=(),
                device=device, first="first", min_rows=COSTLY_ROWS)
    threshold = _threshold(choices.cost, QUANTILE)
    if threshold is None:
        return 0
    edges = _select(mesh, surface, choices, threshold)
    if edges.shape[0] == 0:
        edges = _select(mesh, surface, choices, float("inf"))
    if edges.shape[0] == 0:
        return 0
    needed = (mesh.faces - target) // 2
    if edges.shape[0] > needed:
        edges = _cheapest(choices.cost, edges, needed)
    count = edges.shape[0]
    moved = wp.zeros(mesh.points.shape[0], dtype=wp.int32, device=device)
    wp.launch(collapse_edges, dim=count, inputs=[surface, mesh.quadrics, choices, edges],
              outputs=[mesh.remap, moved], device=device)
    wp.launch(remap_faces, dim=mesh.tris.shape[0], inputs=[surface, mesh.remap], device=device)
    wp.launch(restore_remap, dim=count, inputs=[surface, edges, mesh.remap], device=device)
    mesh.mark_dirty(surface, moved)
    mesh.faces -= 2 * count
    return count


def _threshold(cost: wp.array, quantile: float) -> float | None:
    """The cost within which ``quantile`` of the candidates lie (to the histogram's bin width,
    about 4%); None where there is no candidate."""
    bins = wp.zeros(HISTOGRAM_BINS, dtype=wp.int32, device=cost.device)
    wp.launch(cost_histogram, dim=cost.shape[0], inputs=[cost], outputs=[bins], device=cost.device)
    cumulative = np.cumsum(download(bins))
    if cumulative[-1] == 0:
        return None
    wanted = max(quantile * cumulative[-1], MIN_CANDIDATES)
    at = int(np.searchsorted(cumulative, max(1, int(np.ceil(wanted)))))
    if at >= HISTOGRAM_BINS - 1:
        return float("inf")
    return float(2.0 ** (HISTOGRAM_LOG2_LOW + (at + 1) / HISTOGRAM_PER_UNIT))


def _select(mesh: _Mesh, surface: Surface, choices: Choices, threshold: float) -> wp.array:
    """The half-edges that are the least key of both their ends' rings among the candidates of cost
    at most ``threshold``, in index order."""
    device, n, half_edges = mesh.device, mesh.points.shape[0], choices.cost.shape[0]
    best_cost = wp.empty(n, dtype=wp.float64, device=device)
    best_edge = wp.empty(n, dtype=wp.int32, device=device)
    ring_edge = wp.empty(n, dtype=wp.int32, device=device)
    wp.launch(vertex_best, dim=n, inputs=[surface, choices.cost, min(threshold, 1e299)],
              outputs=[best_cost, best_edge], device=device)
    wp.launch(ring_best, dim=n, inputs=[surface, best_cost, best_edge], outputs=[ring_edge], device=device)
    choices.taken.zero_()
    wp.launch(select_edges, dim=half_edges, inputs=[surface, ring_edge], outputs=[choices], device=device)
    positions, count = scan_flags(choices.taken)
    edges = wp.empty(count, dtype=wp.int32, device=device)
    wp.launch(taken_list, dim=half_edges, inputs=[choices.taken, positions], outputs=[edges], device=device)
    return edges


def _cheapest(cost: wp.array, edges: wp.array, count: int) -> wp.array:
    """The ``count`` half-edges of ``edges`` of least ``(cost, index)``, in index order (the last
    round's: one download of the costs)."""
    chosen = download(edges)
    order = np.lexsort((chosen, download(cost)[chosen]))[:count]
    return upload(np.sort(chosen[order]), wp.int32, cost.device)
