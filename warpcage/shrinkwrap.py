"""Fallback cage: a remeshed, inflated convex hull, shrunk towards the model move by move.

When the paper's pipeline cannot make a valid cage (decimation that tangles a high-genus CAD part,
limbs the cage cannot follow), this starts from a cage that is valid by construction and keeps it
valid: every vertex move is tested by the same kernel as step 3 (its star clear of the model and of
the rest of the cage) before it is made. The result is looser than the paper's where the model
has deep concavities, but it is a cage; the report says which strategy made it.
"""

from __future__ import annotations

import time

import numpy as np

from .device import DeviceMesh
from .geometry import bbox_diagonal, total_area, unit_frame, vertex_normals
from .locks import PYMESHLAB
from .mesh import InputError
from .queries import faces_hitting
from .tighten import pull_in
from .topology import is_closed_manifold

SHRINK_STEPS = 16
SHRINK_ROUNDS = 12
INFLATE_TRIES = 8
HULL_CHUNK = 200_000
FLAT_HULL_LIFT = 0.01  # the hull of a flat model: its points lifted off their plane by this part of the diagonal


def convex_hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull of ``points`` (n, 3) as ``(V, F)``, outward.

    Large sets are reduced first to the hull vertices of chunks (the hull of their union is the
    same): qhull inside pymeshlab has been seen to crash on millions of points.
    """
    import pymeshlab

    def hull_of(P):
        with PYMESHLAB:  # not thread-safe (warpcage.locks)
            ms = pymeshlab.MeshSet()
            ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.ascontiguousarray(P, dtype=np.float64)))
            ms.generate_convex_hull()
            out = ms.current_mesh()
            hull_V, hull_F = np.array(out.vertex_matrix()), np.array(out.face_matrix(), dtype=np.int64)
            del out, ms
        used, hull_F = np.unique(hull_F, return_inverse=True)  # qhull's output keeps every input point
        return hull_V[used], hull_F.reshape(-1, 3)

    points = np.asarray(points, dtype=np.float64)
    if len(points) >= 3 and _flat(points):  # qhull finds no hull of coplanar points: a thin slab around them
        normal = np.linalg.svd(points - points.mean(axis=0), full_matrices=False)[2][-1]
        lift = FLAT_HULL_LIFT * bbox_diagonal(points) * normal
        points = np.concatenate([points + lift, points - lift])
    while len(points) > HULL_CHUNK:
        chunks = np.array_split(points, int(np.ceil(len(points) / HULL_CHUNK)))
        reduced = np.concatenate([hull_of(chunk)[0] for chunk in chunks])
        if len(reduced) > 0.9 * len(points):  # (nearly) every point is extreme: nothing to gain
            break
        points = reduced
    return hull_of(points)


def _flat(points: np.ndarray) -> bool:
    """Whether ``points`` (n, 3) lie on a plane (or a line), to rounding."""
    centred = points - points.mean(axis=0)
    singular = np.linalg.svd(centred, compute_uv=False)
    return bool(singular[-1] <= 1e-9 * max(singular[0], 1e-300))


def hull_cage(V: np.ndarray, F: np.ndarray, target_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull of ``V`` remeshed isotropically to about ``target_vertices`` vertices.

    Remeshing can leave a non-manifold edge on some hulls; then it is tried again at slightly
    other edge lengths, and the plain hull is used if none comes out closed and manifold.
    """
    try:
        import pymeshlab
    except ImportError:
        raise InputError("the fallback cage needs pymeshlab (pip install pymeshlab)") from None
    V = np.asarray(V, dtype=np.float64)
    centre, scale = unit_frame(V)
    hV, hF = convex_hull((V - centre) / scale)  # unit size: pymeshlab's tolerances are absolute
    area = total_area(hV, hF)
    # a closed mesh of n vertices has about 2n faces; equilateral faces of side L have area L^2 sqrt(3)/4
    edge = np.sqrt(4.0 * area / (2.0 * max(target_vertices, 4) * np.sqrt(3.0)))
    for factor in (1.0, 0.95, 1.05, 0.9):
        length = edge * factor
        with PYMESHLAB:  # not thread-safe (warpcage.locks)
            ms = pymeshlab.MeshSet()
            ms.add_mesh(pymeshlab.Mesh(vertex_matrix=hV, face_matrix=np.asarray(hF, dtype=np.int32)))
            ms.meshing_isotropic_explicit_remeshing(
                iterations=8, adaptive=False, selectedonly=False, targetlen=pymeshlab.PureValue(length),
                featuredeg=30.0, checksurfdist=True, maxsurfdist=pymeshlab.PureValue(length / 4), splitflag=True,
                collapseflag=True, swapflag=True, smoothflag=True, reprojectflag=True,
            )
            out = ms.current_mesh()
            rV, rF = np.array(out.vertex_matrix(), dtype=np.float64), np.array(out.face_matrix(), dtype=np.int64)
            del out, ms
        if is_closed_manifold(rF, len(rV)):
            return rV * scale + centre, rF
    return hV * scale + centre, hF


def inflate(V: np.ndarray, F: np.ndarray, model: DeviceMesh, diag: float) -> np.ndarray:
    """Push a hull-like cage out along its vertex normals until no face meets the model."""
    vertex_normal = vertex_normals(V, F)
    distance = 0.01 * diag
    for _ in range(INFLATE_TRIES):
        out = V + distance * vertex_normal
        if not np.any(faces_hitting(model, out, F, np.arange(len(F))) >= 0):
            return out
        distance *= 2.0
    return out


def shrinkwrap_cage(model_V: np.ndarray, model_F: np.ndarray, model: DeviceMesh, target_vertices: int, hull=None,
                    time_limit: float | None = None):
    """A valid-by-construction cage of about ``target_vertices`` vertices around the model.

    ``hull`` may bring the remeshed hull ``(V, F)`` of :func:`hull_cage`, made earlier or elsewhere
    (it is the only part that needs pymeshlab). ``time_limit`` (seconds, from the call) stops the
    shrinking: the cage is then looser, not broken (the report says it stopped).

    Returns
    -------
    V : (n, 3) float64 array
    F : (m, 3) int64 array
    record : dict, what was done
    """
    tic = time.perf_counter()
    diag = bbox_diagonal(model_V)
    V, F = hull if hull is not None else hull_cage(model_V, model_F, target_vertices)
    V = inflate(V, F, model, diag)
    edge = float(np.mean(np.linalg.norm(V[F[:, 1]] - V[F[:, 0]], axis=1)))
    deadline = None if time_limit is None else tic + time_limit
    V, F, moves = pull_in(V, F, model, 0.25 * edge, np.arange(len(V)), rounds=SHRINK_ROUNDS, steps=SHRINK_STEPS,
                          rng=np.random.default_rng(0), min_fraction=0.02, deadline=deadline)
    stopped = "time limit" if deadline is not None and time.perf_counter() >= deadline else "done"
    return V, F, {"strategy": "shrink-wrapped convex hull", "hull_vertices": len(V), "moves": moves,
                  "stopped": stopped}
