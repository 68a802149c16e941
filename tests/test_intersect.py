"""Intersection predicates and BVH queries against brute-force references.

The float64 numpy reference tests every segment against every triangle with the same closed
semantics (touching counts); adversarial cases (through an edge, through a vertex, touching,
coplanar, nearly parallel) are decided exactly with rational arithmetic.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import warp as wp

from warpcage.device import device_mesh
from warpcage.kernels.intersect import segment_hits_triangle, triangles_intersect
from warpcage.queries import faces_hitting, segments_hitting, self_hits

from synthetic import box, icosphere

# kernel- and query-level tests: once per Warp device (tests/conftest.py)
pytestmark = pytest.mark.every_device


@wp.kernel
def _segment_triangle_kernel(
    seg: wp.array(dtype=wp.vec3d), tri: wp.array(dtype=wp.vec3d), out: wp.array(dtype=wp.int32)
):
    i = wp.tid()
    out[i] = wp.where(
        segment_hits_triangle(seg[2 * i], seg[2 * i + 1], tri[3 * i], tri[3 * i + 1], tri[3 * i + 2]), 1, 0
    )


@wp.kernel
def _triangle_triangle_kernel(a: wp.array(dtype=wp.vec3d), b: wp.array(dtype=wp.vec3d), out: wp.array(dtype=wp.int32)):
    i = wp.tid()
    ids_a = wp.vec3i(0, 1, 2)
    ids_b = wp.vec3i(3, 4, 5)
    hit = triangles_intersect(
        a[3 * i], a[3 * i + 1], a[3 * i + 2], ids_a, b[3 * i], b[3 * i + 1], b[3 * i + 2], ids_b, 0
    )
    out[i] = wp.where(hit, 1, 0)


def kernel_segment_hits(segments: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    out = wp.empty(len(segments), dtype=wp.int32)
    wp.launch(_segment_triangle_kernel, dim=len(segments), inputs=[wp.array(segments.reshape(-1, 3), dtype=wp.vec3d),
              wp.array(triangles.reshape(-1, 3), dtype=wp.vec3d)], outputs=[out])
    return out.numpy().astype(bool)


def kernel_triangle_hits(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = wp.empty(len(a), dtype=wp.int32)
    wp.launch(_triangle_triangle_kernel, dim=len(a), inputs=[wp.array(a.reshape(-1, 3), dtype=wp.vec3d),
              wp.array(b.reshape(-1, 3), dtype=wp.vec3d)], outputs=[out])
    return out.numpy().astype(bool)


# -- references ---------------------------------------------------------------------------------


def numpy_segment_hits(segments: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Segments (k, 2, 3) against triangles (k, 3, 3), float64, general position only."""
    p, q = segments[:, 0], segments[:, 1]
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]

    def orient(w, x, y, z):
        return np.einsum("ij,ij->i", w - z, np.cross(x - z, y - z))

    s1, s2 = orient(p, a, b, c), orient(q, a, b, c)
    t1, t2, t3 = orient(p, q, a, b), orient(p, q, b, c), orient(p, q, c, a)
    straddles = s1 * s2 <= 0
    inside = ((t1 >= 0) & (t2 >= 0) & (t3 >= 0)) | ((t1 <= 0) & (t2 <= 0) & (t3 <= 0))
    return straddles & inside


def exact_segment_hits(p, q, a, b, c) -> bool:
    """Exact closed segment-triangle test in rationals, coplanar cases included."""
    p, q, a, b, c = ([Fraction(float(x)) for x in v] for v in (p, q, a, b, c))

    def sub(u, v):
        return [u[i] - v[i] for i in range(3)]

    def orient(w, x, y, z):
        u, v, t = sub(w, z), sub(x, z), sub(y, z)
        return (u[0] * (v[1] * t[2] - v[2] * t[1]) - u[1] * (v[0] * t[2] - v[2] * t[0])
                + u[2] * (v[0] * t[1] - v[1] * t[0]))

    s1, s2 = orient(p, a, b, c), orient(q, a, b, c)
    if s1 * s2 > 0:
        return False
    if s1 == 0 and s2 == 0:
        # coplanar: sample-free exact test in the plane, via 2D orientation on the best axis
        n = [abs(x) for x in _cross(sub(b, a), sub(c, a))]
        drop = n.index(max(n))
        keep = [i for i in range(3) if i != drop]
        P, Q, A, B, C = ([v[i] for i in keep] for v in (p, q, a, b, c))
        return _coplanar_2d(P, Q, A, B, C)
    t = [orient(p, q, a, b), orient(p, q, b, c), orient(p, q, c, a)]
    return all(x >= 0 for x in t) or all(x <= 0 for x in t)


def _cross(u, v):
    return [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]


def _o2(a, b, c):
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _on_segment(a, b, p):
    return min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])


def _segments_meet(p, q, a, b):
    d1, d2, d3, d4 = _o2(a, b, p), _o2(a, b, q), _o2(p, q, a), _o2(p, q, b)
    if ((d1 > 0 and d2 < 0) or (d1 < 0 and d2 > 0)) and ((d3 > 0 and d4 < 0) or (d3 < 0 and d4 > 0)):
        return True
    return (d1 == 0 and _on_segment(a, b, p)) or (d2 == 0 and _on_segment(a, b, q)) or \
        (d3 == 0 and _on_segment(p, q, a)) or (d4 == 0 and _on_segment(p, q, b))


def _coplanar_2d(P, Q, A, B, C):
    def inside(x):
        s = [_o2(A, B, x), _o2(B, C, x), _o2(C, A, x)]
        return all(v >= 0 for v in s) or all(v <= 0 for v in s)

    return (inside(P) or inside(Q)
            or _segments_meet(P, Q, A, B) or _segments_meet(P, Q, B, C) or _segments_meet(P, Q, C, A))


# -- tests --------------------------------------------------------------------------------------


def test_random_segments_match_numpy_reference():
    rng = np.random.default_rng(7)
    segments = rng.normal(size=(20000, 2, 3))
    triangles = rng.normal(size=(20000, 3, 3))
    np.testing.assert_array_equal(kernel_segment_hits(segments, triangles), numpy_segment_hits(segments, triangles))
    assert 500 < numpy_segment_hits(segments, triangles).sum() < 19500  # both outcomes are exercised


UNIT = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
ADVERSARIAL = {
    "through the interior": ([0.2, 0.2, -1], [0.2, 0.2, 1], True),
    "misses beside": ([1.2, 1.2, -1], [1.2, 1.2, 1], False),
    "through an edge": ([0.5, 0.0, -1], [0.5, 0.0, 1], True),
    "through a vertex": ([0.0, 0.0, -1], [0.0, 0.0, 1], True),
    "ends on the face": ([0.2, 0.2, 0], [0.2, 0.2, 1], True),
    "ends just above": ([0.2, 0.2, 1e-8], [0.2, 0.2, 1], False),
    "stops short": ([0.2, 0.2, -1], [0.2, 0.2, -1e-9], False),
    "coplanar crossing": ([-1, 0.25, 0], [2, 0.25, 0], True),
    "coplanar inside": ([0.1, 0.1, 0], [0.2, 0.2, 0], True),
    "coplanar outside": ([1, 1, 0], [2, 2, 0], False),
    "coplanar touching a vertex": ([1, 0, 0], [2, 0, 0], True),
    "nearly parallel above": ([-1, 0.3, 1e-9], [2, 0.3, 2e-9], False),
    "nearly parallel through": ([-1, 0.3, -1e-9], [2, 0.3, 1e-9], True),
}


@pytest.mark.parametrize("name", list(ADVERSARIAL))
def test_adversarial_segments(name):
    p, q, expected = ADVERSARIAL[name]
    segment = np.array([[p, q]], dtype=float)
    assert exact_segment_hits(p, q, *UNIT) == expected  # the reference agrees with the intent
    assert kernel_segment_hits(segment, UNIT[None]).item() == expected


def test_ends_within_tolerance_of_the_plane_touch():
    """An end closer to the plane than 1e-10 of the triangle's size counts as on it (touching):
    conservative, and independent of rounding."""
    inside = np.array([[[0.2, 0.2, 1e-13], [0.2, 0.2, 1.0]]])
    beside = np.array([[[1.2, 1.2, 1e-13], [1.2, 1.2, 1.0]]])
    assert kernel_segment_hits(inside, UNIT[None]).item()
    assert not kernel_segment_hits(beside, UNIT[None]).item()


def test_vertex_order_does_not_change_answers():
    """Near-coplanar neighbours (a fan on a plane, slightly perturbed): every rotation and
    reflection of the triangles' vertex order gives the same answers."""
    rng = np.random.default_rng(3)
    angles = np.sort(rng.uniform(0, 2 * np.pi, size=(4000, 3)), axis=1)
    centre = np.zeros(3)
    ring = np.stack([np.cos(angles), np.sin(angles), rng.normal(scale=1e-13, size=angles.shape)], axis=-1)
    a = np.stack([np.repeat(centre[None], len(ring), 0), ring[:, 0], ring[:, 1]], 1)  # two fan triangles
    b = np.stack([np.repeat(centre[None], len(ring), 0), ring[:, 1] * 1.0, ring[:, 2]], 1)
    b[:, 0] = rng.normal(scale=1e-13, size=(len(ring), 3))  # not sharing the vertex exactly
    answers = {tuple(kernel_triangle_hits(a[:, list(order)], b).tolist())
               for order in ((0, 1, 2), (1, 2, 0), (2, 0, 1), (0, 2, 1))}
    assert len(answers) == 1


def test_random_triangle_pairs_match_reference():
    rng = np.random.default_rng(11)
    a = rng.normal(size=(5000, 3, 3))
    b = rng.normal(size=(5000, 3, 3)) * 0.8 + 0.3
    edges = [(0, 1), (1, 2), (2, 0)]
    expected = np.zeros(len(a), dtype=bool)
    for i, j in edges:
        expected |= numpy_segment_hits(np.stack([a[:, i], a[:, j]], 1), b)
        expected |= numpy_segment_hits(np.stack([b[:, i], b[:, j]], 1), a)
    np.testing.assert_array_equal(kernel_triangle_hits(a, b), expected)
    assert 100 < expected.sum() < 4900


def test_faces_hitting_finds_every_crossing_face():
    """A small box straddling the unit sphere's surface: the BVH query finds exactly the faces
    that the brute-force double loop finds."""
    V, F = icosphere(2)
    model = device_mesh(V, F)
    cage_V, cage_F = box((0.7, -0.2, -0.2), (1.3, 0.2, 0.2))
    hits = faces_hitting(model, cage_V, cage_F, np.arange(len(cage_F)))
    expected = np.zeros(len(cage_F), dtype=bool)
    for f, t in enumerate(cage_F):
        a = np.repeat(cage_V[t][None], len(F), axis=0)
        b = V[F]
        e = np.zeros(len(F), dtype=bool)
        for i, j in [(0, 1), (1, 2), (2, 0)]:
            e |= numpy_segment_hits(np.stack([a[:, i], a[:, j]], 1), b)
            e |= numpy_segment_hits(np.stack([b[:, i], b[:, j]], 1), a)
        expected[f] = e.any()
    np.testing.assert_array_equal(hits >= 0, expected)
    assert expected.any() and not expected.all()


def test_segments_hitting():
    V, F = icosphere(2)
    model = device_mesh(V, F)
    points = np.array([[0, 0, 0], [2, 0, 0], [0, 0.5, 0], [3, 3, 0], [0, 3, 0]], dtype=float)
    segments = np.array([[0, 1], [1, 2], [3, 4], [3, 1]])
    hit = segments_hitting(model, points, segments) >= 0
    # centre to outside: crosses; outside to inside: crosses; two chords far from the sphere: miss
    np.testing.assert_array_equal(hit, [True, True, False, False])


def test_self_hits_ignore_neighbours_and_find_crossings():
    V, F = icosphere(2)
    assert not np.any(self_hits(V, F, np.arange(len(F))) >= 0)
    bent = V.copy()
    bent[0] = -bent[0] * 1.5  # pull a vertex through the sphere and out of the far side
    assert np.any(self_hits(bent, F, np.arange(len(F))) >= 0)


def test_two_disjoint_boxes_vs_overlapping_boxes():
    a = box()
    b = box((2, 2, 2), (3, 3, 3))
    c = box((0.5, 0.5, 0.5), (1.5, 1.5, 1.5))
    for other, expected in ((b, False), (c, True)):
        V = np.concatenate([a[0], other[0]])
        F = np.concatenate([a[1], other[1] + 8])
        assert bool(np.any(self_hits(V, F, np.arange(len(F))) >= 0)) == expected


@pytest.mark.parametrize(
    "B, expected",
    [
        pytest.param([[1.0, 0, 0], [0, 0, 0], [0.5, 0.5, 0]], True, id="folded-onto-each-other"),
        pytest.param([[1.0, 0, 0], [0, 0, 0], [0.5, -1.0, 0]], False, id="flat-neighbours"),
        pytest.param([[1.0, 0, 0], [0, 0, 0], [0.5, 0.5, 0.5]], False, id="sharp-fold-not-coplanar"),
    ],
)
def test_faces_sharing_an_edge_overlap_only_when_folded(B, expected):
    """Two faces of one mesh sharing an edge meet along it; lying in one plane on the same side of
    it, they overlap (every edge-triangle test is skipped there, so only the overlap test sees it)."""
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, 1, 0]] + B)
    F = np.array([[0, 1, 2], [4, 3, 5]])
    V_welded = V[[0, 1, 2, 5]]
    F_welded = np.array([[0, 1, 2], [1, 0, 3]])
    assert bool(np.any(self_hits(V_welded, F_welded, np.arange(2)) >= 0)) == expected
    assert np.all(self_hits(V, F, np.arange(2)) >= 0)  # without shared ids they touch, which counts


def test_faces_sharing_a_vertex_in_one_plane():
    V = np.array([[0.0, 0, 0], [2, 0, 0], [2, 1, 0], [1, 0.1, 0], [1, 0.4, 0], [-1, 0, 0], [-1, -1, 0]])
    inside = np.array([[0, 1, 2], [0, 3, 4]])  # the second lies in the first's angle
    apart = np.array([[0, 1, 2], [0, 5, 6]])  # opposite angles at the shared vertex
    assert np.all(self_hits(V, inside, np.arange(2)) >= 0)
    assert not np.any(self_hits(V, apart, np.arange(2)) >= 0)
