"""Mean value and Green coordinates (kernels/coordinates.py): the properties that define them,
independent references, and accuracy close to the cage."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import warpcage

# kernel- and query-level tests: once per Warp device (tests/conftest.py)
pytestmark = pytest.mark.every_device

METHODS = ("mvc", "green")


@pytest.fixture(scope="module")
def sphere():
    """An icosphere cage (42 vertices, 80 faces) of radius 1."""
    s = trimesh.creation.icosphere(subdivisions=1)
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


@pytest.fixture(scope="module")
def step_cage():
    """A non-convex cage: an L-shaped prism, whose inner faces' planes cut through its inside."""
    cells = {(0, 0, 0), (1, 0, 0), (0, 1, 0)}  # unit cubes
    quads = []
    for cell in cells:
        for axis in range(3):
            for side in (0, 1):
                neighbour = list(cell)
                neighbour[axis] += 1 if side else -1
                if tuple(neighbour) in cells:
                    continue
                u, v = [k for k in range(3) if k != axis]
                corners = []
                for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                    p = np.array(cell, dtype=np.float64)
                    p[axis] += side
                    p[u] += du
                    p[v] += dv
                    corners.append(p)
                # counter-clockwise seen from outside
                quads.append(corners if (side == 1) == ((v - u) % 3 == 1) else corners[::-1])
    points = np.array(quads).reshape(-1, 3)
    V, index = np.unique(points, axis=0, return_inverse=True)
    Q = index.reshape(-1, 4)
    F = np.concatenate([Q[:, [0, 1, 2]], Q[:, [0, 2, 3]]])
    assert warpcage.mesh.signed_volume(V, F) > 0
    return V, F


def inside_points(count: int, radius: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(count, 3))
    return P / np.linalg.norm(P, axis=1)[:, None] * rng.uniform(0.0, radius, size=(count, 1)) ** (1 / 3)


def coordinates(points, V, F, method, device, precision="float64"):
    binding = warpcage.bind(points, V, F, method=method, device=device, outside="allow", precision=precision)
    psi = binding.face_weights.numpy() if binding.face_weights is not None else None
    return binding, binding.weights.numpy(), psi


def mvc_reference(x: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Mean value coordinates by Ju et al.'s construction: per face, the mean vector of the face
    projected on the unit sphere, written in the basis of the corner directions (a 3x3 solve)."""
    D = V - x
    d = np.linalg.norm(D, axis=1)
    U = D / d[:, None]
    w = np.zeros(len(V))
    for face in F:
        u = U[face]
        m = np.zeros(3)
        for k in range(3):
            a, b = u[(k + 1) % 3], u[(k + 2) % 3]
            n = np.cross(a, b)
            m += 0.5 * np.arctan2(np.linalg.norm(n), a @ b) * n / np.linalg.norm(n)
        w[face] += np.linalg.solve(u.T, m) / d[face]
    return w / w.sum()


def _quadrature(levels: int = 4):
    """Barycentric nodes and weights of a degree-5 rule on each of 4**levels sub-triangles."""
    a1, b1, w1 = 0.059715871789770, 0.470142064105115, 0.132394152788506
    a2, b2, w2 = 0.797426985353087, 0.101286507323456, 0.125939180544827
    rule = np.array([[1 / 3, 1 / 3, 1 / 3], [a1, b1, b1], [b1, a1, b1], [b1, b1, a1],
                     [a2, b2, b2], [b2, a2, b2], [b2, b2, a2]])
    weights = np.array([0.225, w1, w1, w1, w2, w2, w2])
    n = 2 ** levels
    corners = []
    for i in range(n):
        for j in range(n - i):
            p = np.array([[i, j], [i + 1, j], [i, j + 1]]) / n
            corners.append(p)
            if i + j < n - 1:
                corners.append(np.array([[i + 1, j], [i + 1, j + 1], [i, j + 1]]) / n)
    corners = np.array(corners)  # (T, 3, 2): (s, t) of each sub-triangle's corners
    st = np.einsum("qk,tkd->tqd", rule, corners).reshape(-1, 2)
    bary = np.column_stack([1 - st.sum(1), st])
    return bary, np.tile(weights, len(corners)) / len(corners)


def green_reference(x: np.ndarray, V: np.ndarray, F: np.ndarray):
    """Green coordinates by quadrature of their defining integrals: φ_i = ∫ Γ_i ∂G/∂n and
    ψ_j = -∫ G over each face, G(ξ, x) = -1 / (4π |ξ - x|)."""
    bary, weights = _quadrature()
    phi, psi = np.zeros(len(V)), np.zeros(len(F))
    for j, face in enumerate(F):
        a, b, c = V[face]
        cross = np.cross(b - a, c - a)
        area, n = 0.5 * np.linalg.norm(cross), cross / np.linalg.norm(cross)
        xi = bary @ V[face]
        r = np.linalg.norm(xi - x, axis=1)
        psi[j] = area * np.sum(weights / r) / (4 * np.pi)
        dG = ((xi - x) @ n) / r**3 / (4 * np.pi)
        phi[face] += area * (weights * dG) @ bary
    return phi, psi


@pytest.mark.parametrize("method", METHODS)
def test_partition_of_unity_and_reproduction(sphere, step_cage, method, device):
    for V, F, points in ((*sphere, inside_points(300, 0.85)),
                         (*step_cage, np.random.default_rng(1).uniform(0.05, 0.95, size=(300, 3)))):
        points = points[warpcage.verify.exact_winding(points, V, F) > 0.5]
        binding, phi, psi = coordinates(points, V, F, method, device)
        assert len(binding.outside) == 0 and binding.on_cage == 0
        assert np.abs(phi.sum(1) - 1).max() < 1e-12
        moved = phi @ V
        if method == "green":  # x = Σ φ_i v_i + Σ ψ_j n_j, with ψ > 0
            moved += psi @ warpcage.geometry.face_normals(V, F)[0]
            assert psi.min() > 0
        np.testing.assert_allclose(moved, points, atol=1e-12)


def test_mvc_matches_the_reference_and_is_positive_in_a_convex_cage(sphere, device):
    V, F = sphere
    points = inside_points(20, 0.9, seed=2)
    _, W, _ = coordinates(points, V, F, "mvc", device)
    reference = np.array([mvc_reference(x, V, F) for x in points])
    np.testing.assert_allclose(W, reference, rtol=0, atol=1e-13)
    assert W.min() > 0


def test_green_matches_quadrature(sphere, device):
    V, F = sphere
    points = np.array([[0.1, -0.2, 0.15], [-0.3, 0.25, 0.3]])
    _, phi, psi = coordinates(points, V, F, "green", device)
    for k, x in enumerate(points):
        ref_phi, ref_psi = green_reference(x, V, F)
        np.testing.assert_allclose(phi[k], ref_phi, rtol=0, atol=1e-8)
        np.testing.assert_allclose(psi[k], ref_psi, rtol=0, atol=1e-8)


def near_cage_points(V, F, heights):
    """Points at each height inside the cage from a point of face 0, of its edge 0 and its vertex 0."""
    a, b, c = V[F[0]]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n)
    bases = (0.2 * a + 0.5 * b + 0.3 * c, 0.4 * a + 0.6 * b, a)
    inwards = (-n, -bases[1] / np.linalg.norm(bases[1]), -a / np.linalg.norm(a))
    return np.array([base + h * inward for base, inward in zip(bases, inwards) for h in heights])


@pytest.mark.parametrize("method", METHODS)
def test_points_near_faces_edges_and_vertices(sphere, method, device):
    V, F = sphere
    heights = [1e-3, 1e-5, 1e-7, 1e-8, 1e-9, 1e-10]
    points = near_cage_points(V, F, heights)
    binding, phi, psi = coordinates(points, V, F, method, device)
    assert np.isfinite(phi).all() and (psi is None or np.isfinite(psi).all())
    moved = warpcage.deform(binding, V)
    errors = np.abs(moved - points).max(1).reshape(3, -1)  # face, edge, vertex x heights
    # the cage's diagonal is 3.3; the CPU stays under 1e-9, CUDA's float64 math gives up to 4.4e-9 for
    # Green coordinates at 1e-10 from the cage
    assert errors.max() < 1e-8, errors


@pytest.mark.parametrize("method", METHODS)
def test_points_on_the_cage_interpolate_linearly(sphere, method, device):
    V, F = sphere
    a, b, c = F[0]
    bary = np.array([[0.2, 0.5, 0.3], [0.4, 0.6, 0.0], [1.0, 0.0, 0.0]])
    points = bary @ V[F[0]]
    binding, phi, _ = coordinates(points, V, F, method, device)
    assert binding.on_cage == 3
    assert np.abs(phi.sum(1) - 1).max() < 1e-12
    if method == "mvc":
        expected = np.zeros((3, len(V)))
        expected[:, [a, b, c]] = bary
        np.testing.assert_allclose(phi, expected, atol=1e-15)
    np.testing.assert_allclose(warpcage.deform(binding, V), points, atol=1e-13)
    # continuity: a point just inside gets nearly the same position under a deformation
    new_V = V + 0.1 * np.sin(3 * V)
    just_inside = points * (1 - 1e-8)
    near = warpcage.deform(warpcage.bind(just_inside, V, F, method=method, device=device, precision="float64"), new_V)
    np.testing.assert_allclose(warpcage.deform(binding, new_V), near, atol=1e-6)


@pytest.mark.parametrize("method", METHODS)
def test_points_in_the_plane_of_an_inner_face(step_cage, method, device):
    """The L-shaped cage's inner faces lie in the planes x = 1 and y = 1, which cross its inside:
    faces seen edge-on from there are skipped, and the coordinates stay accurate."""
    V, F = step_cage
    rng = np.random.default_rng(3)
    points = []
    for h in (0.0, 1e-12, 1e-9, 1e-7, 1e-5):
        points += [[0.5, 1.0 + h, z] for z in rng.uniform(0.1, 0.9, 3)]
        points += [[1.0 - h, 0.5, z] for z in rng.uniform(0.1, 0.9, 3)]
    points = np.array(points)
    binding, phi, _ = coordinates(points, V, F, method, device)
    assert len(binding.outside) == 0 and binding.on_cage == 0
    assert np.abs(phi.sum(1) - 1).max() < 1e-9
    np.testing.assert_allclose(warpcage.deform(binding, V), points, atol=1e-9)
    if method == "mvc":
        reference = np.array([mvc_reference(x, V, F) for x in points[-6:]])  # h = 1e-5: well conditioned
        np.testing.assert_allclose(phi[-6:], reference, atol=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_status_inside_on_outside(sphere, method, device):
    V, F = sphere
    points = np.array([[0.0, 0.0, 0.0], V[0], [0.0, 0.0, 2.0], [1.5, 0.2, 0.0]])
    binding, _, _ = coordinates(points, V, F, method, device)
    assert binding.on_cage == 1
    assert binding.outside.tolist() == [2, 3]


# float32 binding, points outside the cage, threads
# --------------------------------------------------------------------------------------------


def test_float32_mvc_matches_the_reference(sphere, step_cage, device):
    """The vectorized float32 kernel against the numpy float64 reference, inside and near the cage
    (where it falls back to float64), in a convex and a non-convex cage."""
    V, F = sphere
    cases = [(V, F, np.concatenate([inside_points(40, 0.9, seed=4), near_cage_points(V, F, [1e-2, 1e-4, 1e-7])]))]
    rng = np.random.default_rng(5)
    L, G = step_cage
    cases.append((L, G, np.concatenate([rng.uniform(0.05, 0.95, size=(40, 3)), [[0.5, 1.0 + 1e-6, 0.5]]])))
    for V, F, points in cases:
        points = points[warpcage.verify.exact_winding(points, V, F) > 0.5]
        binding, W, _ = coordinates(points, V, F, "mvc", device, precision="float32")
        assert W.dtype == np.float32 and len(binding.outside) == 0
        reference = np.array([mvc_reference(x, V, F) for x in points])
        np.testing.assert_allclose(W, reference, rtol=0, atol=2e-6)
        np.testing.assert_allclose(warpcage.deform(binding, V), points, rtol=0, atol=1e-6)


@pytest.mark.parametrize("method", METHODS)
def test_float32_deforms_as_float64(sphere, method, device):
    V, F = sphere
    points = np.concatenate([inside_points(200, 0.95, seed=6), near_cage_points(V, F, [1e-3, 1e-6, 1e-9])])
    new_V = V @ np.array([[1.2, 0.3, 0.0], [0.0, 0.9, 0.2], [0.1, 0.0, 1.1]]).T + 0.2 * np.sin(3 * V)
    b32, _, _ = coordinates(points, V, F, method, device, precision="float32")
    b64, _, _ = coordinates(points, V, F, method, device, precision="float64")
    assert b32.nbytes < b64.nbytes
    assert np.abs(warpcage.deform(b32, new_V) - warpcage.deform(b64, new_V)).max() < 1e-6  # diagonal 3.3


def outside_points(V, F, count=60, seed=7):
    """Points outside the cage: beyond its faces (0.01 to 1 times the radius), near it and far."""
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(count, 3))
    P = P / np.linalg.norm(P, axis=1)[:, None] * rng.uniform(1.05, 2.0, size=(count, 1))
    return P[warpcage.verify.exact_winding(P, V, F) < 0.5]


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_mvc_outside_reproduces_affine_maps(sphere, precision, device):
    V, F = sphere
    points = outside_points(V, F)
    binding, _, _ = coordinates(points, V, F, "mvc", device, precision=precision)
    assert len(binding.outside) == len(points)
    A, t = np.array([[1.3, 0.4, 0.0], [-0.2, 0.7, 0.5], [0.1, 0.0, 1.6]]), np.array([1.0, 2.0, 3.0])
    tolerance = 1e-9 if precision == "float64" else 2e-5
    np.testing.assert_allclose(warpcage.deform(binding, V @ A.T + t), points @ A.T + t, rtol=0, atol=tolerance)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_green_outside_reproduces_similarities(sphere, step_cage, precision, device):
    """The exterior extension: outside the cage, Green coordinates still reproduce the rest pose
    and every similarity of the cage (inside they do by construction)."""
    R, t = 1.7 * rotation([1, 2, 3], 0.8), np.array([0.3, -2.0, 5.0])
    rng = np.random.default_rng(8)
    L, G = step_cage
    beyond = rng.uniform(-1.0, 3.0, size=(200, 3))
    for V, F, points in ((*sphere, outside_points(*sphere)),
                         (L, G, beyond[warpcage.verify.exact_winding(beyond, L, G) < 0.5])):
        binding, _, _ = coordinates(points, V, F, "green", device, precision=precision)
        assert len(binding.outside) == len(points)
        tolerance = 1e-9 if precision == "float64" else 1e-5
        np.testing.assert_allclose(warpcage.deform(binding, V), points, rtol=0, atol=tolerance)
        np.testing.assert_allclose(warpcage.deform(binding, V @ R.T + t), points @ R.T + t, rtol=0,
                                   atol=10 * tolerance)


def test_green_exterior_is_continuous_across_a_face(sphere, device):
    """The extension continues the inside coordinates across the face the point leaves by: just
    inside and just outside the middle of a face, a non-affine deformation moves the points alike."""
    V, F = sphere
    a, b, c = V[F[0]]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n)
    centre = (a + b + c) / 3
    points = np.array([centre - 1e-6 * n, centre + 1e-6 * n])
    binding, _, _ = coordinates(points, V, F, "green", device)
    assert binding.outside.tolist() == [1]
    moved = warpcage.deform(binding, V + 0.2 * np.sin(3 * V))
    assert np.abs(moved[0] - moved[1]).max() < 1e-4
    free = warpcage.bind(points, V, F, method="green", device=device, outside="allow", precision="float64")
    assert np.abs(free.weights.numpy()[1].sum()) > 0.9  # the extension is what makes Σφ 1 outside


def rotation(axis, angle):
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


@pytest.mark.parametrize("method,precision", [("mvc", "float32"), ("mvc", "float64"), ("green", "float32")])
def test_threads_give_the_single_thread_result_bit_for_bit(sphere, method, precision, device, monkeypatch):
    if not device.startswith("cpu"):
        pytest.skip("threads split CPU launches only")
    V, F = sphere
    points = np.concatenate([inside_points(500, 0.95, seed=9), near_cage_points(V, F, [1e-4, 1e-8])])
    results = []
    for threads in ("1", "2", "3"):
        monkeypatch.setenv("WARPCAGE_CPU_THREADS", threads)
        binding = warpcage.bind(points, V, F, method=method, device=device, precision=precision, chunk_size=200,
                                outside="allow")
        results.append([binding.weights.numpy()] + ([binding.face_weights.numpy()] if method == "green" else []))
    for other in results[1:]:
        for x, y in zip(results[0], other):
            np.testing.assert_array_equal(x, y)
