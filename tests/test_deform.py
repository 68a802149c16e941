"""bind / deform (warpcage/deform.py), the ``warpcage deform`` command and the simulation example."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import warp as wp

import warpcage
from warpcage.cli import main
from warpcage.data import bundled_model
from warpcage.kernels.coordinates import deform_point_mvc
from conftest import TEST_DEVICE

REPO = Path(__file__).resolve().parents[1]
METHODS = ("mvc", "green")


@pytest.fixture(scope="module")
def spot():
    """The bundled Spot (2930 vertices) and a valid cage of about 100 vertices around it."""
    V, F = warpcage.load_mesh(bundled_model())
    with wp.ScopedDevice(TEST_DEVICE):
        result = warpcage.generate_cage(V, F, vertices=100, device=TEST_DEVICE)
    assert result.valid
    cage_V, cage_F = result.numpy()
    return V, F, cage_V, cage_F


@pytest.fixture(scope="module")
def bindings(spot, device):
    V, _, cage_V, cage_F = spot
    return {m: warpcage.bind(V, cage_V, cage_F, method=m, device=device, precision="float64") for m in METHODS}


def diagonal(V):
    return float(np.linalg.norm(V.max(0) - V.min(0)))


def rotation(axis, angle):
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


@pytest.mark.every_device
@pytest.mark.parametrize("method", METHODS)
def test_rest_cage_gives_back_the_model(spot, bindings, method):
    V, _, cage_V, _ = spot
    moved = warpcage.deform(bindings[method], cage_V)
    assert moved.dtype == np.float64 and moved.shape == V.shape
    assert np.abs(moved - V).max() < 1e-10 * diagonal(V)


@pytest.mark.every_device
@pytest.mark.parametrize("method", METHODS)
def test_similarity_moves_the_model_alike(spot, bindings, method):
    V, _, cage_V, _ = spot
    R, t = 1.7 * rotation([1, 2, 3], 0.8), np.array([0.3, -2.0, 5.0])
    moved = warpcage.deform(bindings[method], cage_V @ R.T + t)
    assert np.abs(moved - (V @ R.T + t)).max() < 1e-9 * diagonal(V)


@pytest.mark.every_device
def test_affine_map_exact_for_mvc_only(spot, bindings):
    V, _, cage_V, _ = spot
    A, t = np.array([[1.3, 0.4, 0.0], [-0.2, 0.7, 0.5], [0.1, 0.0, 1.6]]), np.array([1.0, 2.0, 3.0])
    mvc = warpcage.deform(bindings["mvc"], cage_V @ A.T + t)
    assert np.abs(mvc - (V @ A.T + t)).max() < 1e-9 * diagonal(V)
    green = warpcage.deform(bindings["green"], cage_V @ A.T + t)  # conformal: shears are not followed
    assert np.abs(green - (V @ A.T + t)).max() > 1e-3 * diagonal(V)


@pytest.mark.every_device
def test_partition_of_unity_and_memory(spot, bindings):
    V, _, cage_V, cage_F = spot
    for method, binding in bindings.items():
        assert np.abs(binding.weights.numpy().sum(1) - 1).max() < 1e-12
        expected = len(V) * len(cage_V) * 8 + len(cage_F) * 12
        if method == "green":
            expected += len(V) * len(cage_F) * 8 + len(cage_F) * 32
        assert binding.nbytes == expected
        assert (binding.num_points, binding.num_cage_vertices, binding.num_cage_faces) == (
            len(V), len(cage_V), len(cage_F)
        )


@pytest.mark.every_device
@pytest.mark.parametrize("method", METHODS)
def test_chunked_bind_equals_one_chunk(spot, bindings, method, device):
    V, _, cage_V, cage_F = spot
    chunked = warpcage.bind(V[:700], cage_V, cage_F, method=method, device=device, chunk_size=97, precision="float64")
    whole = bindings[method]
    np.testing.assert_array_equal(chunked.weights.numpy(), whole.weights.numpy()[:700])
    if method == "green":
        np.testing.assert_array_equal(chunked.face_weights.numpy(), whole.face_weights.numpy()[:700])


@pytest.mark.every_device
def test_numpy_and_warp_inputs_and_outputs(spot, bindings, device):
    V, _, cage_V, _ = spot
    binding = bindings["green"]
    new_cage = cage_V * 1.1
    expected = warpcage.deform(binding, new_cage)
    as32 = warpcage.deform(binding, new_cage, dtype=np.float32)
    assert isinstance(as32, np.ndarray) and as32.dtype == np.float32
    np.testing.assert_allclose(as32, expected, atol=1e-6)
    for cage_dtype in (wp.vec3, wp.vec3d):
        cage = wp.array(new_cage, dtype=cage_dtype, device=device)
        out = warpcage.deform(binding, cage)
        assert isinstance(out, wp.array) and out.dtype == cage_dtype and str(out.device) == binding.device
        np.testing.assert_allclose(out.numpy(), expected, atol=1e-5 if cage_dtype is wp.vec3 else 1e-12)
        for out_dtype in (wp.vec3, wp.vec3d):
            target = wp.empty(len(V), dtype=out_dtype, device=device)
            assert warpcage.deform(binding, cage, out=target) is target
            np.testing.assert_allclose(target.numpy(), expected, atol=1e-5)


@pytest.mark.every_device
def test_bad_deform_inputs(spot, bindings, device):
    _, _, cage_V, _ = spot
    binding = bindings["mvc"]
    with pytest.raises(warpcage.InputError, match="deformed cage"):
        warpcage.deform(binding, cage_V[:-1])
    with pytest.raises(warpcage.InputError, match="dtype"):
        warpcage.deform(binding, cage_V, dtype=np.int32)
    with pytest.raises(warpcage.InputError, match="out"):
        warpcage.deform(binding, cage_V, out=wp.empty(3, dtype=wp.vec3, device=device))


@pytest.mark.every_device
def test_outside_points_raise_unless_allowed(spot, device):
    V, _, cage_V, cage_F = spot
    points = np.concatenate([V[:50], V[:3] * 1.5])  # Spot is about centred at the origin
    with pytest.raises(warpcage.InputError, match="3 of 53 model points lie outside"):
        warpcage.bind(points, cage_V, cage_F, device=device)
    binding = warpcage.bind(points, cage_V, cage_F, device=device, outside="allow", precision="float64")
    assert binding.outside.tolist() == [50, 51, 52]
    moved = warpcage.deform(binding, cage_V + 1.0)  # mvc extends outside, with linear precision
    np.testing.assert_allclose(moved, points + 1.0, atol=1e-8 * diagonal(V))


@pytest.mark.every_device
def test_bad_cages_and_options(spot, device):
    V, _, cage_V, cage_F = spot
    with pytest.raises(warpcage.InputError, match="closed"):
        warpcage.bind(V, cage_V, cage_F[1:], device=device)
    with pytest.raises(warpcage.InputError, match="unknown method"):
        warpcage.bind(V, cage_V, cage_F, method="harmonic", device=device)
    with pytest.raises(warpcage.InputError, match="chunk_size"):
        warpcage.bind(V, cage_V, cage_F, chunk_size=0, device=device)
    inward = warpcage.bind(V[:100], cage_V, cage_F[:, ::-1], method="green", device=device, precision="float64")
    np.testing.assert_allclose(warpcage.deform(inward, cage_V * 2), V[:100] * 2, atol=1e-9)


@pytest.mark.every_device
def test_wp_func_helper_in_a_user_kernel(spot, bindings, device):
    """A user's kernel calls deform_point_mvc and adds its own displacement, all on the device."""
    _, _, cage_V, _ = spot
    binding = bindings["mvc"]

    @wp.kernel
    def lifted(weights: wp.array2d(dtype=wp.float64), cage: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.vec3)):
        i = wp.tid()
        p = deform_point_mvc(weights, i, cage)
        out[i] = wp.vec3(float(p[0]), float(p[1]) + 1.0, float(p[2]))

    cage = wp.array(cage_V, dtype=wp.vec3, device=device)
    out = wp.empty(binding.num_points, dtype=wp.vec3, device=device)
    wp.launch(lifted, dim=binding.num_points, inputs=[binding.weights, cage], outputs=[out], device=device)
    np.testing.assert_allclose(out.numpy(), warpcage.deform(binding, cage_V + [0, 1, 0]), atol=1e-5)


@pytest.mark.every_device
def test_deform_in_a_cuda_graph(spot, bindings, device):
    if not wp.get_device(device).is_cuda:
        pytest.skip("CUDA graphs need a CUDA device")
    _, _, cage_V, _ = spot
    binding = bindings["green"]
    cage = wp.array(cage_V, dtype=wp.vec3, device=device)
    out = wp.empty(binding.num_points, dtype=wp.vec3, device=device)
    warpcage.deform(binding, cage, out=out)  # loads the module before the capture
    with wp.ScopedCapture(device=device) as capture:
        warpcage.deform(binding, cage, out=out)
    cage.assign(wp.array(cage_V * 2, dtype=wp.vec3, device=device))
    wp.capture_launch(capture.graph)
    np.testing.assert_allclose(out.numpy(), warpcage.deform(binding, cage_V * 2), atol=1e-4)


def test_cli_deform(spot, tmp_path, capsys):
    V, F, cage_V, cage_F = spot
    model, cage, moved, out = (tmp_path / name for name in ("model.ply", "cage.obj", "moved.obj", "out.ply"))
    warpcage.save_mesh(model, V, F)
    warpcage.save_mesh(cage, cage_V, cage_F)
    R = rotation([0, 1, 0], 0.5)
    warpcage.save_mesh(moved, cage_V @ R.T, cage_F)
    assert main(["deform", str(model), str(cage), str(moved), "-o", str(out), "--method", "green",
                 "--device", TEST_DEVICE]) == 0
    out_V, _ = warpcage.load_mesh(out)
    np.testing.assert_allclose(out_V, V @ R.T, atol=1e-6 * diagonal(V))  # float32 weights by default
    assert "wrote" in capsys.readouterr().out


def test_cli_deform_mismatched_cage_exits_2(spot, tmp_path, capsys):
    V, F, cage_V, cage_F = spot
    model, cage, other, out = (tmp_path / name for name in ("model.ply", "cage.ply", "other.ply", "out.ply"))
    warpcage.save_mesh(model, V, F)
    warpcage.save_mesh(cage, cage_V, cage_F)
    small = warpcage.generate_cage(V, F, vertices=40, device=TEST_DEVICE)
    warpcage.save_mesh(other, *small.numpy())
    assert main(["deform", str(model), str(cage), str(other), "-o", str(out), "--device", TEST_DEVICE]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and "must have the vertices and faces of the cage" in error
    assert not out.exists()


def test_cli_deform_outside_model_exits_2(spot, tmp_path, capsys):
    V, F, cage_V, cage_F = spot
    model, cage, out = (tmp_path / name for name in ("model.ply", "cage.ply", "out.ply"))
    warpcage.save_mesh(model, V * 3, F)
    warpcage.save_mesh(cage, cage_V, cage_F)
    assert main(["deform", str(model), str(cage), str(cage), "-o", str(out), "--device", TEST_DEVICE]) == 2
    assert "outside the cage" in capsys.readouterr().err
    assert main(["deform", str(model), str(cage), str(cage), "-o", str(out), "--device", TEST_DEVICE,
                 "--allow-outside"]) == 0
    assert out.exists()


def test_simulation_example_writes_frames(tmp_path):
    spec = importlib.util.spec_from_file_location("cage_simulation", REPO / "examples" / "cage_simulation.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    sheet = tmp_path / "sheet.png"
    frames = example.main(["--frames", "3", "--size", "64", "--cage-vertices", "60", "--steps", "20",
                           "--out-dir", str(tmp_path), "--sheet", str(sheet), "--device", TEST_DEVICE])
    assert len(frames) == 3 and sheet.exists()
    for path in frames + [sheet]:
        assert Path(path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# float32 by default, progress, saved bindings, the deformed cage's check
# --------------------------------------------------------------------------------------------


@pytest.mark.every_device
@pytest.mark.parametrize("method", METHODS)
def test_float32_default_halves_memory_and_deforms_alike(spot, bindings, method, device):
    V, _, cage_V, _ = spot
    binding = warpcage.bind(V, cage_V, spot[3], method=method, device=device)
    assert binding.precision == "float32" and binding.weights.dtype == wp.float32
    assert binding.nbytes < 0.55 * bindings[method].nbytes
    moved = cage_V + 0.05 * diagonal(V) * np.sin(3 * cage_V / diagonal(V))
    error = np.abs(warpcage.deform(binding, moved) - warpcage.deform(bindings[method], moved)).max()
    assert error < 1e-6 * diagonal(V)


def test_progress_is_reported_per_chunk(spot, monkeypatch):
    V, _, cage_V, cage_F = spot
    monkeypatch.setattr(warpcage.weights, "PROGRESS_AFTER", 0.0)
    lines = []
    warpcage.bind(V, cage_V, cage_F, chunk_size=1000, progress=lines.append, device=TEST_DEVICE)
    assert lines == [f"bind: {k} of {len(V)} points ({100 * k // len(V)}%)" + line.split(")", 1)[1]
                     for k, line in zip((1000, 2000, len(V)), lines)]
    with pytest.raises(warpcage.InputError, match="progress"):
        warpcage.bind(V, cage_V, cage_F, progress="yes", device=TEST_DEVICE)


@pytest.mark.parametrize("method,precision", [("mvc", "float32"), ("green", "float64")])
def test_binding_saved_and_loaded(spot, tmp_path, method, precision):
    V, _, cage_V, cage_F = spot
    binding = warpcage.bind(V, cage_V, cage_F, method=method, precision=precision, device=TEST_DEVICE)
    path = tmp_path / "spot.npz"
    binding.save(path)
    loaded = warpcage.Binding.load(path, cage_V, cage_F, device=TEST_DEVICE)
    assert (loaded.method, loaded.precision, loaded.on_cage) == (method, precision, binding.on_cage)
    np.testing.assert_array_equal(loaded.weights.numpy(), binding.weights.numpy())
    moved = cage_V @ rotation([1, 0, 1], 0.3).T * 1.2
    np.testing.assert_array_equal(warpcage.deform(loaded, moved), warpcage.deform(binding, moved))
    assert [p.name for p in tmp_path.iterdir()] == ["spot.npz"]  # no temporary left


def test_loading_a_binding_of_another_cage_is_one_line(spot, tmp_path):
    V, F, cage_V, cage_F = spot
    path = tmp_path / "spot.npz"
    warpcage.bind(V[:100], cage_V, cage_F, device=TEST_DEVICE).save(path)
    for other_V, other_F, words in ((cage_V, cage_F[:-2], "was bound to a cage of"),
                                    (cage_V * 1.01, cage_F, "another rest pose"),
                                    (cage_V, cage_F[:, [1, 2, 0]], "other faces")):
        with pytest.raises(warpcage.InputError, match=words) as error:
            warpcage.Binding.load(path, other_V, other_F)
        assert len(str(error.value).splitlines()) == 1
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(warpcage.InputError, match="not a readable"):
        warpcage.Binding.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", weights=np.zeros(3))
    with pytest.raises(warpcage.InputError, match="not a warpcage binding"):
        warpcage.Binding.load(tmp_path / "other.npz")
    with pytest.raises(warpcage.InputError, match="no binding file"):
        warpcage.Binding.load(tmp_path / "missing.npz")
    with pytest.raises(warpcage.InputError, match=".npz"):
        warpcage.bind(V[:10], cage_V, cage_F, device=TEST_DEVICE).save(tmp_path / "spot.bin")


def test_check_of_deformed_cages(spot):
    from warpcage.deform import check_deformed_cage

    V, _, cage_V, cage_F = spot
    binding = warpcage.bind(V[:10], cage_V, cage_F, device=TEST_DEVICE)
    for similar in (cage_V, cage_V @ rotation([1, 2, 3], 2.0).T * 3.0 + 1.0):
        check = check_deformed_cage(binding, similar)
        assert check.ok and check.problems == "" and check.volume_ratio > 0
    mirrored = check_deformed_cage(binding, cage_V * [-1.0, 1.0, 1.0])  # inside out
    assert len(mirrored.inverted_faces) == len(cage_F) and mirrored.volume_ratio < 0
    assert len(mirrored.self_intersecting_faces) == 0
    # drag one vertex through the cage and out of the other side
    centre = cage_V.mean(0)
    folded = cage_V.copy()
    k = int(np.argmax(cage_V[:, 0]))
    folded[k] = centre + 2.5 * (centre - cage_V[k])
    check = check_deformed_cage(binding, folded)
    around = np.flatnonzero((binding.cage_F.numpy() == k).any(1))
    assert not check.ok and set(around) & set(check.self_intersecting_faces)  # the spike crosses the far side
    assert 0 < len(check.inverted_faces) < len(cage_F) // 4  # faces the spike overlaps, not the whole cage
    assert "inverted face" in check.problems and "self-intersecting faces" in check.problems
    with pytest.raises(warpcage.InputError, match="deformed cage"):
        check_deformed_cage(binding, cage_V[:-1])


def test_cli_deform_saves_then_loads_the_binding(spot, tmp_path, capsys):
    V, F, cage_V, cage_F = spot
    names = ("model.ply", "cage.ply", "moved.ply", "out.ply", "again.ply")
    model, cage, moved, out, again = (tmp_path / n for n in names)
    binding = tmp_path / "model.npz"
    warpcage.save_mesh(model, V, F)
    warpcage.save_mesh(cage, cage_V, cage_F)
    warpcage.save_mesh(moved, cage_V * 1.5, cage_F)
    args = ["deform", str(model), str(cage), str(moved), "--binding", str(binding), "--device", TEST_DEVICE]
    assert main([*args, "-o", str(out), "--method", "green"]) == 0
    assert binding.exists() and "float32 weights on" in capsys.readouterr().out
    assert main([*args, "-o", str(again)]) == 0  # the method comes from the file
    assert "loaded from model.npz" in capsys.readouterr().out
    np.testing.assert_array_equal(warpcage.load_mesh(again)[0], warpcage.load_mesh(out)[0])
    assert main([*args, "-o", str(again), "--method", "mvc"]) == 2
    assert "holds green coordinates, not mvc" in capsys.readouterr().err
    warpcage.save_mesh(cage, cage_V * 1.1, cage_F)  # another rest cage
    assert main([*args, "-o", str(tmp_path / "x.ply")]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and "another rest pose" in error and not (tmp_path / "x.ply").exists()


def test_cli_deform_names_a_folded_cage(spot, tmp_path, capsys):
    V, F, cage_V, cage_F = spot
    model, cage, moved, out = (tmp_path / n for n in ("model.ply", "cage.ply", "moved.ply", "out.ply"))
    warpcage.save_mesh(model, V, F)
    warpcage.save_mesh(cage, cage_V, cage_F)
    warpcage.save_mesh(moved, cage_V * [-1.0, 1.0, 1.0], cage_F)
    assert main(["deform", str(model), str(cage), str(moved), "-o", str(out), "--device", TEST_DEVICE]) == 0
    assert f"the deformed cage has {len(cage_F)} inverted faces" in capsys.readouterr().out
