"""Host triangle primitives (warpcage.geometry): known values, shapes, and the unit frame."""

from __future__ import annotations

import numpy as np
import pytest

from warpcage import geometry

from synthetic import box, icosphere


def test_one_right_triangle():
    V = np.array([[0.0, 0, 0], [2, 0, 0], [0, 2, 0]])
    F = np.array([[0, 1, 2]])
    np.testing.assert_array_equal(geometry.face_cross(V, F), [[0.0, 0, 4]])
    normals, areas = geometry.face_normals(V, F)
    np.testing.assert_array_equal(normals, [[0.0, 0, 1]])
    np.testing.assert_array_equal(areas, [2.0])
    np.testing.assert_array_equal(geometry.unit_normals(V, F), normals)
    np.testing.assert_array_equal(geometry.face_areas(V, F), areas)
    assert geometry.total_area(V, F) == 2.0
    assert geometry.smallest_angles(V, F) == pytest.approx([45.0])
    assert geometry.bbox_diagonal(V) == pytest.approx(np.sqrt(8.0))


def test_shapes_and_a_degenerate_face():
    V, F = icosphere(1)
    F = np.concatenate([F, [[0, 0, 1]]])
    assert geometry.face_cross(V, F).shape == (len(F), 3)
    normals, areas = geometry.face_normals(V, F)
    assert normals.shape == (len(F), 3) and areas.shape == (len(F),)
    np.testing.assert_array_equal(normals[-1], 0.0)
    assert areas[-1] == 0.0 and geometry.smallest_angles(V, F)[-1] == 0.0
    assert np.all(geometry.smallest_angles(V, F)[:-1] > 40)


def test_signed_volume_of_a_box():
    V, F = box()
    volume = geometry.signed_volume(V, F)
    assert volume == pytest.approx(float(np.prod(V.max(axis=0) - V.min(axis=0))))
    assert geometry.signed_volume(V, F[:, ::-1]) == pytest.approx(-volume)


@pytest.mark.parametrize("size", [1.0, 10.0])
def test_unit_frame(size):
    V = np.random.default_rng(0).normal(size=(50, 3)) * 300.0 + 7.0
    centre, scale = geometry.unit_frame(V, size)
    W = (V - centre) / scale
    assert W.min() >= 0.0 and geometry.bbox_diagonal(W) == pytest.approx(size)
    np.testing.assert_allclose(W * scale + centre, V, rtol=1e-13)


def test_vertex_normals_of_a_sphere_point_outwards():
    """Area-weighted vertex normals of an icosphere are its radial directions (to the faces'
    flatness), unit length, and reversed with the faces; trimesh's (angle-weighted) agree closely."""
    import trimesh

    V, F = icosphere(3)
    normals = geometry.vertex_normals(V, F)
    assert normals.shape == V.shape
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert np.min((normals * V).sum(axis=1)) > 0.999
    np.testing.assert_allclose(geometry.vertex_normals(V, F[:, ::-1]), -normals, atol=1e-12)
    theirs = trimesh.Trimesh(V, F, process=False).vertex_normals
    assert np.min((normals * theirs).sum(axis=1)) > 0.9999
    lonely = geometry.vertex_normals(np.concatenate([V, [[5.0, 0, 0]]]), F)  # a vertex in no face: zero
    np.testing.assert_array_equal(lonely[-1], 0.0)


def test_point_triangle_distances_against_trimesh():
    """Every Voronoi region of random triangles, and a degenerate (collinear) one, against
    trimesh's closest points."""
    trimesh = pytest.importorskip("trimesh")
    rng = np.random.default_rng(0)
    A, B, C = rng.normal(size=(3, 5000, 3))
    P = 2.0 * rng.normal(size=(5000, 3))
    expected = np.linalg.norm(trimesh.triangles.closest_point(np.stack([A, B, C], axis=1), P) - P, axis=1)
    np.testing.assert_allclose(geometry.point_triangle_distances(P, A, B, C), expected, rtol=1e-12, atol=1e-12)
    line = np.zeros((3, 3)), np.tile([1.0, 0, 0], (3, 1)), np.tile([2.0, 0, 0], (3, 1))
    np.testing.assert_allclose(geometry.point_triangle_distances(np.array([[0.5, 1, 0], [3, 0, 0], [-1, 0, 0]]), *line),
                               [1.0, 1.0, 1.0])
