"""The always-on checks behind ``valid``, computed from scratch on the final cage.

Nothing here trusts the bookkeeping of step 3. A cage is valid when it is closed, edge- and
vertex-manifold, consistently and outwardly oriented, has no degenerate or sliver triangle and no two
vertices at one position (:mod:`warpcage.quality`), meets the model nowhere, meets itself nowhere
(faces that share a vertex or an edge included: they may not overlap or fold onto each other), and
every model vertex lies inside it by generalized winding number.

Enclosure: the exact (float64, all-faces) winding number decides. When the cage is closed and meets
the model nowhere, each connected component of the model lies wholly on one side of it, so one exact
winding number per component (and a small fixed sample, as a guard) decides every vertex. Otherwise
the cage is invalid anyway, and the count of outside vertices for the report is exact when that is
cheap (``EXACT_WINDING_BUDGET`` point-triangle pairs); else, for a closed cage, the sign from the
cage's pseudo-normals, confirmed exactly within that budget, so that checking a broken cage costs
no more than checking a valid one; an open cage's count is -1 (it has no inside).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .device import DeviceMesh, device_mesh
from .geometry import bbox_diagonal, signed_volume
from .kernels.quality import MIN_ANGLE_DEGREES
from .mesh import is_closed
from .quality import cage_quality
from .queries import cage_self_hits, connected_components, distances_to, exact_winding, faces_hitting, nearest_on
from .topology import edge_counts, vertex_fan_count

EXACT_WINDING_BUDGET = 8_000_000  # point-triangle pairs for an exact count, or exact checks, on an invalid cage
SAMPLE_SIZE = 1024
COMPONENT_SAMPLE = 64


@dataclass
class ModelFacts:
    """What verification needs of the model beyond its BVH, computed once per model.

    ``closed``: every edge in two faces, once each way; ``labels`` ``(n,)``: component label per
    vertex (:func:`connected_components`); ``volume``: signed volume, 0 for an open model;
    ``diagonal``: the length of its bounding box's diagonal.
    """

    closed: bool
    labels: np.ndarray
    volume: float
    diagonal: float

    @property
    def components(self) -> int:
        return int(len(np.unique(self.labels)))


def model_facts(model_V: np.ndarray, model_F: np.ndarray, closed: bool | None = None,
                volume: float | None = None) -> ModelFacts:
    """:class:`ModelFacts` of the model; ``closed`` and ``volume`` where already known (the
    clean-up tells them)."""
    closed = is_closed(model_F) if closed is None else bool(closed)
    if volume is None:
        volume = signed_volume(model_V, model_F) if closed else 0.0
    return ModelFacts(closed, connected_components(model_F, len(model_V)), float(volume) if closed else 0.0,
                      bbox_diagonal(model_V))


# The counts a valid cage has at 0 (and it is ``outward``), with the words the one-line summaries
# name a failed one in (:meth:`Verification.problems`), in that order; those of CLOSED say the cage
# is closed.
CLOSED = (
    ("boundary_edges", "open edges"),
    ("non_manifold_edges", "non-manifold edges"),
    ("inconsistent_edges", "inconsistently oriented edges"),
)
REQUIRED_ZERO = CLOSED + (
    ("non_manifold_vertices", "non-manifold vertices"),
    ("cage_model_intersections", "cage faces intersecting the model"),
    ("model_vertices_outside", "model vertices outside the cage"),
    ("self_intersections", "self-intersecting cage faces"),
    ("degenerate_faces", "degenerate faces"),
    ("sliver_faces", f"faces with an angle under {MIN_ANGLE_DEGREES} degrees"),
    ("duplicate_vertices", "vertices at a duplicate position"),
)


@dataclass
class Verification:
    valid: bool
    counts: dict
    distances: dict
    quality: dict = field(default_factory=dict)
    details: dict = field(default_factory=dict)

    def problems(self) -> list[str]:
        """One phrase per failed check, for a one-line summary."""
        c = self.counts
        if c.get("not_verified"):  # the time limit came first (warpcage.deadline)
            return ["not verified: time limit reached"]
        if c.get("too_few_faces", 0) > 0:  # no cage: nothing else to judge
            return [f"{4 - c['too_few_faces']} cage faces, too few for a closed cage",
                    f"{c['model_vertices_outside']} model vertices outside the cage"]
        out = [f"{c[key]} {label}" for key, label in REQUIRED_ZERO if c.get(key, 0) > 0]
        closed = not any(c.get(key, 0) for key, _ in CLOSED)
        if closed and not c.get("outward", True):  # an open or inconsistent cage has no orientation to judge
            out.append("faces oriented inward (the cage encloses a negative volume)")
        return out


def verify_cage(V: np.ndarray, F: np.ndarray, model_V: np.ndarray, model_F: np.ndarray, model: DeviceMesh,
                facts: ModelFacts | None = None) -> Verification:
    """Check the cage ``(V, F)`` against the model ``(model_V, model_F)`` (and its BVH ``model``;
    ``facts``, :func:`model_facts`, are computed here when not given).

    Returns
    -------
    Verification
        ``valid``, the count of every problem, triangle quality, and distances relative to the
        model's bounding-box diagonal, measured at the model's vertices (model to cage) and at the
        cage's vertices (cage to model); the volume ratio only for a closed model.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    if len(F) < 4:  # a start that made no shell: nothing to build a BVH of, nothing to query
        return _no_cage(V, F, model_V)
    counts: dict = {}
    details: dict = {}

    _, edge_count = edge_counts(F)
    counts["boundary_edges"] = int((edge_count == 1).sum())
    counts["non_manifold_edges"] = int((edge_count > 2).sum())
    _, directed_count = edge_counts(F, directed=True)
    counts["inconsistent_edges"] = int((directed_count > 1).sum())
    closed = all(counts[key] == 0 for key, _ in CLOSED)
    if closed:
        fans = vertex_fan_count(F, len(V))
        counts["non_manifold_vertices"] = int((fans > 1).sum())
        counts["unreferenced_vertices"] = int((fans == 0).sum())
    else:
        counts["non_manifold_vertices"] = -1
        counts["unreferenced_vertices"] = int(len(V) - len(np.unique(F)))
    volume = signed_volume(V, F)
    counts["outward"] = bool(closed and volume > 0.0)
    cage = device_mesh(V, F, winding=True, device=model.device)  # up once, on the model's device; every query reads it
    facts = model_facts(model_V, model_F) if facts is None else facts
    diag = facts.diagonal
    quality = cage_quality(V, F, diag, points=cage.points, tris=cage.tris)
    for key in ("degenerate_faces", "sliver_faces", "duplicate_vertices"):
        counts[key] = quality[key]

    hits = faces_hitting(model, None, None, points=cage.points, tris=cage.tris)
    counts["cage_model_intersections"] = int((hits >= 0).sum())
    details["intersecting_faces"] = np.flatnonzero(hits >= 0)

    self_hits = cage_self_hits(cage)
    counts["self_intersections"] = int((self_hits >= 0).sum())
    details["self_intersecting_faces"] = np.flatnonzero(self_hits >= 0)

    # one BVH query per model vertex gives its distance to the cage and, when needed, its fast sign
    if closed and counts["cage_model_intersections"] == 0:
        to_cage = distances_to(cage, model.points)
        outside, method = _outside_by_component(V, F, model_V, facts.labels)
    elif len(model_V) * len(F) <= EXACT_WINDING_BUDGET:  # already invalid, and small: count exactly
        to_cage = distances_to(cage, model.points)
        outside, method = exact_winding(model_V, V, F) < 0.5, "exact"
    elif closed:  # already invalid: a fast count for the report, confirmed within the budget
        nearest, _, fast_inside = nearest_on(cage, model.points, with_sign="normal", normals=False)
        to_cage = np.linalg.norm(nearest - model_V, axis=1)
        outside, method = _model_vertices_outside(V, F, model_V, fast_inside)
    else:  # an open cage has no inside to count against
        to_cage, outside, method = distances_to(cage, model.points), None, "not counted: the cage is not closed"
    counts["model_vertices_outside"] = -1 if outside is None else int(outside.sum())
    details["outside_vertices"] = np.zeros(0, dtype=np.int64) if outside is None else np.flatnonzero(outside)
    details["winding_method"] = method

    to_model = distances_to(model, cage.points)
    model_volume = facts.volume  # an open model has none
    distances = {
        "model_to_cage_max": float(to_cage.max() / diag),
        "model_to_cage_mean": float(to_cage.mean() / diag),
        "cage_to_model_max": float(to_model.max() / diag),
        "cage_to_model_mean": float(to_model.mean() / diag),
        # the least distance between the two, measured at both meshes' vertices: the clearance kept
        "min_clearance": float(min(to_cage.min(), to_model.min()) / diag),
        "cage_volume_ratio": float(volume / model_volume) if model_volume > 0 else None,
    }
    valid = counts["outward"] and all(counts[key] == 0 for key, _ in REQUIRED_ZERO)
    return Verification(bool(valid), counts, distances, quality, details)


def _no_cage(V: np.ndarray, F: np.ndarray, model_V: np.ndarray) -> Verification:
    """The verdict on fewer than four faces: no cage, every model vertex outside, distances infinite."""
    counts = {"too_few_faces": 4 - len(F), "boundary_edges": 0, "non_manifold_edges": 0, "inconsistent_edges": 0,
              "non_manifold_vertices": -1, "unreferenced_vertices": int(len(V) - len(np.unique(F))), "outward": False,
              "degenerate_faces": 0, "sliver_faces": 0, "duplicate_vertices": 0, "cage_model_intersections": 0,
              "self_intersections": 0, "model_vertices_outside": len(model_V)}
    none = np.zeros(0, dtype=np.int64)
    details = {"intersecting_faces": none, "self_intersecting_faces": none,
               "outside_vertices": np.arange(len(model_V)), "winding_method": "not counted: no cage"}
    distances = {key: float("inf") for key in ("model_to_cage_max", "model_to_cage_mean", "cage_to_model_max",
                                               "cage_to_model_mean")}
    distances["min_clearance"] = 0.0
    distances["cage_volume_ratio"] = None
    return Verification(False, counts, distances, {}, details)


def _outside_by_component(V, F, model_V, labels) -> tuple[np.ndarray, str]:
    """Model vertices outside a closed cage that meets the model nowhere, exactly.

    A connected component of the model then lies wholly on one side of the cage, so the exact
    winding number at one vertex per component decides the whole component; a fixed sample of
    ``COMPONENT_SAMPLE`` vertices more is checked as well, as a guard on the argument.
    """
    n = len(model_V)
    # a label is its component's least vertex (connected_components), so each component's is its own
    # label: isolated vertices are their own component
    representatives = np.flatnonzero(labels == np.arange(n))
    sample = np.linspace(0, n - 1, min(COMPONENT_SAMPLE, n)).astype(np.int64)
    confirm = np.unique(np.concatenate([representatives, sample]))
    confirm_outside = exact_winding(model_V[confirm], V, F) < 0.5
    component_outside = np.zeros(n, dtype=bool)
    component_outside[labels[confirm[confirm_outside]]] = True
    return component_outside[labels], "exact per component"


def _model_vertices_outside(V, F, model_V, fast_inside: np.ndarray) -> tuple[np.ndarray, str]:
    """Model vertices outside a closed cage that meets the model: the fast sign (the cage's
    pseudo-normals) confirmed exactly on a sample and where it says outside.

    The cage is invalid already, so the exact checks stay within ``EXACT_WINDING_BUDGET``
    point-triangle pairs: beyond that the vertices flagged outside are confirmed on an even sample
    of them, and the count is the fast sign's, so that a badly broken cage of a large model costs
    no more to check than a valid one.
    """
    n = len(model_V)
    points = max(COMPONENT_SAMPLE, EXACT_WINDING_BUDGET // max(len(F), 1))
    flagged = np.flatnonzero(~fast_inside)
    sample_size = min(SAMPLE_SIZE, n)
    method = "fast sign, confirmed exactly where outside"
    if len(flagged) + sample_size > points:
        sample_size = min(sample_size, points // 2)
        keep = min(len(flagged), points - sample_size)
        flagged = flagged[np.linspace(0, len(flagged) - 1, keep).astype(np.int64)]
        method = "fast sign, confirmed exactly on a sample"
    sample = np.linspace(0, n - 1, sample_size).astype(np.int64)
    confirm = np.unique(np.concatenate([sample, flagged]))
    outside = ~fast_inside
    outside[confirm] = exact_winding(model_V[confirm], V, F) < 0.5
    return outside, method
