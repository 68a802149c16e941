"""Step 1: the initial cage, by pymeshlab's quadric edge collapse (or, with ``decimator="warp"``, by
the parallel one on the Warp device, :mod:`warpcage.warp_decimate`).

pymeshlab is imported only here, and only when decimation runs, so the rest of the package works
without it (a caller can bring their own ``initial_cage``).

A fine mesh far above the target (the envelope's marching-cubes shell) can first be reduced by
fast-simplification's quadric collapse, an order of magnitude faster than pymeshlab's but without
its topology guard, to ``PREREDUCE_FACTOR`` times the target; pymeshlab makes the last and
largest-scale collapses, with every guard. Where the fast collapse pinches the mesh in a few
places, it is redone with the faces there kept out of it; a pre-reduced mesh that is still not a
closed manifold is thrown away (a less reduced one is tried, then pymeshlab decimates the original).
"""

from __future__ import annotations

import numpy as np

from .geometry import unit_frame
from .locks import FAST_SIMPLIFICATION, PYMESHLAB
from .mesh import InputError
from .topology import edge_counts, is_closed_manifold, is_closed_oriented, unique_edges, vertex_fan_count

PREREDUCE_FACTOR = 4  # a pre-reduction stops at this many times the target's faces (3 saves 5% on held-out
# envelope cages, but a thin CAD hook's shell then pinches and its decimation costs 4 times as much)
PREREDUCE_ABOVE = 2.5  # ... and runs only on meshes with more than this many times the target's faces
PREREDUCE_GUARDED = 20_000  # faces left to pymeshlab at most, down to twice the target: its guarded collapses cost
PREREDUCE_SIZE = 100.0  # bounding-box diagonal of the copy that is pre-reduced
# fast-simplification's ``agg`` (its default): lower keeps more but may stop short of the goal
PREREDUCE_AGGRESSIVENESS = 7.0
FREEZE_ROUNDS = 3  # times a pinched pre-reduction is redone with the pinched places kept as they were ...
FREEZE_GROWTH = 0.5  # ... while they are fewer faces than this part of its goal
DECIMATORS = ("pymeshlab", "warp")  # the quadric edge collapses decimate() can run ...
DECIMATOR_NAMES = ("auto", *DECIMATORS)  # ... and the values of the ``decimator`` option
# ``decimator="auto"`` (the default): the Warp decimator on a CUDA device for a collapse of at least AUTO_WARP_FACES
# faces, else pymeshlab. On an H100 the Warp one takes a bumpy 81920-face sphere to 40000 and 20000 faces in 0.18 and
# 0.21 s against pymeshlab's 0.45 and 0.60 s, the envelope's 40000-face shell of a 1.1M-face model to 20000 in
# 0.34 s of decimation against 0.53 s, and the shells of a 4.3M-face model (pre-reduced to 80k-160k faces) in 0.6 s
# against 0.8-2.7 s, cages as tight (docs/benchmarks/gpu/); smaller collapses are unmeasured on a GPU and cost little
# either way. On the CPU it takes 3.2 times pymeshlab's time at 1.04 times its Hausdorff distance
# (docs/benchmarks/decimate/cpu.md).
AUTO_WARP_FACES = 30_000
TARGET_SLACK = 0.02  # a warp decimation that stops further than this above the target is finished by pymeshlab


def euler_characteristic(F: np.ndarray, closed: bool = False) -> int:
    """V - E + F over the vertices that faces reference; ``closed`` (every edge in two faces, as
    the caller knows) counts the edges as ``3F / 2`` instead of finding them."""
    F = np.asarray(F)
    referenced = int(np.count_nonzero(np.bincount(F.reshape(-1)))) if F.size else 0
    edges = 3 * len(F) // 2 if closed else len(unique_edges(F))
    return referenced - edges + len(F)


def target_faces(F: np.ndarray, vertices: int | None = None, faces: int | None = None,
                 chi: int | None = None) -> int:
    """Face count to decimate to, from a vertex or a face target.

    On a closed mesh ``F = 2 (V - chi)``, so a vertex target maps to faces through the Euler
    characteristic ``chi`` of the input (which decimation with topology preservation keeps; given,
    where the caller has it, or counted here).
    """
    if (vertices is None) == (faces is None):
        raise InputError("give exactly one cage size: vertices or faces")
    if faces is not None:
        if int(faces) < 4:
            raise InputError(f"a cage needs at least 4 faces; asked for {faces}")
        return int(faces)
    if int(vertices) < 4:
        raise InputError(f"a cage needs at least 4 vertices; asked for {vertices}")
    return max(4, 2 * (int(vertices) - (euler_characteristic(F) if chi is None else int(chi))))


def decimator_for(name: str, device, faces: int) -> str:
    """The quadric edge collapse that the option ``decimator=name`` runs for ``faces`` faces on
    ``device``: ``name`` itself, or for ``"auto"`` the Warp decimator on a CUDA device from
    ``AUTO_WARP_FACES`` faces on, else pymeshlab."""
    if name != "auto":
        return name
    return "warp" if str(device).startswith("cuda") and faces >= AUTO_WARP_FACES else "pymeshlab"


def decimate(V: np.ndarray, F: np.ndarray, target_face_count: int, shapely: bool = False,
             prereduce: float = 0.0, decimator: str = "pymeshlab",
             record: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Quadric edge collapse of ``(V, F)`` to about ``target_face_count`` faces.

    Every filter parameter is passed on every call: pymeshlab otherwise reuses the value last passed
    in the same process. Topology is preserved: without it, small cages of thin models come out
    non-watertight and self-intersecting.

    ``shapely`` favours well-shaped triangles over fidelity (a higher quality threshold, and
    pymeshlab's planar quadrics, which keep flat regions from collapsing into slivers): for the
    envelope start, whose shell is only an approximation anyway.

    ``prereduce``, where not 0, first reduces a closed mesh of more than ``PREREDUCE_ABOVE`` times the
    target to ``prereduce`` times it (``PREREDUCE_FACTOR`` for True) with fast-simplification (when
    installed), keeping the result only if it is still a closed manifold (:func:`prereduced`).

    ``decimator`` ``"auto"`` is :func:`decimator_for`'s choice on the current Warp device, for the
    faces left after the pre-reduction. ``"warp"`` makes the last collapses with
    :func:`warpcage.warp_decimate.warp_decimate` on the current Warp device instead of pymeshlab,
    where the mesh is a closed manifold (else pymeshlab makes them); pymeshlab finishes a warp
    decimation that stops more than ``TARGET_SLACK`` above the target. ``record``, where given,
    gets ``decimator``: the one that made the collapses (``"warp+pymeshlab"`` where both did), and
    for the warp decimator its ``rounds``.

    Returns
    -------
    V : (n, 3) float64 array
    F : (m, 3) int64 array
    """
    if decimator not in DECIMATOR_NAMES:
        raise InputError(f"unknown decimator {decimator!r}: use one of {', '.join(DECIMATOR_NAMES)}")
    record = {} if record is None else record
    if target_face_count >= len(F):
        return np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)
    V = np.asarray(V, dtype=np.float64)
    if prereduce:
        V, F = prereduced(V, F, target_face_count, factor=PREREDUCE_FACTOR if prereduce is True else prereduce)
    if decimator == "auto":
        import warp as wp

        decimator = decimator_for(decimator, wp.get_device(), len(F))
    record["decimator"] = "pymeshlab"
    if decimator == "warp" and is_closed_manifold(F, len(V)):
        V, F = _warp_collapse(V, F, target_face_count, shapely, record)
        if len(F) <= (1.0 + TARGET_SLACK) * target_face_count:
            return V, F
        record["decimator"] = "warp+pymeshlab"
    return _pymeshlab_collapse(V, F, target_face_count, shapely)


def _warp_collapse(V: np.ndarray, F: np.ndarray, target_face_count: int, shapely: bool,
                   record: dict) -> tuple[np.ndarray, np.ndarray]:
    """:func:`warpcage.warp_decimate.warp_decimate` on the current device (``shapely``: pymeshlab's
    higher quality threshold), its rounds into ``record``."""
    from .warp_decimate import SHAPELY_QUALITY, CollapseRecord, warp_decimate

    collapses = CollapseRecord()
    out = warp_decimate(V, F, target_face_count, record=collapses, quality=SHAPELY_QUALITY if shapely else None)
    record.update(decimator="warp", rounds=collapses.rounds)
    return out


def _pymeshlab_collapse(V: np.ndarray, F: np.ndarray, target_face_count: int,
                        shapely: bool) -> tuple[np.ndarray, np.ndarray]:
    """pymeshlab's quadric edge collapse of ``(V, F)`` to ``target_face_count`` faces, every guard on."""
    try:
        import pymeshlab
    except ImportError:
        raise InputError("decimation needs pymeshlab (pip install pymeshlab), or pass an initial cage") from None
    # pymeshlab has absolute tolerances inside: decimate a copy of unit size so that a model and
    # its scaled copy give the same cage up to that scale
    centre, scale = unit_frame(V)
    if not centre.any() and abs(scale - 1.0) <= 1e-12:  # already in the unit frame (the pipeline's): kept
        centre, scale = np.zeros(3), 1.0  # as it is, not rescaled by a rounding of 1
    with PYMESHLAB:  # not thread-safe (warpcage.locks)
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=(V - centre) / scale, face_matrix=np.asarray(F, dtype=np.int32)))
        ms.meshing_decimation_quadric_edge_collapse(
            targetfacenum=int(target_face_count),
            targetperc=0.0,
            qualitythr=0.6 if shapely else 0.3,
            preserveboundary=False,
            boundaryweight=1.0,
            preservenormal=True,
            preservetopology=True,
            optimalplacement=True,
            planarquadric=bool(shapely),
            planarweight=0.001,
            qualityweight=False,
            autoclean=True,
            selected=False,
        )
        out = ms.current_mesh()
        out_V, out_F = np.array(out.vertex_matrix(), dtype=np.float64), np.array(out.face_matrix(), dtype=np.int64)
        del out, ms
    return out_V * scale + centre, out_F


def prereduced(V: np.ndarray, F: np.ndarray, target_face_count: int, around_pinches: bool = True,
               record: dict | None = None, factor: float = PREREDUCE_FACTOR) -> tuple[np.ndarray, np.ndarray]:
    """``(V, F)`` reduced by fast-simplification to ``factor * target_face_count`` faces (for
    large targets fewer, down to twice the target, so that pymeshlab's part stays within about
    ``PREREDUCE_GUARDED`` faces). Where that breaks its topology (two sheets of a shell pinched
    together in a narrow gap), it is redone with the pinched places kept out of the collapse
    (:func:`_fast_collapse_around_pinches`, unless ``around_pinches`` is false); where that fails
    too, the faces are halved step by
    step instead, each step checked, and
    from the last closed manifold pymeshlab's guarded collapse goes on to that size (once, for the
    decimations that follow). ``(V, F)`` itself when it is not above ``PREREDUCE_ABOVE`` times the
    target or when fast-simplification is not installed. ``record``, where given, gets
    ``kept_faces``: the faces kept out of the collapse around its pinches (0 where none was).

    Deterministic: the same input gives the same output.
    """
    if record is not None:
        record["kept_faces"] = 0
    target = int(target_face_count)
    if len(F) <= PREREDUCE_ABOVE * target:
        return V, F
    try:
        import fast_simplification
    except ImportError:
        return V, F
    # its error thresholds are absolute: a copy of diagonal PREREDUCE_SIZE decimates the same at
    # every scale (at this size and aggressiveness the shells of the sweep stay closed manifolds)
    centre, scale = unit_frame(V, PREREDUCE_SIZE)
    unit_V, F32 = (V - centre) / scale, np.asarray(F, dtype=np.int32)
    first = int(min(factor * target, max(2 * target, PREREDUCE_GUARDED)))
    if 5 * first > 4 * len(F):  # too little left to gain over pymeshlab alone
        return V, F
    if around_pinches:
        out = _fast_collapse_around_pinches(fast_simplification, unit_V, F32, first)
        if out is not None and record is not None:
            record["kept_faces"] = out[2]
        out = None if out is None else out[:2]
    else:
        out = _fast_collapse(fast_simplification, unit_V, F32, first)
    if out is None:  # pinched, and again with the pinches kept out: halve step by step, keep the last good one
        reached, out = F32, None
        while len(reached) > 2 * first:
            step = _fast_collapse(fast_simplification, unit_V if out is None else out[0], reached, len(reached) // 2)
            if step is None:
                break
            out, reached = step, step[1].astype(np.int32)
        out = (unit_V, np.asarray(F, dtype=np.int64)) if out is None else out
        if len(out[1]) > 2 * first:  # stopped short: pymeshlab's guarded collapse the rest of the way, once,
            out = decimate(*out, first)  # so that decimations after this one (for shape) start from there too
    return out[0] * scale + centre, out[1]


def fast_collapse(V: np.ndarray, F: np.ndarray, goal: int) -> tuple[np.ndarray, np.ndarray] | None:
    """fast-simplification's collapse of the closed mesh ``(V, F)`` to about ``goal`` faces, redone
    around its pinches (:func:`_fast_collapse_around_pinches`), as a closed manifold ``(V, F)``; None
    where it is not one or fast-simplification is not installed. Its thresholds are absolute: give
    ``V`` in the frame it is meant for (``unit_frame(V, PREREDUCE_SIZE)``)."""
    try:
        import fast_simplification
    except ImportError:
        return None
    out = _fast_collapse_around_pinches(fast_simplification, np.asarray(V, dtype=np.float64),
                                        np.asarray(F, dtype=np.int32), int(goal))
    return None if out is None else out[:2]


def _fast_collapse_around_pinches(fast_simplification, V: np.ndarray, F: np.ndarray, goal: int):
    """fast-simplification of ``(V, F)`` to about ``goal`` faces as a closed manifold ``(V, F, kept)``
    (float64, int64, the number of faces kept out of the collapse), or None.

    Where the collapse pinches the mesh (two faces on the same three vertices, an edge in four
    faces: the few places where a narrow tunnel or gap closes, which pymeshlab's topology guard
    refuses), the input faces near the pinches are kept out of the collapse (a hole whose rim
    fast-simplification keeps in place, ``preserve_border``) and put back as they were; then the
    collapse runs again, up to ``FREEZE_ROUNDS`` times. The kept faces are few, and pymeshlab's
    decimation after this one removes them with its guard."""
    frozen = np.zeros(len(F), dtype=bool)
    for _ in range(FREEZE_ROUNDS + 1):
        out = _collapse_with_frozen(fast_simplification, V, F, frozen, goal)
        if out is None:
            return None
        out_V, out_F = out
        pinched = _pinched_vertices(out_F, len(out_V))
        if len(pinched) == 0:
            return out_V, out_F, int(frozen.sum())
        near = _near_points(V, out_V, out_F, pinched)
        more = near[F].any(axis=1)
        more = np.isin(F, np.unique(F[more])).any(axis=1) & ~frozen  # and the ring around them
        frozen |= more
        if not more.any() or frozen.sum() > FREEZE_GROWTH * goal:
            return None
    return None


def _collapse_with_frozen(fast_simplification, V: np.ndarray, F: np.ndarray, frozen: np.ndarray, goal: int):
    """fast-simplification of the faces of ``(V, F)`` that are not ``frozen``, their rim kept in
    place, and the frozen faces put back on the rim's vertices (found by their exact positions:
    fast-simplification never moves a vertex of a rim it keeps). ``(V, F)``, or None where a rim
    vertex is not found."""
    rest = F[~frozen]
    used, local = np.unique(rest, return_inverse=True)
    goal = max(int(goal) - int(frozen.sum()), 4)
    if goal >= len(rest):
        out_V, out_F = V[used], local.reshape(-1, 3).astype(np.int64)
    else:
        with FAST_SIMPLIFICATION:
            out_V, out_F = fast_simplification.simplify(V[used], local.reshape(-1, 3).astype(np.int32),
                                                        target_count=goal, agg=PREREDUCE_AGGRESSIVENESS,
                                                        preserve_border=bool(frozen.any()))
    out_V, out_F = np.asarray(out_V, dtype=np.float64), np.asarray(out_F, dtype=np.int64)
    if not frozen.any():
        return out_V, out_F
    corners = np.unique(F[frozen])
    rim = np.intersect1d(corners, used)
    inner = np.setdiff1d(corners, used)
    index = np.full(len(V), -1, dtype=np.int64)
    index[rim] = _rows_in(V[rim], out_V)
    if np.any(index[rim] < 0):
        return None
    index[inner] = len(out_V) + np.arange(len(inner))
    return np.concatenate([out_V, V[inner]]), np.concatenate([out_F, index[F[frozen]]])


def _rows_in(rows: np.ndarray, table: np.ndarray) -> np.ndarray:
    """For each of ``rows`` (k, 3), the index of the identical row of ``table`` (n, 3), or -1."""
    as_bytes = np.dtype((np.void, 3 * table.dtype.itemsize))
    keys = np.ascontiguousarray(table).view(as_bytes).reshape(-1)
    order = np.argsort(keys, kind="stable")
    wanted = np.ascontiguousarray(rows.astype(table.dtype)).view(as_bytes).reshape(-1)
    at = np.minimum(np.searchsorted(keys[order], wanted), len(keys) - 1)
    found = keys[order][at] == wanted
    return np.where(found, order[at], -1)


def _near_points(V: np.ndarray, out_V: np.ndarray, out_F: np.ndarray, pinched: np.ndarray) -> np.ndarray:
    """``(n,)`` bool: the vertices of ``V`` nearer to one of the ``pinched`` vertices of the
    collapsed mesh ``(out_V, out_F)`` than its median edge length."""
    edges = out_V[out_F] - out_V[out_F[:, [1, 2, 0]]]
    reach = float(np.sqrt(np.median((edges ** 2).sum(axis=2))))
    points = out_V[pinched]
    if len(points) <= 16:  # a few pinches: measured one by one, cheaper than the grid
        near = np.zeros(len(V), dtype=bool)
        for p in points:
            near |= ((V - p) ** 2).sum(axis=1) <= reach * reach
        return near
    # a grid of cells of width ``reach``: each vertex is measured against the pinched vertices in
    # the 27 cells around its own only (1500 pinched vertices of a 164k-vertex mesh: 0.4 s, not 6 s)
    width = max(reach, 1e-300)
    low = np.minimum(V.min(axis=0), points.min(axis=0))
    size = np.floor((np.maximum(V.max(axis=0), points.max(axis=0)) - low) / width).astype(np.int64) + 3

    def cells(P):
        c = np.floor((P - low) / width).astype(np.int64) + 1
        return (c[:, 0] * size[1] + c[:, 1]) * size[2] + c[:, 2]

    order = np.argsort(cells(points), kind="stable")
    sorted_cells, own = cells(points)[order], cells(V)
    near = np.zeros(len(V), dtype=bool)
    for i in (-1, 0, 1):
        for j in (-1, 0, 1):
            for k in (-1, 0, 1):
                cell = own + (i * size[1] + j) * size[2] + k
                first = np.searchsorted(sorted_cells, cell, side="left")
                count = np.searchsorted(sorted_cells, cell, side="right") - first
                vertex = np.repeat(np.arange(len(V)), count)
                point = order[np.repeat(first - np.cumsum(count) + count, count) + np.arange(count.sum())]
                near[vertex[((V[vertex] - points[point]) ** 2).sum(axis=1) <= reach * reach]] = True
    return near


def _pinched_vertices(F: np.ndarray, num_vertices: int) -> np.ndarray:
    """Vertices where ``F`` is not a closed manifold: of faces with a repeated corner, of edges not
    in exactly two faces once each way, and with more than one fan of faces around them."""
    bad = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    vertices = [F[bad].reshape(-1)]
    good = F[~bad]
    edges, counts = edge_counts(good)
    vertices.append(edges[counts != 2].reshape(-1))
    directed, directed_counts = edge_counts(good, directed=True)
    vertices.append(directed[directed_counts != 1].reshape(-1))
    if not any(len(v) for v in vertices) and is_closed_oriented(good):
        vertices.append(np.flatnonzero(vertex_fan_count(good, num_vertices) > 1))
    return np.unique(np.concatenate(vertices))


def _fast_collapse(fast_simplification, V: np.ndarray, F: np.ndarray, goal: int):
    """fast-simplification of ``(V, F)`` to ``goal`` faces as ``(V, F)`` (float64, int64), or None
    when the result is not a closed manifold."""
    with FAST_SIMPLIFICATION:
        out_V, out_F = fast_simplification.simplify(V, F, target_count=goal, agg=PREREDUCE_AGGRESSIVENESS)
    out_F = np.asarray(out_F, dtype=np.int64)
    if not is_closed_manifold(out_F, len(out_V)):
        return None
    return np.asarray(out_V, dtype=np.float64), out_F
