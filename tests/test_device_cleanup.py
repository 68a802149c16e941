"""The clean-up on the device gives the host clean-up's mesh and record, on every Warp device.

Each input goes through :func:`warpcage.mesh.clean_mesh` (numpy) and
:func:`warpcage.device_cleanup.clean_device_mesh` (Warp's radix sorts and scans on the device under
test); vertices must agree bit for bit, faces index for index, the counts exactly and the volume
and area to rounding. Inputs: the shared models as read from their files, and variants of closed,
open and flat meshes with every kind of defect the clean-up removes.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
import warp as wp

from warpcage.device_cleanup import clean_device_mesh, device_arrays, is_closed_device, to_unit_frame
from warpcage.geometry import unit_frame
from warpcage.mesh import InputError, clean_mesh, load_mesh
from warpcage.topology import is_closed_oriented

from synthetic import box, icosphere, torus

pytestmark = pytest.mark.every_device

SMALL_MODELS = ["bunny", "spot", "rabbit_parts", "bunny_raw_zipper", "three_holes", "adis16480"]


def on_device(V, F, device, vec_dtype=wp.vec3d):
    return (wp.array(np.asarray(V, dtype=np.float64 if vec_dtype == wp.vec3d else np.float32), dtype=vec_dtype,
                     device=device),
            wp.array(np.asarray(F, dtype=np.int32), dtype=wp.vec3i, device=device))


def assert_same_cleanup(V, F, device, vec_dtype=wp.vec3d):
    """Both clean-ups of ``(V, F)`` agree; returns the host's record."""
    dV, dF = on_device(V, F, device, vec_dtype)
    host_V, host_F, host = clean_mesh(dV.numpy(), F)  # the host sees the same (rounded) coordinates
    points, tris, record = clean_device_mesh(*device_arrays(dV, dF))
    assert points.device == wp.get_device(device) and tris.device == wp.get_device(device)
    np.testing.assert_array_equal(points.numpy(), host_V)  # bit for bit, including the order
    np.testing.assert_array_equal(tris.numpy(), host_F)
    got, want = record.as_dict(), host.as_dict()
    assert got == want
    np.testing.assert_allclose(record.volume, host.volume, rtol=1e-10, atol=1e-300)
    np.testing.assert_allclose(record.area, host.area, rtol=1e-10)
    return host


def split_vertices(V, F):
    """Every face on its own three vertices: the clean-up merges them back."""
    return V[F.reshape(-1)], np.arange(3 * len(F)).reshape(-1, 3)


def with_defects(V, F, seed=0, degenerate=True):
    """Duplicate vertices (some at -0.0 against 0.0), duplicate faces in both orientations after
    their originals, unreferenced vertices, faces in a shuffled order; with ``degenerate``, also
    faces with a repeated vertex and a zero-area face on three collinear points."""
    rng = np.random.default_rng(seed)
    n, m = len(V), len(F)
    copies = rng.choice(n, size=max(n // 5, 1), replace=False)
    zeros = [[0.0, 0.0, 0.0], [-0.0, 0.0, -0.0]]
    V = np.concatenate([V, V[copies], rng.normal(size=(7, 3)), zeros, [[0.5, 0.5, 2.0], [0.75, 0.5, 2.0], [1, 0.5, 2]]])
    remap = np.arange(n)
    remap[copies] = n + np.arange(len(copies))
    F = remap[F][rng.permutation(m)]  # some faces now on the copies
    twins = F[rng.choice(m, size=max(m // 10, 1), replace=False)]
    twins[::2] = twins[::2, ::-1]
    F = np.concatenate([F, twins[rng.permutation(len(twins))]])
    if degenerate:
        repeated = F[rng.choice(m, size=5)]
        repeated[:, 1] = repeated[:, 0]
        zero, line = n + len(copies) + 7, n + len(copies) + 9
        F = np.concatenate([F, repeated, [[zero, zero + 1, 0], [line, line + 1, line + 2]]])
    return V, F


def open_cap(V, F):
    return V, F[V[F].mean(axis=1)[:, 2] < 0.5]


def sheet(n=9):
    u, v = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1), indexing="ij")
    V = np.stack([u, v, 0.25 + 0 * u], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a, b, c, d = i * (n + 1) + j, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1, i * (n + 1) + j + 1
    return V, np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])


SYNTHETIC = {
    "box": box, "sphere": lambda: icosphere(3), "torus": torus,
    "sphere-flipped": lambda: (lambda V, F: (V, F[:, ::-1]))(*icosphere(2)),
    "sphere-split": lambda: split_vertices(*icosphere(2)),
    "sphere-defects": lambda: with_defects(*icosphere(3)),
    "flipped-defects": lambda: with_defects(*(lambda V, F: (V, F[:, ::-1]))(*torus()), seed=1),
    "flipped-duplicates": lambda: with_defects(*(lambda V, F: (V, F[:, ::-1]))(*torus()), seed=1, degenerate=False),
    "open": lambda: open_cap(*icosphere(3)),
    "open-defects": lambda: with_defects(*open_cap(*icosphere(3)), seed=2),
    "sheet": sheet, "sheet-split": lambda: split_vertices(*sheet()),
    "two-boxes-touching": lambda: (np.concatenate([box()[0], box()[0] + [1.0, 0, 0]]),
                                   np.concatenate([box()[1], box()[1] + 8])),
}


@pytest.mark.parametrize("name", sorted(SYNTHETIC))
def test_device_cleanup_is_the_host_cleanup(name, device):
    V, F = SYNTHETIC[name]()
    record = assert_same_cleanup(V, F, device)
    if "defects" in name:  # the variant exercises every removal
        assert record.merged_vertices and record.duplicate_faces and record.degenerate_faces
        assert record.unreferenced_vertices
    if name in ("box", "sphere", "torus", "sphere-flipped", "sphere-split", "flipped-duplicates"):
        assert record.closed and record.volume > 0
    assert record.reoriented == (name in ("sphere-flipped", "flipped-duplicates"))


def test_device_cleanup_of_float32_points(device):
    V, F = with_defects(*icosphere(2), seed=3)
    record = assert_same_cleanup(V, F, device, vec_dtype=wp.vec3)
    assert record.closed and record.merged_vertices


@pytest.mark.parametrize("name", SMALL_MODELS)
def test_device_cleanup_of_shared_models(name, device, models_dir):
    V, F = load_mesh(models_dir / f"{name}.ply")  # as read, before any clean-up
    assert_same_cleanup(V, F, device)
    assert_same_cleanup(*with_defects(V, F, seed=4), device)


def test_device_cleanup_agrees_with_trimesh(device):
    """Closedness and volume of a cleaned mesh, against trimesh's own."""
    V, F = with_defects(*torus(), seed=5)
    points, tris, record = clean_device_mesh(*device_arrays(*on_device(V, F, device)))
    mesh = trimesh.Trimesh(points.numpy(), tris.numpy(), process=False)
    assert record.closed == mesh.is_watertight == mesh.is_winding_consistent
    assert record.volume == pytest.approx(mesh.volume, rel=1e-9)
    assert record.area == pytest.approx(mesh.area, rel=1e-9)


def test_closedness_on_the_device(device):
    V, F = icosphere(2)
    for faces in (F, F[1:], np.concatenate([F[:-1], F[-1:, ::-1]]), np.concatenate([F, F[:1]])):
        tris = wp.array(faces.astype(np.int32), dtype=wp.vec3i, device=device)
        assert is_closed_device(tris, len(V)) == is_closed_oriented(faces)


def test_unit_frame_on_the_device_is_numpy(device):
    V = np.random.default_rng(6).normal(size=(1000, 3)) * 1e3 + 7.0
    centre, scale = unit_frame(V)
    points = wp.array(V, dtype=wp.vec3d, device=device)
    np.testing.assert_array_equal(to_unit_frame(points, centre, scale).numpy(), (V - centre) / scale)


def test_device_arrays_layouts(device):
    V, F = box()
    flat_V = wp.array(V, dtype=wp.float64, device=device)  # (n, 3) float64
    flat_F = wp.array(F.astype(np.int32).reshape(-1), dtype=wp.int32, device=device)  # flat int32
    points, tris = device_arrays(flat_V, flat_F)
    assert points.dtype == wp.vec3d and tris.dtype == wp.vec3i
    np.testing.assert_array_equal(tris.numpy(), F)
    assert device_arrays(V, F) is None  # numpy: the host path
    assert device_arrays(flat_V, wp.array(F.astype(np.float32), dtype=wp.float32, device=device)) is None


@pytest.mark.parametrize("case, message", [
    ("nan", "non-finite"), ("range", "out of range"), ("negative", "out of range"),
    ("coincide", "no extent"), ("degenerate", "degenerate"),
])
def test_device_cleanup_errors_are_the_host_errors(case, message, device):
    V, F = box()
    V = V.copy()
    F = F.copy()
    if case == "nan":
        V[3, 1] = np.nan
    elif case == "range":
        F[2, 1] = 8
    elif case == "negative":
        F[0, 0] = -1
    elif case == "coincide":
        V[:] = 0.5
    else:
        V[:, 2] = V[:, 0]  # every face on the plane x = z, and those with x = const collapse
        V[:, 1] = 2.0 * V[:, 0]
    with pytest.raises(InputError) as host:
        clean_mesh(V, F)
    with pytest.raises(InputError) as on:
        clean_device_mesh(*device_arrays(*on_device(V, F, device)))
    assert message in str(host.value) and str(on.value) == str(host.value)


def test_generate_cage_from_device_arrays_is_the_numpy_run(device, models_dir, monkeypatch):
    """``wp.array`` input is cleaned on its device and stays there; the cage and the report's input
    are those of the host clean-up's run (numpy input, cleaned on the host below the size from which
    the device cleans it too)."""
    import warpcage.pipeline
    from warpcage import generate_cage

    monkeypatch.setattr(warpcage.pipeline, "DEVICE_CLEANUP_FACES", 10**9)
    V, F = with_defects(*load_mesh(models_dir / "spot.ply"), seed=7, degenerate=False)
    host = generate_cage(V, F, vertices=200, device=device)
    dV, dF = on_device(V, F, device)
    on = generate_cage(dV, dF, vertices=200, device=device)
    assert isinstance(on.V, wp.array) and on.V.device == wp.get_device(device)
    assert on.report.input == host.report.input and on.report.input["merged_vertices"] > 0
    assert on.valid == host.valid
    for a, b in zip(on.numpy(), host.numpy()):
        np.testing.assert_array_equal(a, b)
    monkeypatch.setattr(warpcage.pipeline, "DEVICE_CLEANUP_FACES", 0)  # numpy input, cleaned on the device
    uploaded = generate_cage(V, F, vertices=200, device=device)
    assert uploaded.report.input == host.report.input
    for a, b in zip(uploaded.numpy(), host.numpy()):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("seed", range(12))
def test_device_cleanup_of_random_triangle_soups(seed, device):
    """Random faces on few lattice points: many coincident points, repeated and collinear corners,
    faces in both orientations; the two clean-ups still agree (or fail with the same message)."""
    rng = np.random.default_rng(seed)
    V = rng.integers(-2, 3, size=(60, 3)).astype(np.float64) * 0.5
    V[rng.random(60) < 0.2] *= -1.0  # some zeros become -0.0
    F = rng.integers(0, 60, size=(200 + 40 * seed, 3))
    try:
        clean_mesh(V, F)
    except InputError as error:
        with pytest.raises(InputError, match=str(error)):
            clean_device_mesh(*device_arrays(*on_device(V, F, device)))
        return
    record = assert_same_cleanup(V, F, device)
    assert record.merged_vertices and record.degenerate_faces
