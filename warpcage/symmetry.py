"""Mirror symmetry: planes, mirror images, the plane of best symmetry, a cage halved and mirrored,
and the check that a cage is its own mirror image.

A :class:`Plane` is ``normal . x = offset``. :func:`find_plane` scores the three axis planes
through the bounding-box centre and the three principal-axis planes through the area centroid by
how far the model's mirrored surface samples lie from the model (:func:`mirror_error`), and refines
the best by a few ICP-like steps. :func:`mirrored_halves` cuts a closed cage at a plane, keeps one
side and adds its mirror image, welded along the cut: symmetric by construction (the plane's
vertices are shared, every other vertex has its mirrored copy). :func:`check_symmetry` says,
independently of how the cage was made, whether every mirrored vertex is a cage vertex and every
mirrored face a cage face. Numpy, apart from the nearest-point queries on the model's BVH.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .device import DeviceMesh
from .geometry import bbox_diagonal, face_areas, smallest_angles, vertex_normals
from .queries import faces_hitting, nearest_on
from .topology import unique_edges

AXES = ("x", "y", "z")
SAMPLES = 1024  # surface points whose mirror images score a plane
PERCENTILE = 95  # the score: this percentile of their distances to the model
REFINE_STEPS = 6  # ICP-like steps refining the best candidate plane
TRIM = 80  # ... each step fits the pairs whose distance is below this percentile
AXIS_ANGLE = 1e-3  # a normal this close to an axis (radians) is made that axis exactly
AXIS_PREFERENCE = 1.1  # an axis plane whose error is at most this many times the best plane's is taken instead
SNAP_FRACTION = 0.1  # a cut this close to an end of an edge (of its length) moves that end onto the plane
# ... or away from it; where that makes the cage meet the model, the move pushed out along the
# vertex normal by these multiples of its length, in turn
# a vertex off the plane by less than this share of its edges' mean length is moved too: the first
# try's, and the next tries' where that cage fails its checks (a CAD cage running along the plane)
FLAT_FRACTIONS = (0.02, 0.1)
MOVES = (("onto", 0.0), ("away", 0.0), ("onto", 1.0), ("away", 1.0), ("onto", 3.0), ("away", 3.0))
ON_PLANE = 1e-12  # a vertex this close to the plane (of the cage's diagonal) is on it


@dataclass(frozen=True)
class Plane:
    """The plane ``normal . x = offset`` (``normal`` a unit vector); ``axis`` names it when the
    normal is exactly a coordinate axis, whose mirror then changes one coordinate only."""

    normal: np.ndarray
    offset: float
    axis: str | None = None

    @classmethod
    def through_box_centre(cls, V: np.ndarray, axis: str) -> Plane:
        """The plane perpendicular to ``axis`` ("x", "y" or "z") through the bounding-box centre of ``V``."""
        k = AXES.index(axis)
        return cls(np.eye(3)[k], 0.5 * float(V[:, k].min() + V[:, k].max()), axis)

    @classmethod
    def make(cls, normal, offset: float) -> Plane:
        """A plane of any unit ``normal`` (made to point along its largest component's positive axis)."""
        n = np.asarray(normal, dtype=np.float64)
        n = n / np.linalg.norm(n)
        sign = 1.0 if n[np.argmax(np.abs(n))] > 0 else -1.0
        return cls(sign * n, sign * float(offset))

    def distance(self, P: np.ndarray) -> np.ndarray:
        """Signed distances ``(k,)`` of points ``(k, 3)`` from the plane (positive on the normal's side)."""
        if self.axis is not None:
            return P[:, AXES.index(self.axis)] - self.offset
        return P @ self.normal - self.offset

    def mirror(self, P: np.ndarray) -> np.ndarray:
        """The mirror images of points ``(k, 3)``."""
        P = np.asarray(P, dtype=np.float64)
        if self.axis is not None:
            out = P.copy()
            k = AXES.index(self.axis)
            out[:, k] = 2.0 * self.offset - P[:, k]
            return out
        return P - 2.0 * self.distance(P)[:, None] * self.normal

    def project(self, P: np.ndarray) -> np.ndarray:
        """Points ``(k, 3)`` moved onto the plane along its normal (exactly on it for an axis plane)."""
        if self.axis is not None:
            out = np.array(P, dtype=np.float64)
            out[:, AXES.index(self.axis)] = self.offset
            return out
        return P - self.distance(P)[:, None] * self.normal

    def as_dict(self) -> dict:
        return {"normal": [float(c) for c in self.normal], "offset": float(self.offset), "axis": self.axis}

    def __str__(self) -> str:
        if self.axis is not None:
            return f"{self.axis} = {self.offset:.6g}"
        n = self.normal
        return f"({n[0]:.4f}, {n[1]:.4f}, {n[2]:.4f}) . p = {self.offset:.6g}"


def mirror_mesh(V: np.ndarray, F: np.ndarray, plane: Plane) -> tuple[np.ndarray, np.ndarray]:
    """The mirror image of ``(V, F)``: vertices mirrored, each face's winding reversed so that its
    normal still points out."""
    return plane.mirror(V), np.asarray(F)[:, ::-1].copy()


def surface_samples(V: np.ndarray, F: np.ndarray, count: int = SAMPLES, seed: int = 0) -> np.ndarray:
    """``count`` points spread over the surface by area (a fixed seed: the same points every run)."""
    rng = np.random.default_rng(seed)
    areas = face_areas(V, F)
    faces = rng.choice(len(F), size=count, p=areas / areas.sum())
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    a, b, c = (V[F[faces, k]] for k in range(3))
    return a + u[:, None] * (b - a) + v[:, None] * (c - a)


def mirror_error(model: DeviceMesh, samples: np.ndarray, plane: Plane, diag: float) -> float:
    """How far the model is from its mirror image: the ``PERCENTILE``th percentile of the distances
    from the mirrored ``samples`` to the model, a fraction of ``diag``."""
    return float(np.percentile(_mirror_gaps(model, samples, plane)[1], PERCENTILE) / diag)


def _mirror_gaps(model: DeviceMesh, samples: np.ndarray, plane: Plane) -> tuple[np.ndarray, np.ndarray]:
    """The points of the model nearest the mirrored samples, and their distances."""
    mirrored = plane.mirror(samples)
    nearest = nearest_on(model, mirrored, with_sign=False, normals=False)[0]
    return nearest, np.linalg.norm(nearest - mirrored, axis=1)


def candidate_planes(V: np.ndarray, F: np.ndarray) -> list[Plane]:
    """The three axis planes through the bounding-box centre of ``(V, F)`` and the three planes
    through its area centroid perpendicular to its principal axes (of the face centroids weighted
    by area: a symmetric mesh's are exactly symmetric, so its plane is one of them; within
    ``AXIS_ANGLE`` of an axis, that axis exactly)."""
    planes = [Plane.through_box_centre(V, axis) for axis in AXES]
    areas = face_areas(V, F)
    centres = V[F].mean(axis=1)
    centroid = areas @ centres / areas.sum()
    offsets = centres - centroid
    _, vectors = np.linalg.eigh((offsets * areas[:, None]).T @ offsets)
    planes += [_axis_or(Plane.make(vectors[:, k], vectors[:, k] @ centroid)) for k in range(3)]
    return planes


def refine(model: DeviceMesh, samples: np.ndarray, plane: Plane, diag: float) -> tuple[Plane, float]:
    """A few ICP-like steps from ``plane``: each sample and the model point nearest its mirror image
    are taken as a mirror pair, and the plane bisecting the closest pairs is fitted (its normal the
    pairs' summed differences, its offset their midpoints' mean). A normal that ends within
    ``AXIS_ANGLE`` of an axis is made that axis exactly. Returns the best plane seen and its
    :func:`mirror_error`."""
    best, best_error = plane, np.inf
    for step in range(REFINE_STEPS + 1):
        nearest, gaps = _mirror_gaps(model, samples, plane)
        error = float(np.percentile(gaps, PERCENTILE) / diag)
        if error < best_error:
            best, best_error = plane, error
        if step == REFINE_STEPS:
            break
        close = gaps <= np.percentile(gaps, TRIM)
        p, q = samples[close], nearest[close]
        sides = np.sign((p - q) @ plane.normal)
        normal = ((p - q) * sides[:, None]).sum(axis=0)
        if not np.linalg.norm(normal) > 0:
            break
        normal /= np.linalg.norm(normal)
        plane = _axis_or(Plane.make(normal, float(np.mean(0.5 * (p + q) @ normal))))
    return best, best_error


def _axis_or(plane: Plane) -> Plane:
    """``plane`` as an axis plane (same offset) where its normal is within ``AXIS_ANGLE`` of the axis."""
    k = int(np.argmax(np.abs(plane.normal)))
    if np.arccos(min(abs(plane.normal[k]), 1.0)) < AXIS_ANGLE:
        return Plane(np.eye(3)[k], plane.offset, AXES[k])
    return plane


def find_plane(model: DeviceMesh, V: np.ndarray, F: np.ndarray, exact: float = 0.0) -> tuple[Plane, float, list[dict]]:
    """The plane of best mirror symmetry of the model ``(V, F)`` (on the device as ``model``); a
    candidate with an error of at most ``exact`` is taken as it is.

    Returns
    -------
    plane : Plane
        The best of :func:`candidate_planes`, refined (:func:`refine`) unless within ``exact``; but
        the best axis plane where its error is at most ``AXIS_PREFERENCE`` times that plane's
        (a scan's noise makes many planes about as good: the axis plane mirrors exactly).
    error : float
        Its :func:`mirror_error`, a fraction of the bounding-box diagonal.
    candidates : list of dict
        Each candidate plane and its error, for the report.
    """
    diag = bbox_diagonal(V)
    samples = surface_samples(V, F)
    scored = [(mirror_error(model, samples, plane, diag), plane) for plane in candidate_planes(V, F)]
    candidates = [{**plane.as_dict(), "error": error} for error, plane in scored]
    error, best = min(scored, key=lambda pair: pair[0])
    if error > exact:  # not symmetric to rounding: refined
        best, error = refine(model, samples, best, diag)
    axis_error, axis_plane = min(((e, p) for e, p in scored if p.axis is not None), key=lambda pair: pair[0])
    if axis_error <= AXIS_PREFERENCE * error:  # as good, to within the noise of a scan: the axis plane
        return axis_plane, axis_error, candidates
    return best, error, candidates


def mirrored_halves(V: np.ndarray, F: np.ndarray, plane: Plane, side: int = 1, model: DeviceMesh | None = None,
                    flat: float = FLAT_FRACTIONS[0]) -> tuple[np.ndarray, np.ndarray]:
    """The closed mesh ``(V, F)`` cut at ``plane``: the part on ``side`` (+1: the normal's side, -1
    the other) and its mirror image, welded along the cut.

    Where the plane cuts an edge within ``SNAP_FRACTION`` of an end (the cut would leave a sliver),
    that end is moved onto the plane, and so is a vertex off it by less than ``flat`` of its edges'
    mean length; or, where that makes a face around it meet ``model`` (a ``DeviceMesh``) or its
    mirror image, away from it far enough; a vertex that no move keeps clear of them stays
    (:func:`_snap`). The cut's vertices lie exactly
    on the plane and are shared by the two halves; every other vertex has its mirror image, and
    every face its mirrored face with the winding reversed. The result is not checked here: a cage
    that only touches the plane from one side gives a mesh the verification rejects.
    """
    V = np.array(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    s = side * plane.distance(V)
    on = np.abs(s) <= ON_PLANE * bbox_diagonal(V)
    V[on], s[on] = plane.project(V[on]), 0.0
    V, s = _snap(V, F, s, side, plane, model, flat)
    V, F, on_plane = _cut(V, F, s, plane)
    keep = np.zeros(len(V), dtype=bool)
    keep[np.unique(F)] = True
    copies = keep & ~on_plane
    index = np.full(len(V), -1, dtype=np.int64)
    index[keep] = np.arange(int(keep.sum()))
    mirror_index = index.copy()
    mirror_index[copies] = int(keep.sum()) + np.arange(int(copies.sum()))
    out_V = np.concatenate([V[keep], plane.mirror(V[copies])])
    out_F = np.concatenate([index[F], mirror_index[F][:, ::-1]])
    return out_V, out_F


def _snap(V: np.ndarray, F: np.ndarray, s: np.ndarray, side: int, plane: Plane, model: DeviceMesh | None,
          flat: float, rounds: int = 3):
    """The ends of cut edges within ``SNAP_FRACTION`` of the cut, and the vertices nearly on the
    plane (:func:`_near_cuts`), moved, each by the first move of :data:`MOVES` after which no face
    around it meets the model or its mirror image: onto the plane (where the plane crosses its ring
    at most twice, else the cut would pinch there), or along ``away`` (the kept side's normal) to
    the distance :func:`_near_cuts` asks; either, where the cage hugs the model, pushed out along
    the vertex normal too (by a multiple of the move). ``s`` is the kept side's signed distance,
    updated with ``V``."""
    edges, away = unique_edges(F), side * plane.normal
    for _ in range(rounds):
        near, needed = _near_cuts(V, edges, s, flat)
        if len(near) == 0:
            break
        normals = vertex_normals(V, F)
        in_plane = normals - (normals @ away)[:, None] * away
        in_plane /= np.maximum(np.linalg.norm(in_plane, axis=1), 1e-300)[:, None]
        for kind, out in MOVES:
            if kind == "onto":
                which = near[_ring_crossings(F, s, near) <= 2]
                step = np.abs(s[which])
                to = plane.project(V[which]) + (out * step)[:, None] * in_plane[which]
            else:
                which = near
                target = np.sign(s[which]) * np.maximum(np.abs(s[which]), 1.01 * needed[which])
                step = np.abs(target - s[which])
                to = V[which] + (target - s[which])[:, None] * away + (out * step)[:, None] * normals[which]
            moved = np.isin(which, _try_moves(V, F, which, to, model, plane))
            V[which[moved]] = to[moved]
            s[which[moved]] = 0.0 if kind == "onto" else side * plane.distance(to[moved])
            near = np.setdiff1d(near, which[moved])
            if len(near) == 0:
                break
    return V, s


def _near_cuts(V: np.ndarray, edges: np.ndarray, s: np.ndarray, flat: float) -> tuple[np.ndarray, np.ndarray]:
    """The vertices to move, and for every vertex the distance from the plane that would do
    (``(n,)``, 0 where none is needed): those within ``SNAP_FRACTION`` of a cut of one of their
    edges (at that distance none of their cuts is), and those off the plane by less than
    ``flat`` of their edges' mean length (their faces nearly lie in it, and would fold
    onto their mirror images)."""
    a, b = edges[:, 0], edges[:, 1]
    lengths = np.linalg.norm(V[a] - V[b], axis=1)
    mean = np.bincount(a, lengths, len(s)) + np.bincount(b, lengths, len(s))
    mean /= np.maximum(np.bincount(a, minlength=len(s)) + np.bincount(b, minlength=len(s)), 1)
    needed = np.where((s != 0.0) & (np.abs(s) < flat * mean), flat * mean, 0.0)
    cut = s[a] * s[b] < 0.0
    a, b = a[cut], b[cut]
    t = s[a] / (s[a] - s[b])
    ratio = SNAP_FRACTION / (1.0 - SNAP_FRACTION)
    np.maximum.at(needed, a, np.where(t < SNAP_FRACTION, ratio * np.abs(s[b]), 0.0))
    np.maximum.at(needed, b, np.where(t > 1.0 - SNAP_FRACTION, ratio * np.abs(s[a]), 0.0))
    return np.flatnonzero(needed > np.abs(s)), needed


def _try_moves(V: np.ndarray, F: np.ndarray, vertices: np.ndarray, to: np.ndarray, model: DeviceMesh | None,
               plane: Plane) -> np.ndarray:
    """Of ``vertices``, those whose move to ``to`` (all at once) leaves every face around them clear
    of the model and of its mirror image (their mirror images clear of the model); all of them
    where there is no model to meet."""
    if len(vertices) == 0 or model is None:
        return vertices
    trial = V.copy()
    trial[vertices] = to
    around = np.flatnonzero(np.isin(F, vertices).any(axis=1))
    hit = faces_hitting(model, trial, F[around]) >= 0
    hit |= faces_hitting(model, plane.mirror(trial), F[around]) >= 0
    blocked = np.unique(F[around[hit]])
    return vertices[~np.isin(vertices, blocked)]


def _ring_crossings(F: np.ndarray, s: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """For each of ``vertices``, the faces around it whose opposite edge the plane cuts: how many
    times the plane crosses its ring."""
    count = np.zeros(len(s), dtype=np.int64)
    for k in range(3):
        u, w = F[:, (k + 1) % 3], F[:, (k + 2) % 3]
        np.add.at(count, F[:, k], (s[u] * s[w] < 0.0).astype(np.int64))
    return count[vertices]


def _cut(V: np.ndarray, F: np.ndarray, s: np.ndarray, plane: Plane):
    """The faces of ``(V, F)`` on the side where ``s > 0``, those the plane crosses cut there.

    Returns the vertices (the cut points, exactly on the plane, appended), the kept faces, and
    which vertices lie on the plane."""
    edges = unique_edges(F)
    cut = s[edges[:, 0]] * s[edges[:, 1]] < 0.0
    a, b = edges[cut, 0], edges[cut, 1]
    t = s[a] / (s[a] - s[b])
    points = plane.project(V[a] + t[:, None] * (V[b] - V[a]))
    point_of = {(int(i), int(j)): len(V) + k for k, (i, j) in enumerate(zip(a, b))}
    V = np.concatenate([V, points])
    on_plane = np.concatenate([s == 0.0, np.ones(len(points), dtype=bool)])
    s = np.concatenate([s, np.zeros(len(points))])
    whole = (s[F] >= 0.0).all(axis=1) & (s[F] > 0.0).any(axis=1)
    crossed = F[(s[F] > 0.0).any(axis=1) & (s[F] < 0.0).any(axis=1)]
    polygons = [_kept_polygon(face, s, point_of) for face in crossed]
    triangles = np.array([p for p in polygons if len(p) == 3], dtype=np.int64).reshape(-1, 3)
    quads = np.array([p for p in polygons if len(p) == 4], dtype=np.int64).reshape(-1, 4)
    return V, np.concatenate([F[whole], triangles, _split_quads(V, quads)]).astype(np.int64), on_plane


def _kept_polygon(face: np.ndarray, s: np.ndarray, point_of: dict) -> list[int]:
    """The part of a face on the ``s >= 0`` side, as a polygon (its vertices and cut points, in order)."""
    polygon = []
    for k in range(3):
        u, v = int(face[k]), int(face[(k + 1) % 3])
        if s[u] >= 0.0:
            polygon.append(u)
        if s[u] * s[v] < 0.0:
            polygon.append(point_of[(min(u, v), max(u, v))])
    return polygon


def _split_quads(V: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """Quads ``(k, 4)`` as triangles ``(2k, 3)``, each by the diagonal whose two triangles have the
    larger smallest angle."""
    p0, p1, p2, p3 = quads.T
    first = np.stack([np.stack([p0, p1, p2], 1), np.stack([p0, p2, p3], 1)], axis=1)  # (k, 2, 3)
    second = np.stack([np.stack([p0, p1, p3], 1), np.stack([p1, p2, p3], 1)], axis=1)
    worst = [smallest_angles(V, split.reshape(-1, 3)).reshape(-1, 2).min(axis=1) for split in (first, second)]
    return np.where((worst[0] >= worst[1])[:, None, None], first, second).reshape(-1, 3)


@dataclass
class SymmetryCheck:
    """Whether a cage is its own mirror image: ``max_error`` the largest distance from a mirrored
    vertex to the nearest cage vertex (a fraction of the cage's diagonal; infinite where one has no
    cage vertex within the tolerance), ``unmatched_faces`` the mirrored faces that are no cage face,
    ``symmetric`` both within ``tolerance``."""

    max_error: float
    unmatched_faces: int
    tolerance: float
    symmetric: bool

    def as_dict(self) -> dict:
        return {"max_error": self.max_error, "unmatched_faces": self.unmatched_faces, "tolerance": self.tolerance,
                "symmetric": self.symmetric}


def check_symmetry(V: np.ndarray, F: np.ndarray, plane: Plane, tolerance: float) -> SymmetryCheck:
    """Whether the mesh ``(V, F)`` is symmetric about ``plane``: every mirrored vertex within
    ``tolerance`` (a fraction of the bounding-box diagonal) of a vertex, and every mirrored face
    (through that matching, its winding reversed) a face of the mesh."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    diag = bbox_diagonal(V)
    mirrored = plane.mirror(V)
    match = _matching_vertices(mirrored, V, tolerance * diag)
    matched = match >= 0
    error = float(np.linalg.norm(V[match[matched]] - mirrored[matched], axis=1).max(initial=0.0) / diag)
    if not matched.all():
        error = float("inf")
    faces = match[F][:, ::-1]
    usable = (faces >= 0).all(axis=1)
    unmatched = int((~usable).sum()) + int((~_rows_in(_rotated(faces[usable]), _rotated(F))).sum())
    return SymmetryCheck(error, unmatched, tolerance, bool(error <= tolerance and unmatched == 0))


def _matching_vertices(points: np.ndarray, V: np.ndarray, tolerance: float) -> np.ndarray:
    """For each of ``points``, a vertex of ``V`` within ``tolerance`` per coordinate, or -1: both
    hashed on eight grids of cells ``2 * tolerance`` wide, shifted by half a cell along each axis
    (two points that close share a cell of one of them)."""
    match = np.full(len(points), -1, dtype=np.int64)
    cell = 2.0 * max(tolerance, 1e-300)
    for shift in np.ndindex(2, 2, 2):
        keys = np.floor(np.concatenate([V, points]) / cell + 0.5 * np.asarray(shift)).astype(np.int64)
        _, inverse = np.unique(keys, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        owner = np.full(inverse.max() + 1, -1, dtype=np.int64)
        owner[inverse[:len(V)][::-1]] = np.arange(len(V))[::-1]  # the first vertex of each cell
        found = owner[inverse[len(V):]]
        close = (found >= 0) & (np.abs(V[np.maximum(found, 0)] - points).max(axis=1) <= tolerance)
        match = np.where((match < 0) & close, found, match)
    return match


def _rotated(F: np.ndarray) -> np.ndarray:
    """Each face rotated to start at its smallest index (the winding kept)."""
    first = np.argmin(F, axis=1)
    return np.stack([F[np.arange(len(F)), (first + k) % 3] for k in range(3)], axis=1)


def _rows_in(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``(len(A),)`` bool: whether each row of ``A`` is a row of ``B``."""
    if len(A) == 0:
        return np.zeros(0, dtype=bool)
    base = int(max(A.max(), B.max())) + 1
    keys = lambda X: (X[:, 0] * base + X[:, 1]) * base + X[:, 2]  # noqa: E731
    return np.isin(keys(A), keys(B))
