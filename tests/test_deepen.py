"""Deepening an envelope cage into the model's concavities: faces split over far model points, the
new vertices pulled in, the cage still valid."""

from __future__ import annotations

import numpy as np
import pytest

from warpcage.audit import audit_cage
from warpcage.deepen import DEEPEN_FAR, deepen_envelope
from warpcage.device import device_mesh
from warpcage.queries import cage_self_hits, faces_hitting, nearest_face_points, nearest_on

from synthetic import icosphere


def _cratered_sphere():
    """A unit ball with a crater at its top: the vertices above 25 degrees from the pole pushed in
    to radius 0.55, so that a coarse cage around the ball spans the crater."""
    V, F = icosphere(3)
    top = V[:, 2] > np.cos(np.radians(25.0))
    V[top] *= 0.55
    return V, F


def _max_distance(V, F, cage_V, cage_F):
    nearest, _, _ = nearest_on(device_mesh(cage_V, cage_F), V, with_sign=False, normals=False)
    return np.linalg.norm(nearest - V, axis=1).max()


def test_a_crater_spanned_by_the_cage_is_entered():
    """The crater's bottom is 0.6 off a cage of radius 1.15: faces over it are split, their new
    vertices go down into it, the far model points come nearer, and the cage stays closed, clear of
    the model and of itself, and around the model; two new faces per split kept; deterministic."""
    V, F = _cratered_sphere()
    model = device_mesh(V, F, winding=True)
    cage_V, cage_F = icosphere(2, radius=1.15)
    out_V, out_F, record = deepen_envelope(cage_V, cage_F, model, V, 0.05)
    assert record["kept"] >= 2 and record["far"][0] > 0
    assert len(out_F) == len(cage_F) + 2 * record["kept"] == record["faces_after"]
    assert len(out_V) == len(cage_V) + record["kept"]
    np.testing.assert_array_equal(out_V[:len(cage_V)], cage_V)  # only new vertices move
    before, after = _max_distance(V, F, cage_V, cage_F), _max_distance(V, F, out_V, out_F)
    assert after < 0.5 * before
    assert not np.any(cage_self_hits(device_mesh(out_V, out_F)) >= 0)
    assert not np.any(faces_hitting(model, out_V, out_F) >= 0)
    again_V, again_F, _ = deepen_envelope(cage_V, cage_F, model, V, 0.05)
    np.testing.assert_array_equal(again_V, out_V)
    np.testing.assert_array_equal(again_F, out_F)
    pytest.importorskip("pymeshlab", reason="the independent audit needs pymeshlab")
    assert audit_cage(out_V, out_F, V, F)["valid"]


def test_a_cage_near_the_model_everywhere_is_left_as_it_is():
    """No model point is further than DEEPEN_FAR paper's distances from this cage: nothing changes."""
    V, F = icosphere(3)
    model = device_mesh(V, F, winding=True)
    cage_V, cage_F = icosphere(3, radius=1.05)
    distance = 0.1  # far would be 0.3; every model point is within 0.06 of the cage
    assert _max_distance(V, F, cage_V, cage_F) < DEEPEN_FAR * distance
    out_V, out_F, record = deepen_envelope(cage_V, cage_F, model, V, distance)
    np.testing.assert_array_equal(out_V, cage_V)
    np.testing.assert_array_equal(out_F, cage_F)
    assert record["kept"] == 0 and record["far"] == [0]


def test_points_inside_another_part_are_not_reached_for():
    """A small ball inside a larger one: its points are far from the cage, but the way out of each
    crosses the outer ball, so no face is split for them."""
    outer_V, outer_F = icosphere(3)
    inner_V, inner_F = icosphere(2, radius=0.3)
    V = np.vstack([outer_V, inner_V])
    F = np.vstack([outer_F, inner_F + len(outer_V)])
    model = device_mesh(V, F, winding=True)
    cage_V, cage_F = icosphere(2, radius=1.1)
    out_V, out_F, record = deepen_envelope(cage_V, cage_F, model, V, 0.05)
    assert record["kept"] == 0 and record["far"] == [0]
    np.testing.assert_array_equal(out_F, cage_F)


def test_nearest_faces_hold_the_nearest_points():
    """Against dense samples of every face: the point found is on the face found, and no sample of
    any face is nearer."""
    V, F = icosphere(1)
    rng = np.random.default_rng(3)
    points = rng.uniform(-1.5, 1.5, (200, 3))
    face, nearest = nearest_face_points(device_mesh(V, F), points)
    corners = V[F[face]]
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    np.testing.assert_allclose(((nearest - corners[:, 0]) * normal).sum(axis=1), 0.0, atol=1e-6)  # on its plane
    for k in range(3):  # inside its edges
        edge, to_point = corners[:, (k + 1) % 3] - corners[:, k], nearest - corners[:, k]
        assert np.all((np.cross(edge, to_point) * normal).sum(axis=1) >= -1e-6)
    u, v = np.meshgrid(np.linspace(0, 1, 21), np.linspace(0, 1, 21))
    inside = u + v <= 1
    w = np.stack([1 - u[inside] - v[inside], u[inside], v[inside]], axis=1)
    samples = np.einsum("sk,fkd->fsd", w, V[F]).reshape(-1, 3)
    sampled = np.linalg.norm(points[:, None] - samples[None], axis=2).min(axis=1)
    found = np.linalg.norm(points - nearest, axis=1)
    assert np.all(found <= sampled + 1e-5)


def _pillow():
    """A flat tetrahedron: the long edge ``a b`` (vertices 0, 1) between the faces ``a c b`` and
    ``b d a``, whose angles at ``a`` and ``b`` are 10 degrees."""
    V = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.15, 0.08], [0.0, -0.15, 0.08]])
    F = np.array([[0, 2, 1], [1, 3, 0], [0, 3, 2], [1, 2, 3]])
    normals = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    assert np.all((normals * (V[F].mean(axis=1) - V.mean(axis=0))).sum(axis=1) > 0)  # outward
    return V, F


def test_a_point_by_an_edge_splits_the_edge_and_one_under_the_middle_the_face():
    """Under the middle of the face ``a c b``: a face split, touching its three corners. Under the
    middle of the edge ``a b``: the face split there would have a 1.6-degree angle, so the edge and
    the face across it are split into four, touching ``d`` too; made, the cage stays closed and
    oriented, and no new triangle is thinner than ``SPLIT_MIN_ANGLE``."""
    from warpcage.deepen import SPLIT_MIN_ANGLE, _split_fans
    from warpcage.geometry import smallest_angles
    from warpcage.topology import HalfEdges, apply_fans, is_closed_oriented

    V, F = _pillow()
    points = np.array([V[F[0]].mean(axis=0) - [0.0, 0.0, 0.02], [0.0, 0.01, 0.0]])
    fans, touched = _split_fans(V, F, np.array([0, 0]), points, HalfEdges(F, len(V)))
    assert fans.kind.tolist() == [2, 1]
    assert sorted(touched[0].tolist()) == [-1, 0, 1, 2]
    assert sorted(touched[1].tolist()) == [0, 1, 2, 3]
    np.testing.assert_allclose(fans.start[1], [0.0, 0.0, 0.0])  # on the edge, nearest the point
    for one in range(2):
        out_V, out_F, created = apply_fans(V, F, fans.subset([one]), fans.start[[one]])
        assert is_closed_oriented(out_F) and len(out_F) == len(F) + 2
        assert smallest_angles(out_V, out_F[created]).min() >= SPLIT_MIN_ANGLE
