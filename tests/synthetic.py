"""Small synthetic meshes for unit tests: closed, outward-oriented, with known counts; and
``INPUTS``, the triangle sets that are not one closed, manifold part."""

from __future__ import annotations

import numpy as np


def box(lo=(0.0, 0.0, 0.0), hi=(1.0, 1.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box: 8 vertices, 12 outward triangles."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], dtype=float)
    V = lo + corners * (hi - lo)
    F = np.array([
        [0, 2, 1], [1, 2, 3],  # z = lo
        [4, 5, 6], [5, 7, 6],  # z = hi
        [0, 1, 4], [1, 5, 4],  # y = lo
        [2, 6, 3], [3, 6, 7],  # y = hi
        [0, 4, 2], [2, 4, 6],  # x = lo
        [1, 3, 5], [3, 7, 5],  # x = hi
    ])
    return V, F


def tetrahedron() -> tuple[np.ndarray, np.ndarray]:
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return V, F


def icosphere(subdivisions: int = 2, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Subdivided icosahedron: 10 * 4**s + 2 vertices, 20 * 4**s faces."""
    t = (1.0 + 5 ** 0.5) / 2.0
    V = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=float)
    F = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                  [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    V /= np.linalg.norm(V, axis=1)[:, None]
    for _ in range(subdivisions):
        edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        unique, inverse = np.unique(edges, axis=0, return_inverse=True)
        mid = V[unique].mean(axis=1)
        mid /= np.linalg.norm(mid, axis=1)[:, None]
        m = inverse.reshape(3, -1).T + len(V)
        V = np.concatenate([V, mid])
        a, b, c = F[:, 0], F[:, 1], F[:, 2]
        ab, bc, ca = m[:, 0], m[:, 1], m[:, 2]
        F = np.concatenate([np.stack([a, ab, ca], 1), np.stack([b, bc, ab], 1), np.stack([c, ca, bc], 1),
                            np.stack([ab, bc, ca], 1)])
    return V * radius, F


def torus(major: float = 1.0, minor: float = 0.35, n_major: int = 32,
          n_minor: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Torus around z: n_major * n_minor vertices, twice as many faces, genus 1."""
    u = np.linspace(0, 2 * np.pi, n_major, endpoint=False)
    v = np.linspace(0, 2 * np.pi, n_minor, endpoint=False)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    V = np.stack([(major + minor * np.cos(vv)) * np.cos(uu), (major + minor * np.cos(vv)) * np.sin(uu),
                  minor * np.sin(vv)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    a = i * n_minor + j
    b = ((i + 1) % n_major) * n_minor + j
    c = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor
    d = i * n_minor + (j + 1) % n_minor
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return V, F


def perturbed_sphere(seed: int, subdivisions: int = 3, amplitude: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """A star-shaped blob: an icosphere with a smooth random radial bump field."""
    V, F = icosphere(subdivisions)
    rng = np.random.default_rng(seed)
    directions = rng.normal(size=(6, 3))
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    bumps = np.exp(4.0 * (V @ directions.T - 1.0)) @ rng.uniform(-1, 1, size=6)
    return V * (1.0 + amplitude * bumps)[:, None], F


def open_sphere():
    V, F = icosphere(3)
    F = F[V[F].mean(axis=1)[:, 2] < 0.6]  # a cap cut off: one boundary loop
    used, F = np.unique(F, return_inverse=True)
    return V[used], F.reshape(-1, 3)


def overlapping_spheres():
    V, F = icosphere(2)
    return np.concatenate([V, V * 0.7 + [0.9, 0.2, 0.0]]), np.concatenate([F, F + len(V)])


def book():
    """Three square pages on one spine: a non-manifold edge, every page open."""
    V = np.array([[0.0, 0, 0], [0, 0, 1], [1, 0, 0], [1, 0, 1], [-0.5, 0.87, 0], [-0.5, 0.87, 1],
                  [-0.5, -0.87, 0], [-0.5, -0.87, 1]])
    F = np.array([[0, 2, 3], [0, 3, 1], [0, 4, 5], [0, 5, 1], [0, 6, 7], [0, 7, 1]])
    return V, F


def sheet(n=12):
    """A flat square sheet of 2 n^2 triangles, tilted out of every coordinate plane."""
    u, v = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1), indexing="ij")
    V = np.stack([u, v, 0 * u], -1).reshape(-1, 3) @ np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))[0]
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a, b, c, d = i * (n + 1) + j, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1, i * (n + 1) + j + 1
    return V, np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])


def single_triangle():
    return np.array([[0.0, 0, 0], [1, 0.5, 0.2], [0.3, 1, 0.7]]), np.array([[0, 1, 2]])


def hollow_sphere():
    """A closed shell with a cavity: the outer sphere outward, the inner one facing in."""
    V, F = icosphere(2)
    return np.concatenate([V, 0.6 * V]), np.concatenate([F, F[:, ::-1] + len(V)])


# every kind of triangle set the paper's start cannot take: open, multi-part and overlapping,
# non-manifold, flat, hollow
INPUTS = {"open": open_sphere, "overlapping": overlapping_spheres, "non-manifold": book, "flat": sheet,
          "single-triangle": single_triangle, "hollow": hollow_sphere}


def symmetric_blob(seed: int = 0, subdivisions: int = 3, amplitude: float = 0.2,
                   centre=(0.3, -0.2, 0.1)) -> tuple[np.ndarray, np.ndarray]:
    """A blob exactly symmetric about the plane x = ``centre[0]``: an icosphere (whose vertices and
    faces the reflection x -> -x maps onto each other) with a random radial bump field of ``|x|, y, z``."""
    V, F = icosphere(subdivisions)
    rng = np.random.default_rng(seed)
    directions = rng.normal(size=(6, 3))
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    folded = V * np.array([0.0, 1.0, 1.0]) + np.abs(V) * np.array([1.0, 0.0, 0.0])
    bumps = np.exp(4.0 * (folded @ directions.T - 1.0)) @ rng.uniform(-1, 1, size=6)
    return V * (1.0 + amplitude * bumps)[:, None] + np.asarray(centre, dtype=float), F
