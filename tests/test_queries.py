"""Batch queries take numpy or device arrays alike; meshes on the device are made from one upload
of each array (none for ``wp.array`` input); every copy and BVH build is counted."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from warpcage import transfers
from warpcage.device import device_cage, device_mesh, moved_cage
from warpcage.queries import (cage_self_hits, distances_to, faces_hitting, nearest_face_points, nearest_faces,
                              nearest_on, points_beyond, segments_hitting, self_hits, tets_holding_no_vertex)

from synthetic import icosphere

# kernel- and query-level tests: once per Warp device (tests/conftest.py)
pytestmark = pytest.mark.every_device


def _bent_sphere():
    """An icosphere with one vertex pushed through the opposite side: it meets itself."""
    V, F = icosphere(2)
    V = V.copy()
    V[0] = -1.2 * V[0]
    return V, F


def test_device_arrays_answer_as_numpy_does():
    V, F = icosphere(3)
    model = device_mesh(V, F, winding=True)
    cage_V, cage_F = icosphere(1, radius=1.0)
    cage = device_cage(cage_V, cage_F)
    on_host = faces_hitting(model, cage_V, cage_F, np.arange(len(cage_F)))
    assert np.any(on_host >= 0)
    np.testing.assert_array_equal(faces_hitting(model, None, None, points=cage.points, tris=cage.tris), on_host)
    np.testing.assert_array_equal(faces_hitting(model, cage.points, cage.tris, [3, 1]), on_host[[3, 1]])
    edges = np.array([[0, 1], [2, 5]])
    np.testing.assert_array_equal(segments_hitting(model, cage.points, edges), segments_hitting(model, cage_V, edges))
    near_host, normal_host, inside_host = nearest_on(model, cage_V, with_sign=True)
    near_dev, normal_dev, inside_dev = nearest_on(model, cage.points, with_sign=True)
    np.testing.assert_array_equal(near_dev, near_host)
    np.testing.assert_array_equal(normal_dev, normal_host)
    np.testing.assert_array_equal(inside_dev, inside_host)
    assert nearest_on(model, cage.points, with_sign=False, normals=False)[1] is None


def test_self_hits_on_the_cage_bvh():
    V, F = _bent_sphere()
    expected = self_hits(V, F)
    assert np.any(expected >= 0)
    np.testing.assert_array_equal(cage_self_hits(device_cage(V, F)) >= 0, expected >= 0)
    which = np.flatnonzero(expected >= 0)
    assert np.all(cage_self_hits(device_cage(V, F), which) >= 0)
    assert len(cage_self_hits(device_cage(V, F), np.zeros(0, dtype=np.int64))) == 0


def test_a_mesh_from_device_arrays_needs_no_upload():
    V, F = icosphere(2)
    V32 = wp.array(V.astype(np.float32), dtype=wp.vec3)
    flat = wp.array(F.astype(np.int32).reshape(-1), dtype=wp.int32)
    before = transfers.counts()
    mesh = device_mesh(V32, flat)
    spent = transfers.counts().minus(before)
    assert spent.uploads == 0 and spent.bvh_builds == 1
    assert spent.downloads == 1  # the six numbers of the bounding box, for the broad-phase padding
    np.testing.assert_array_equal(mesh.points.numpy(), V.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(mesh.tris.numpy(), F)
    reference = device_mesh(V.astype(np.float32).astype(np.float64), F)
    assert mesh.pad == reference.pad


def test_numpy_meshes_are_uploaded_once_per_array():
    V, F = icosphere(2)
    before = transfers.counts()
    mesh = device_mesh(V, F)
    spent = transfers.counts().minus(before)
    assert spent.uploads == 2 and spent.bvh_builds == 1 and spent.downloads == 0
    assert spent.uploaded_bytes == V.size * 8 + F.size * 4
    assert mesh.num_vertices == len(V) and mesh.num_faces == len(F)


def test_moving_vertices_refits_the_bvh():
    V, F = icosphere(2)
    cage = device_cage(V, F)
    assert not np.any(cage_self_hits(cage) >= 0)
    bent, _ = _bent_sphere()
    before = transfers.counts()
    moved = moved_cage(cage, bent)
    spent = transfers.counts().minus(before)
    assert spent.bvh_refits == 1 and spent.bvh_builds == 0 and spent.uploads == 1
    np.testing.assert_array_equal(cage_self_hits(moved) >= 0, self_hits(bent, F) >= 0)
    assert moved.F is cage.F


def test_arrays_uploaded_together_come_back_apart():
    ints, pairs = transfers.upload_together([(np.arange(3), wp.int32), (np.arange(8).reshape(4, 2), wp.vec2i)])
    np.testing.assert_array_equal(ints.numpy(), np.arange(3))
    np.testing.assert_array_equal(pairs.numpy(), np.arange(8).reshape(4, 2))
    whole, (a, b) = transfers.empty_together([(2, wp.vec3d), (3, wp.float64)])
    a.fill_(wp.vec3d(1.0, 2.0, 3.0))
    b.fill_(7.0)
    np.testing.assert_array_equal(transfers.download(whole), [1, 2, 3, 1, 2, 3, 7, 7, 7])


def test_transfer_log_splits_start_and_iterations():
    log = transfers.TransferLog()
    transfers.upload(np.zeros(3), wp.float64)
    log.start()
    for k in range(2):
        for _ in range(k + 1):
            transfers.download(transfers.upload(np.zeros(3), wp.float64))
        log.iteration()
    record = log.as_dict()
    assert record["start"]["uploads"] == 1
    assert record["per_iteration"]["uploads"] == [1, 2] and record["per_iteration"]["downloads"] == [1, 2]
    assert record["total"]["uploads"] == 4 and record["total"]["uploaded_bytes"] == 4 * 24


def test_a_mesh_reaches_kernels_as_one_view(device):
    V, F = icosphere(1)
    mesh = device_mesh(V, F, device=device)
    view = mesh.view
    assert mesh.device == wp.get_device(device)
    assert view.id == mesh.id and view.points.ptr == mesh.points.ptr and view.tris.ptr == mesh.tris.ptr
    assert view.pad == np.float32(mesh.pad) and view.is_signed == 1
    mesh.signed = False
    assert mesh.view.is_signed == 0


def test_queries_run_on_the_mesh_device_not_the_current_one(device):
    """Made on ``device`` and queried while another device is current: the same answers."""
    others = [d for d in ["cpu"] + [str(c) for c in wp.get_cuda_devices()] if d != device]
    if not others:
        pytest.skip("one Warp device only")
    V, F = _bent_sphere()
    cage = device_cage(V, F, device)
    model = device_mesh(*icosphere(1), device=device)
    expected = cage_self_hits(cage), faces_hitting(model, V, F), nearest_on(model, V, with_sign=False)[0]
    with wp.ScopedDevice(others[0]):
        got = cage_self_hits(cage), faces_hitting(model, V, F), nearest_on(model, V, with_sign=False)[0]
    for a, b in zip(expected, got):
        np.testing.assert_array_equal(a, b)


def _holds_a_vertex(tet: np.ndarray, V: np.ndarray) -> bool:
    """Brute force over every vertex: one strictly inside the tetrahedron ``tet`` (4, 3)."""
    T = (tet[:3] - tet[3]).T
    if np.linalg.det(T) == 0.0:
        return False
    w = np.linalg.solve(T, (V - tet[3]).T).T
    return bool(np.any(np.all(w > 0.0, axis=1) & (w.sum(axis=1) < 1.0)))


def test_tetrahedra_holding_model_vertices_against_brute_force():
    """Tetrahedra from triangles off a bumpy sphere to apexes in and out of it, some around model
    vertices and some between them, and a flat one: the BVH query answers as a test of every vertex."""
    V, F = icosphere(3)
    rng = np.random.default_rng(7)
    V = V * (1.0 + 0.05 * rng.standard_normal((len(V), 1)))
    model = device_mesh(V, F)
    centres = V[rng.choice(len(V), 60)] * 1.02
    corners = centres[:, None, :] + 0.15 * rng.standard_normal((60, 3, 3))
    apex = centres * rng.uniform(0.6, 1.1, (60, 1))
    apex[0] = corners[0].mean(axis=0)  # flat: holds nothing
    expected = np.array([not _holds_a_vertex(np.vstack([corners[i], apex[i]]), V) for i in range(60)])
    assert 10 <= expected.sum() <= 50  # both answers are tested
    np.testing.assert_array_equal(tets_holding_no_vertex(model, corners, apex), expected)
    assert len(tets_holding_no_vertex(model, corners[:0], apex[:0])) == 0


def test_points_beyond_a_distance_as_their_nearest_points_say():
    """The distances of points to a mesh, and the flags of those far from it, are those its nearest
    points give, on either side of it."""
    V, F = icosphere(2)
    mesh = device_mesh(V, F)
    rng = np.random.default_rng(3)
    points = rng.normal(size=(500, 3)) * rng.uniform(0.2, 2.0, (500, 1))
    _, nearest = nearest_face_points(mesh, points)
    distance = np.linalg.norm(points - nearest, axis=1)
    expected = distance > 0.3
    assert 100 < expected.sum() < 400
    np.testing.assert_array_equal(points_beyond(mesh, points, 0.3), expected)
    np.testing.assert_allclose(distances_to(mesh, points), distance, rtol=1e-12, atol=1e-15)
    face, _ = nearest_face_points(mesh, points)
    np.testing.assert_array_equal(nearest_faces(mesh, points, faces=True)[0], face)
    assert nearest_faces(mesh, points)[0] is None
    assert len(points_beyond(mesh, points[:0], 0.3)) == 0
