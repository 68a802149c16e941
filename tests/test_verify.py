"""The always-on verification: each check fails on the case it exists for."""

from __future__ import annotations

import numpy as np
import pytest

import warpcage.verify as verify_module
from warpcage.audit import numpy_winding_numbers
from warpcage.device import device_mesh
from warpcage.queries import connected_components, exact_winding
from warpcage.verify import verify_cage

from synthetic import box, icosphere, torus

# kernel- and query-level tests: once per Warp device (tests/conftest.py)
pytestmark = pytest.mark.every_device


@pytest.fixture
def sphere():
    V, F = icosphere(2)
    return V, F, device_mesh(V, F, winding=True)


def test_box_around_sphere_is_valid(sphere):
    V, F, model = sphere
    cage_V, cage_F = box((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5))
    check = verify_cage(cage_V, cage_F, V, F, model)
    assert check.valid, check.problems()
    assert check.problems() == []
    assert check.distances["cage_to_model_max"] > 0


def test_inside_out_cage(sphere):
    V, F, model = sphere
    cage_V, cage_F = box((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5))
    check = verify_cage(cage_V, cage_F[:, ::-1], V, F, model)
    assert not check.valid and not check.counts["outward"]


def test_open_cage(sphere):
    V, F, model = sphere
    cage_V, cage_F = box((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5))
    check = verify_cage(cage_V, cage_F[1:], V, F, model)
    assert not check.valid and check.counts["boundary_edges"] == 3


def test_cage_cutting_the_model(sphere):
    V, F, model = sphere
    cage_V, cage_F = box((-0.9, -0.9, -0.9), (0.9, 0.9, 0.9))
    check = verify_cage(cage_V, cage_F, V, F, model)
    assert not check.valid
    assert check.counts["cage_model_intersections"] == 12
    assert check.counts["model_vertices_outside"] > 0


def test_model_wholly_outside(sphere):
    V, F, model = sphere
    cage_V, cage_F = box((3, 3, 3), (4, 4, 4))
    check = verify_cage(cage_V, cage_F, V, F, model)
    assert check.counts["cage_model_intersections"] == 0
    assert check.counts["model_vertices_outside"] == len(V)


def test_self_intersecting_cage(sphere):
    V, F, model = sphere
    a = box((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5))
    b = box((1.0, -0.5, -0.5), (2.0, 0.5, 0.5))
    cage_V = np.concatenate([a[0], b[0]])
    cage_F = np.concatenate([a[1], b[1] + 8])
    check = verify_cage(cage_V, cage_F, V, F, model)
    assert not check.valid and check.counts["self_intersections"] > 0


def test_fast_winding_count_matches_exact_count(sphere, monkeypatch):
    """On a cage that cuts the model, the fast count (above the exact budget) equals the exact one."""
    V, F, model = sphere
    cut = box((-0.9, -0.9, -0.9), (0.9, 0.9, 0.9))
    exact = verify_cage(*cut, V, F, model)
    monkeypatch.setattr(verify_module, "EXACT_WINDING_BUDGET", 0)
    fast = verify_cage(*cut, V, F, model)
    assert exact.details["winding_method"] == "exact" and fast.details["winding_method"] != "exact"
    assert 0 < fast.counts["model_vertices_outside"] == exact.counts["model_vertices_outside"]
    np.testing.assert_array_equal(fast.details["outside_vertices"], exact.details["outside_vertices"])


def test_broken_cage_confirms_within_the_budget(sphere, monkeypatch):
    """A cage that leaves most of the model out: the exact checks stay within the budget's points,
    and the count is still the fast sign's count of every outside vertex."""
    V, F, model = sphere
    cut = box((-0.9, -0.9, -0.9), (0.9, 0.9, 0.9))
    exact = verify_cage(*cut, V, F, model)
    sizes = []
    original = verify_module.exact_winding

    def recording(points, *mesh):
        sizes.append(len(points))
        return original(points, *mesh)

    monkeypatch.setattr(verify_module, "exact_winding", recording)
    monkeypatch.setattr(verify_module, "EXACT_WINDING_BUDGET", 12 * 10)  # 10 points of the 12-face box
    monkeypatch.setattr(verify_module, "COMPONENT_SAMPLE", 10)
    capped = verify_cage(*cut, V, F, model)
    assert exact.counts["model_vertices_outside"] > 10
    assert capped.details["winding_method"] == "fast sign, confirmed exactly on a sample"
    assert sizes and max(sizes) <= 10
    assert capped.counts["model_vertices_outside"] == exact.counts["model_vertices_outside"]


def test_large_open_cage_has_no_outside_count(sphere, monkeypatch):
    V, F, model = sphere
    cage_V, cage_F = box((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5))
    monkeypatch.setattr(verify_module, "EXACT_WINDING_BUDGET", 0)
    check = verify_cage(cage_V, cage_F[1:], V, F, model)
    assert not check.valid and check.counts["model_vertices_outside"] == -1
    assert check.details["winding_method"] == "not counted: the cage is not closed"
    assert "3 open edges" in check.problems() and not any("outside" in p for p in check.problems())


def test_clear_cage_decides_whole_components():
    """A closed cage clear of a two-part model: exactly the part it leaves out counts as outside."""
    A, FA = icosphere(2)
    B = A + (4.0, 0.0, 0.0)
    V, F = np.concatenate([A, B]), np.concatenate([FA, FA + len(A)])
    model = device_mesh(V, F, winding=True)
    check = verify_cage(*box((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5)), V, F, model)
    assert check.details["winding_method"] == "exact per component"
    assert check.counts["cage_model_intersections"] == 0
    np.testing.assert_array_equal(check.details["outside_vertices"], np.arange(len(A), len(V)))
    both = verify_cage(*box((-1.5, -1.5, -1.5), (5.5, 1.5, 1.5)), V, F, model)
    assert both.valid and both.counts["model_vertices_outside"] == 0


def test_exact_winding_matches_numpy():
    V, F = torus()
    rng = np.random.default_rng(5)
    points = rng.uniform(-1.5, 1.5, size=(300, 3))
    np.testing.assert_allclose(exact_winding(points, V, F), numpy_winding_numbers(points, V, F), atol=1e-9)
    # on the torus: the tube centre circle is inside, the hole's centre outside
    w = exact_winding(np.array([[1.0, 0, 0], [0, 0, 0]]), V, F)
    assert w[0] == pytest.approx(1.0, abs=1e-9) and w[1] == pytest.approx(0.0, abs=1e-9)


def test_connected_components():
    a, b = box(), box((2, 2, 2), (3, 3, 3))
    F = np.concatenate([a[1], b[1] + 8, icosphere(1)[1] + 16])
    labels = connected_components(F, 16 + 42)
    assert len(np.unique(labels)) == 3
    assert len(np.unique(labels[:8])) == 1 and labels[0] != labels[8]


def test_connected_components_of_shuffled_parts():
    """Five parts with their vertices shuffled together, and two isolated vertices: each vertex is
    labelled with the least index of its part."""
    parts = [icosphere(2), box(), icosphere(1), torus(), box()]
    part_of = np.concatenate([np.full(len(V), i) for i, (V, _) in enumerate(parts)] + [[5, 6]])
    offsets = np.cumsum([0] + [len(V) for V, _ in parts])
    F = np.concatenate([f + o for (_, f), o in zip(parts, offsets)])
    n = len(part_of)
    new_index = np.random.default_rng(3).permutation(n)
    labels = connected_components(new_index[F], n)
    new_part = np.empty(n, dtype=np.int64)
    new_part[new_index] = part_of
    least = np.array([np.flatnonzero(new_part == p).min() for p in range(7)])
    np.testing.assert_array_equal(labels, least[new_part])


def _box_with_split_bottom(point):
    """The box cage around the unit sphere with its bottom face (0, 2, 1) split at ``point``."""
    V, F = box((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5))
    V = np.concatenate([V, [point]])
    F = np.concatenate([F[1:], [[0, 2, 8], [2, 1, 8], [1, 0, 8]]])
    return V, F


@pytest.mark.parametrize(
    "point, problem",
    [
        pytest.param([0.0, -1.5, -1.5], "degenerate_faces", id="zero-area-face"),  # on the edge 0-1
        pytest.param([0.0, -1.49, -1.5], "sliver_faces", id="sliver"),  # 0.4 degrees at vertices 0 and 1
    ],
)
def test_bad_triangles_fail_verification(sphere, point, problem):
    V, F, model = sphere
    cage_V, cage_F = _box_with_split_bottom(point)
    check = verify_cage(cage_V, cage_F, V, F, model)
    assert not check.valid
    assert check.counts[problem] == 1
    assert check.counts["boundary_edges"] == 0 and check.counts["cage_model_intersections"] == 0
    assert check.quality["min_angle"] < check.quality["min_angle_allowed"]


def test_duplicate_vertex_positions_fail_verification(sphere):
    V, F, model = sphere
    cage_V, cage_F = box((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5))
    other_V, other_F = box((1.5, 1.5, 1.5), (2.5, 2.5, 2.5))  # a second box, corner on the first's
    check = verify_cage(np.concatenate([cage_V, other_V]), np.concatenate([cage_F, other_F + 8]), V, F, model)
    assert not check.valid and check.counts["duplicate_vertices"] == 1


def test_coplanar_fold_of_faces_sharing_an_edge_fails(sphere):
    """The top of the box as a fan around a vertex pushed, in its plane, past an edge: faces that
    share an edge then lie on each other (no edge of one crosses the other)."""
    V, F, model = sphere
    cage_V, cage_F = box((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5))
    top = [4, 5, 7, 6]  # the z = 1.5 square, counter-clockwise from above
    fan = [[top[k], top[(k + 1) % 4], 8] for k in range(4)]
    cage_F = np.concatenate([cage_F[[0, 1, 4, 5, 6, 7, 8, 9, 10, 11]], fan])
    centre_V = np.concatenate([cage_V, [[0.0, 0.0, 1.5]]])
    assert verify_cage(centre_V, cage_F, V, F, model).valid
    folded_V = np.concatenate([cage_V, [[2.0, 0.0, 1.5]]])  # beyond the edge 5-7 at x = 1.5
    check = verify_cage(folded_V, cage_F, V, F, model)
    assert not check.valid and check.counts["self_intersections"] >= 2


def test_volume_ratio_only_for_closed_models(sphere):
    V, F, _ = sphere
    cage_V, cage_F = box((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5))
    closed = verify_cage(cage_V, cage_F, V, F, device_mesh(V, F, winding=True))
    opened = verify_cage(cage_V, cage_F, V, F[1:], device_mesh(V, F[1:], winding=True))
    assert closed.distances["cage_volume_ratio"] == pytest.approx(27.0 / (4 / 3 * np.pi), rel=0.05)
    assert opened.distances["cage_volume_ratio"] is None


def test_no_cage_is_a_verdict_not_a_crash():
    """Fewer than four faces (an envelope that found no level set) is no cage: every model vertex
    outside, said plainly; the BVH builder refuses an empty mesh with an error."""
    V, F = icosphere(2)
    model = device_mesh(V, F, winding=True)
    check = verify_cage(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), V, F, model)
    assert not check.valid and check.counts["model_vertices_outside"] == len(V)
    assert check.problems() == ["0 cage faces, too few for a closed cage", f"{len(V)} model vertices outside the cage"]
    with pytest.raises(ValueError, match="at least one face"):
        device_mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))


def test_every_required_count_is_named_by_problems():
    """``REQUIRED_ZERO`` is the one list of what ``valid`` needs at 0 and what the summaries name."""
    from warpcage.verify import REQUIRED_ZERO, Verification

    passing = {key: 0 for key, _ in REQUIRED_ZERO} | {"outward": True}
    assert Verification(True, passing, {}).problems() == []
    for key, words in REQUIRED_ZERO:
        assert Verification(False, {**passing, key: 2}, {}).problems() == [f"2 {words}"]
