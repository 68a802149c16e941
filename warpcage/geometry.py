"""Triangle primitives on the host, vectorised with numpy: face cross products, normals and areas,
the smallest angle of a triangle, the distance from a point to a triangle, the bounding-box
diagonal, the signed volume, and the unit scaling that tools with absolute tolerances (pymeshlab,
fast-simplification) are given a mesh in.

Every host module takes these from here. Their device counterparts are ``@wp.func``s in the
kernels: the sliver test :func:`warpcage.kernels.quality.is_sliver` says of a triangle what
``smallest_angles(...) < MIN_ANGLE_DEGREES`` says here (``tests/test_quality.py`` checks both
at the threshold). This module imports no other module of the package.
"""

from __future__ import annotations

import numpy as np


def face_cross(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Cross products ``(b - a) x (c - a)`` of the faces: normals of length twice the face area.

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array

    Returns
    -------
    (m, 3) float array
    """
    return np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])


def face_normals(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals and areas of the faces (a degenerate face gets a zero normal).

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array

    Returns
    -------
    normals : (m, 3) float array
    areas : (m,) float array
    """
    cross = face_cross(V, F)
    double_area = np.linalg.norm(cross, axis=1)
    return cross / np.maximum(double_area, 1e-300)[:, None], 0.5 * double_area


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals ``(n, 3)`` of ``(V, F)``: the sum of the cross products of
    the faces around each vertex, normalized (zero for a vertex in no face or on a flat fold).

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array
    """
    normal = np.zeros((len(V), 3))
    np.add.at(normal, np.asarray(F).reshape(-1), np.repeat(face_cross(V, F), 3, axis=0))
    return normal / np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]


def unit_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Unit normals ``(m, 3)`` of the faces ``F`` (m, 3): the first half of :func:`face_normals`."""
    return face_normals(V, F)[0]


def face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Areas ``(m,)`` of the faces ``F`` (m, 3) of ``V`` (n, 3)."""
    return 0.5 * np.linalg.norm(face_cross(V, F), axis=1)


def total_area(V: np.ndarray, F: np.ndarray) -> float:
    """Summed area of the faces ``F`` (m, 3) of ``V`` (n, 3)."""
    return float(face_areas(V, F).sum())


def smallest_angles(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Smallest angle of each face, in degrees.

    The smallest angle lies between the two longest edges; its sine is twice the area over their
    product (the same rule as :func:`warpcage.kernels.quality.is_sliver` on the device). A
    degenerate face has angle 0.

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array

    Returns
    -------
    (m,) float array, in [0, 90]
    """
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    lengths = np.sort(np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                                np.linalg.norm(a - c, axis=1)], axis=1), axis=1)
    twice_area = np.linalg.norm(face_cross(V, F), axis=1)
    sine = np.clip(twice_area / np.maximum(lengths[:, 1] * lengths[:, 2], 1e-300), 0.0, 1.0)
    return np.degrees(np.arcsin(sine))


def point_triangle_distances(P: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Distance from each point ``P[i]`` to the triangle ``A[i] B[i] C[i]`` (all ``(k, 3)``): to its
    closest point, found by the triangle's Voronoi regions (Ericson, *Real-Time Collision
    Detection*, 5.1.5)."""
    ab, ac, ap, bp, cp = B - A, C - A, P - A, P - B, P - C
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        total = va + vb + vc
        closest = A + ab * (vb / total)[:, None] + ac * (vc / total)[:, None]  # inside the face
        on_bc = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        closest[on_bc] = (B + (C - B) * t[:, None])[on_bc]
        on_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        closest[on_ac] = (A + ac * (d2 / (d2 - d6))[:, None])[on_ac]
        at_c = (d6 >= 0) & (d5 <= d6)
        closest[at_c] = C[at_c]
        on_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        closest[on_ab] = (A + ab * (d1 / (d1 - d3))[:, None])[on_ab]
        at_b = (d3 >= 0) & (d4 <= d3)
        closest[at_b] = B[at_b]
        at_a = (d1 <= 0) & (d2 <= 0)
        closest[at_a] = A[at_a]
    return np.linalg.norm(P - closest, axis=1)


def bbox_diagonal(V: np.ndarray) -> float:
    """Length of the axis-aligned bounding-box diagonal of ``V`` (n, 3)."""
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


def signed_volume(V: np.ndarray, F: np.ndarray) -> float:
    """Signed volume enclosed by a closed, consistently oriented mesh ``(V, F)`` (positive: outward)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def unit_frame(V: np.ndarray, size: float = 1.0) -> tuple[np.ndarray, float]:
    """The frame in which ``V`` (n, 3) has its bounding box's low corner at the origin and a
    bounding-box diagonal of ``size``: ``(V - centre) / scale`` goes in, ``W * scale + centre``
    comes back.

    Tools with absolute tolerances (pymeshlab's decimation and remeshing, fast-simplification)
    work on such a copy, so that a model and its scaled copy give the same result up to that scale.

    Returns
    -------
    centre : (3,) float array
    scale : float
    """
    low = V.min(axis=0)
    return low, float(np.linalg.norm(V.max(axis=0) - low)) / size  # bbox_diagonal(V), with one pass fewer
