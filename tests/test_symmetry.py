"""Symmetric cages (``symmetry=``, ``--symmetry``): the planes and mirror images of
:mod:`warpcage.symmetry`, the check that catches a cage that is not its own mirror image, and
cages of exactly, nearly and not symmetric models, each verified by the pipeline and by the
independent audit, around the model and around its mirror image."""

from __future__ import annotations

import json

import numpy as np
import pytest
import warp as wp

import warpcage
import warpcage.symmetric
from commands import run_command
from conftest import TEST_DEVICE
from synthetic import box, icosphere, perturbed_sphere, symmetric_blob
from warpcage.audit import audit_cage
from warpcage.data import bundled_model
from warpcage.device import device_mesh
from warpcage.geometry import bbox_diagonal, signed_volume
from warpcage.mesh import InputError
from warpcage.options import CAGE_SYMMETRY_TOLERANCE
from warpcage.symmetry import Plane, check_symmetry, find_plane, mirror_mesh, mirrored_halves

pytest.importorskip("pymeshlab", reason="the cages of these tests are decimated, and audited, with pymeshlab")

ASYMMETRIC = perturbed_sphere(5, amplitude=0.4)  # 3.2% of its diagonal from its mirror image about its best plane


def _independent_symmetry_error(V: np.ndarray, F: np.ndarray, plane: Plane) -> tuple[float, bool]:
    """Brute force, apart from :func:`check_symmetry`: the largest distance from a mirrored vertex
    to its nearest vertex (of the diagonal), and whether every mirrored face (winding reversed) is a face."""
    mirrored = plane.mirror(V)
    gaps = np.linalg.norm(mirrored[:, None, :] - V[None, :, :], axis=2)
    nearest = gaps.argmin(axis=1)
    error = float(gaps.min(axis=1).max() / bbox_diagonal(V))
    faces = {tuple(np.roll(f, -int(np.argmin(f)))) for f in F.tolist()}
    mirrored_faces = nearest[F][:, ::-1]
    every = all(tuple(np.roll(f, -int(np.argmin(f)))) in faces for f in mirrored_faces.tolist())
    return error, every


def _assert_symmetric_cage(result, V, F, plane_axis=None):
    """A valid cage, symmetric by both checks, that the audit passes around the model and around
    its mirror image."""
    assert result.valid, result.report.status
    assert result.symmetry is not None and result.symmetry.symmetric
    record = result.report.symmetry
    assert record["symmetric"] and record["cage"]["max_error"] <= CAGE_SYMMETRY_TOLERANCE
    plane = Plane(np.asarray(record["plane"]["normal"]), record["plane"]["offset"], record["plane"]["axis"])
    if plane_axis is not None:
        assert plane.axis == plane_axis
    cage_V, cage_F = result.numpy()
    error, every = _independent_symmetry_error(cage_V, cage_F, plane)
    assert error <= CAGE_SYMMETRY_TOLERANCE and every
    assert audit_cage(cage_V, cage_F, V, F)["valid"]
    assert audit_cage(cage_V, cage_F, *mirror_mesh(V, F, plane))["valid"]
    return plane


# --- planes and mirror images -------------------------------------------------------------------


def test_a_mirror_mesh_is_outward_and_mirrors_back():
    V, F = perturbed_sphere(1, subdivisions=2)
    plane = Plane.make([1.0, 2.0, -0.5], 0.3)
    mV, mF = mirror_mesh(V, F, plane)
    assert signed_volume(mV, mF) == pytest.approx(signed_volume(V, F))  # winding reversed: still outward
    np.testing.assert_allclose(plane.mirror(mV), V, atol=1e-12)
    assert np.allclose(plane.distance(mV), -plane.distance(V))
    axis = Plane.through_box_centre(V + 5.0, "y")
    assert axis.axis == "y" and axis.offset == pytest.approx(5.0 + 0.5 * (V[:, 1].min() + V[:, 1].max()))
    assert np.array_equal(axis.mirror(V)[:, [0, 2]], V[:, [0, 2]])  # an axis mirror changes one coordinate


def test_halves_of_a_closed_mesh_make_a_closed_symmetric_mesh():
    V, F = perturbed_sphere(2, subdivisions=3)
    plane = Plane.make([0.3, 1.0, 0.2], 0.05)
    for side in (1, -1):
        hV, hF = mirrored_halves(V, F, plane, side)
        assert audit_cage(hV, hF, *box((-0.1, -0.1, -0.1), (0.1, 0.1, 0.1)))["watertight"]
        assert check_symmetry(hV, hF, plane, 1e-9).symmetric
        assert (side * plane.distance(hV[:len(hV) // 2]) >= -1e-12).all()  # the kept half comes first


def test_the_check_catches_a_cage_that_is_not_its_mirror_image():
    V, F = symmetric_blob(3, subdivisions=2)
    plane = Plane.through_box_centre(V, "x")
    assert check_symmetry(V, F, plane, CAGE_SYMMETRY_TOLERANCE).symmetric
    moved = V.copy()
    moved[7] += 1e-3 * bbox_diagonal(V)  # one vertex off its mirror image
    broken = check_symmetry(moved, F, plane, CAGE_SYMMETRY_TOLERANCE)
    assert not broken.symmetric and broken.max_error > CAGE_SYMMETRY_TOLERANCE
    tiny = V.copy()
    tiny[7] += 0.1 * CAGE_SYMMETRY_TOLERANCE * bbox_diagonal(V)  # within the tolerance: still symmetric
    assert check_symmetry(tiny, F, plane, CAGE_SYMMETRY_TOLERANCE).symmetric
    flipped = F.copy()
    flipped[[0, 1]] = flipped[[1, 0]]  # the same faces listed in another order: still symmetric
    assert check_symmetry(V, flipped, plane, CAGE_SYMMETRY_TOLERANCE).symmetric
    edge = F[0, :2]  # one edge split at its midpoint: the mirror image of the midpoint is no vertex
    split_V = np.concatenate([V, V[edge].mean(axis=0, keepdims=True)])
    split = check_symmetry(split_V, _split_edge(F, edge, len(V)), plane, CAGE_SYMMETRY_TOLERANCE)
    assert not split.symmetric and split.unmatched_faces >= 2
    assert not check_symmetry(V, F, Plane.through_box_centre(V, "y"), CAGE_SYMMETRY_TOLERANCE).symmetric


def _split_edge(F: np.ndarray, edge: np.ndarray, new: int) -> np.ndarray:
    """``F`` with the edge ``edge`` split at the vertex ``new`` (both faces of the edge in two)."""
    out = []
    a, b = int(edge[0]), int(edge[1])
    for f in F.tolist():
        if a in f and b in f:
            for k in range(3):
                u, v = f[k], f[(k + 1) % 3]
                if {u, v} == {a, b}:
                    w = f[(k + 2) % 3]
                    out += [[u, new, w], [new, v, w]]
        else:
            out.append(f)
    return np.asarray(out)


def test_the_plane_of_best_symmetry_is_found_axis_or_not():
    V, F = symmetric_blob(4)
    with wp.ScopedDevice(TEST_DEVICE):
        plane, error, candidates = find_plane(device_mesh(V, F), V, F)
    assert plane.axis == "x" and plane.offset == pytest.approx(0.3, abs=1e-9) and error < 1e-6
    assert len(candidates) == 6
    angle = 0.4  # the same blob turned about z and y: its plane is no axis plane
    turn = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    turn = turn @ np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]])
    W = V @ turn.T
    with wp.ScopedDevice(TEST_DEVICE):
        plane, error, _ = find_plane(device_mesh(W, F), W, F)
    assert plane.axis is None and error < 1e-4
    assert abs(plane.normal @ (turn @ [1.0, 0.0, 0.0])) == pytest.approx(1.0, abs=1e-6)
    with wp.ScopedDevice(TEST_DEVICE):
        _, error, _ = find_plane(device_mesh(*ASYMMETRIC), *ASYMMETRIC)
    assert error > 0.02


# --- cages -----------------------------------------------------------------------------------


def test_an_exactly_symmetric_model_gets_its_own_cage_halved():
    V, F = symmetric_blob(1)
    ordinary = warpcage.generate_cage(V, F, vertices=150, device=TEST_DEVICE)
    result = warpcage.generate_cage(V, F, vertices=150, device=TEST_DEVICE, symmetry="x")
    _assert_symmetric_cage(result, V, F, plane_axis="x")
    assert result.report.symmetry["around"] == "model"
    assert result.report.options["symmetry"] == "x"
    assert result.report.distances["model_to_cage_max"] <= 1.25 * ordinary.report.distances["model_to_cage_max"]
    assert "symmetric about the plane x = 0.3" in result.report.summary()
    json.loads(result.report.to_json())  # plain JSON types throughout


def test_auto_finds_the_plane_of_a_turned_symmetric_model():
    V, F = symmetric_blob(5, subdivisions=3)
    turn = np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
    V = V @ turn.T
    result = warpcage.generate_cage(V, F, vertices=150, device=TEST_DEVICE, symmetry="auto")
    plane = _assert_symmetric_cage(result, V, F)
    assert plane.axis is None and abs(plane.normal @ (turn @ [1.0, 0.0, 0.0])) == pytest.approx(1.0, abs=1e-6)


def test_a_mirrored_pair_of_models_gets_a_symmetric_cage():
    V, F = perturbed_sphere(6, subdivisions=3)
    plane = Plane(np.eye(3)[0], 1.5, "x")  # the sphere lies at x < 1.5: the pair stands apart
    mV, mF = mirror_mesh(V, F, plane)
    pair_V, pair_F = np.concatenate([V, mV]), np.concatenate([F, mF + len(V)])
    result = warpcage.generate_cage(pair_V, pair_F, vertices=200, device=TEST_DEVICE, symmetry="auto")
    found = _assert_symmetric_cage(result, pair_V, pair_F, plane_axis="x")
    assert found.offset == pytest.approx(1.5, abs=1e-9)


def test_a_nearly_symmetric_model_gets_a_cage_around_it_and_its_mirror_image():
    V, F = symmetric_blob(2)
    noisy = V + np.random.default_rng(0).normal(scale=1e-3 * bbox_diagonal(V), size=V.shape)
    result = warpcage.generate_cage(noisy, F, vertices=150, device=TEST_DEVICE, symmetry="auto")
    _assert_symmetric_cage(result, noisy, F, plane_axis="x")
    record = result.report.symmetry
    assert 0 < record["model_error"] <= record["tolerance"] and record["around"] == "model and its mirror image"


def test_an_axis_asked_of_an_asymmetric_model_encloses_it_and_its_mirror_image():
    V, F = perturbed_sphere(3)
    result = warpcage.generate_cage(V, F, vertices=150, device=TEST_DEVICE, symmetry="x")
    if not result.valid:  # allowed, where the report says so
        assert result.report.status.startswith("no valid symmetric cage") and not result.report.valid
        return
    _assert_symmetric_cage(result, V, F, plane_axis="x")
    assert not result.report.symmetry["model_symmetric"]


def test_auto_on_an_asymmetric_model_makes_the_ordinary_cage_and_says_so():
    V, F = ASYMMETRIC
    lines = []
    result = warpcage.generate_cage(V, F, vertices=150, device=TEST_DEVICE, symmetry="auto", progress=lines.append)
    ordinary = warpcage.generate_cage(V, F, vertices=150, device=TEST_DEVICE)
    assert result.valid and result.symmetry is None
    assert not result.report.symmetry["symmetric"] and not result.report.symmetry["model_symmetric"]
    assert result.report.symmetry["model_error"] > result.report.symmetry["tolerance"]
    np.testing.assert_array_equal(result.numpy()[1], ordinary.numpy()[1])  # the same cage
    said = [line for line in result.report.summary().splitlines() if "not symmetric" in line]
    assert len(said) == 1 and "an ordinary cage" in said[0]
    assert any("not symmetric" in line for line in lines)


def test_a_symmetric_cage_that_fails_its_checks_is_not_valid(monkeypatch):
    """Never an invalid or asymmetric cage returned as a valid symmetric one."""
    real = warpcage.symmetric.verify_cage

    def failing(*args, **kwargs):
        check = real(*args, **kwargs)
        check.counts["self_intersections"] = 1
        check.valid = False
        return check

    monkeypatch.setattr(warpcage.symmetric, "verify_cage", failing)
    V, F = symmetric_blob(1, subdivisions=2)
    result = warpcage.generate_cage(V, F, vertices=60, device=TEST_DEVICE, symmetry="x")
    assert not result.valid and not result.report.valid
    assert result.report.status.startswith("no valid symmetric cage")
    assert "NO valid symmetric cage" in result.report.summary()


def test_a_model_on_the_device_gets_device_arrays_back():
    V, F = symmetric_blob(1, subdivisions=2)
    points = wp.array(V, dtype=wp.vec3d, device=TEST_DEVICE)
    tris = wp.array(F.astype(np.int32).reshape(-1), dtype=wp.int32, device=TEST_DEVICE)
    result = warpcage.generate_cage(points, tris, vertices=60, device=TEST_DEVICE, symmetry="x")
    assert isinstance(result.V, wp.array) and isinstance(result.F, wp.array)
    _assert_symmetric_cage(result, V, F, plane_axis="x")


# --- real models ------------------------------------------------------------------------------


def test_spot_is_symmetric_and_gets_a_symmetric_cage():
    V, F = warpcage.load_mesh(bundled_model())
    result = warpcage.generate_cage(V, F, vertices=200, device=TEST_DEVICE, symmetry="auto")
    _assert_symmetric_cage(result, V, F, plane_axis="x")


def test_a_symmetrized_bunny_gets_a_symmetric_cage(models_dir):
    V, F = warpcage.load_mesh(models_dir / "bunny.ply")
    V, F = mirrored_halves(V, F, Plane.through_box_centre(V, "x"))  # clipped at its mid-plane, mirrored
    ordinary = warpcage.generate_cage(V, F, vertices=300, device=TEST_DEVICE)
    result = warpcage.generate_cage(V, F, vertices=300, device=TEST_DEVICE, symmetry="auto")
    _assert_symmetric_cage(result, V, F, plane_axis="x")
    assert result.report.distances["model_to_cage_max"] <= 1.25 * ordinary.report.distances["model_to_cage_max"]


def test_the_hand_is_not_symmetric(models_dir):
    V, F = warpcage.load_mesh(models_dir / "hand_smpl.ply")
    result = warpcage.generate_cage(V, F, vertices=200, device=TEST_DEVICE, symmetry="auto")
    assert result.valid and result.symmetry is None and not result.report.symmetry["model_symmetric"]


# --- bad values -------------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["w", "X", "", None, 1, ["x"]])
def test_bad_symmetry_values_are_one_line_input_errors(value):
    V, F = icosphere(1)
    with pytest.raises(InputError, match="unknown symmetry") as caught:
        warpcage.generate_cage(V, F, vertices=20, device=TEST_DEVICE, symmetry=value)
    assert "\n" not in str(caught.value)


def test_symmetry_makes_one_cage_of_one_size():
    V, F = icosphere(2)
    for extra in ({"vertices": [100, 40]}, {"max_distance": "5%"}):
        with pytest.raises(InputError, match="symmetry makes one cage of one size"):
            warpcage.generate_cage(V, F, device=TEST_DEVICE, symmetry="x", **extra)


@pytest.mark.parametrize("argv, words", [
    (["--symmetry", "w"], "invalid choice: 'w'"),
    (["--symmetry", "xy"], "invalid choice: 'xy'"),
    (["--symmetry"], "expected one argument"),
    (["--symmetry", "x", "--vertices", "100,40"], "symmetry makes one cage of one size"),
])
def test_bad_command_lines_exit_2_with_one_error_line(capsys, tmp_path, argv, words):
    code, out, err = run_command(capsys, "generate", bundled_model(), "-o", str(tmp_path / "cage_{level}.obj"),
                                 "--device", TEST_DEVICE, "-q", *argv)
    errors = [line for line in err.strip().splitlines() if "error:" in line]
    assert code == 2 and len(errors) == 1 and words in errors[0] and "Traceback" not in err
    assert err.strip().splitlines()[-1] == errors[0]
    assert not list(tmp_path.iterdir())  # nothing written


def test_the_command_line_writes_a_symmetric_cage_and_reports_it(capsys, tmp_path):
    out_path, report_path = tmp_path / "cage.obj", tmp_path / "report.json"
    code, out, _ = run_command(capsys, "generate", bundled_model(), "-o", str(out_path), "--vertices", "150",
                               "--symmetry", "x", "--device", TEST_DEVICE, "--report", str(report_path))
    assert code == 0 and "symmetric about the plane x = 0" in out
    report = json.loads(report_path.read_text())
    assert report["symmetry"]["symmetric"] and report["options"]["symmetry"] == "x"
    V, F = warpcage.load_mesh(out_path)
    error, every = _independent_symmetry_error(V, F, Plane(np.eye(3)[0], report["symmetry"]["plane"]["offset"], "x"))
    assert error <= CAGE_SYMMETRY_TOLERANCE and every
