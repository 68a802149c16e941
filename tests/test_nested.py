"""Nested cages (:mod:`warpcage.nested`) and deformation through them (:mod:`warpcage.hierarchy`):
every level a valid cage of the level inside it by the independent audit, the command line's files
and errors, and the model moved by the coarsest cage."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import trimesh
import warp as wp

import warpcage
from commands import error_line, run_command
from conftest import TEST_DEVICE
from snapshots import folder_snapshot
from synthetic import perturbed_sphere
from warpcage import cli
from warpcage.audit import audit_cage
from warpcage.data import bundled_model
from warpcage.hierarchy import bind_hierarchy, deform_hierarchy
from warpcage.mesh import InputError, load_mesh
from warpcage.nested import NestedCages

pytest.importorskip("pymeshlab", reason="the cages of these tests are decimated, and audited, with pymeshlab")

SIZES = [600, 200, 60]


@pytest.fixture(scope="module")
def spot():
    return load_mesh(bundled_model())


@pytest.fixture(scope="module")
def spot_levels(spot):
    return warpcage.generate_cage(*spot, vertices=SIZES, device=TEST_DEVICE)


@pytest.fixture
def blob(tmp_path) -> str:
    V, F = perturbed_sphere(1, subdivisions=3)  # 642 vertices
    path = tmp_path / "model.ply"
    trimesh.Trimesh(V, F, process=False).export(path)
    return str(path)


def hausdorff(inner, outer) -> dict:
    """Distances from the vertices of ``inner`` to the surface of ``outer`` (``max``, ``mean``), by
    pymeshlab (vcglib), not the pipeline's queries."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    for V, F in (inner, outer):
        ms.add_mesh(pymeshlab.Mesh(np.asarray(V, np.float64), np.asarray(F, np.int32)))
    return ms.get_hausdorff_distance(sampledmesh=0, targetmesh=1, samplevert=True, sampleedge=False,
                                     sampleface=False, samplenum=len(inner[0]))


def test_every_level_is_an_audited_cage_of_the_level_inside_it(spot, spot_levels):
    levels = spot_levels
    assert isinstance(levels, NestedCages) and levels.valid and len(levels.levels) == 3
    inner = spot
    faces = []
    for level, (V, F) in zip(levels.levels, levels.numpy()):
        assert level.valid
        audit = audit_cage(V, F, *inner)
        assert audit["valid"], audit
        assert audit_cage(V, F, *spot)["valid"]  # and so it encloses the model, without touching it
        faces.append(len(F))
        inner = (V, F)
    assert faces == sorted(faces, reverse=True) and len(set(faces)) == 3


def test_the_tightness_of_each_level_is_measured_against_the_level_inside_and_the_model(spot, spot_levels):
    diag = float(np.linalg.norm(np.ptp(spot[0], axis=0)))
    inner = spot
    for tight, (V, F) in zip(spot_levels.tightness, spot_levels.numpy()):
        to_inner, to_model = hausdorff(inner, (V, F)), hausdorff(spot, (V, F))
        assert tight.to_inner_max == pytest.approx(to_inner["max"] / diag, rel=1e-3)
        assert tight.to_inner_mean == pytest.approx(to_inner["mean"] / diag, rel=1e-3)
        assert tight.to_model_max == pytest.approx(to_model["max"] / diag, rel=1e-3)
        assert tight.to_model_mean == pytest.approx(to_model["mean"] / diag, rel=1e-3)
        volume = trimesh.Trimesh(V, F, process=False).volume
        assert tight.inner_volume_ratio == pytest.approx(volume / trimesh.Trimesh(*inner, process=False).volume)
        assert tight.inner_volume_ratio > 1.0 and tight.model_volume_ratio >= tight.inner_volume_ratio
        inner = (V, F)


def test_each_level_is_about_as_tight_around_the_level_inside_as_one_run_of_its_size_around_the_model(
        spot, spot_levels):
    for k, size in enumerate(SIZES[1:], start=1):
        single = warpcage.generate_cage(*spot, vertices=size, device=TEST_DEVICE)
        assert single.valid
        # the inner level is smoother than the model, so its cage should stand no further out
        assert spot_levels.tightness[k].to_inner_max <= 1.5 * single.report.distances["model_to_cage_max"]


def test_faces_give_the_levels_too():
    V, F = perturbed_sphere(2, subdivisions=3)
    levels = warpcage.generate_cage(V, F, faces=[400, 120], device=TEST_DEVICE)
    assert levels.valid and [lv.report.options["faces"] for lv in levels.levels] == [400, 120]
    assert audit_cage(*levels.levels[1].numpy(), *levels.levels[0].numpy())["valid"]


@pytest.mark.parametrize("sizes, fragment", [
    ([200, 300], "must decrease strictly"),
    ([200, 200], "must decrease strictly"),
    ([], "empty list"),
    ([200, 3], "at least 4"),
    ([200, 50.5], "whole number"),
    ([5000, 100], "not coarser than the model"),
])
def test_bad_sizes_are_one_line_input_errors(sizes, fragment):
    V, F = perturbed_sphere(1, subdivisions=3)
    with pytest.raises(InputError, match=fragment) as info:
        warpcage.generate_cage(V, F, vertices=sizes, device=TEST_DEVICE)
    assert "\n" not in str(info.value)


def test_an_initial_cage_with_levels_is_refused():
    V, F = perturbed_sphere(1, subdivisions=3)
    with pytest.raises(InputError, match="initial_cage"):
        warpcage.generate_cage(V, F, vertices=[100, 40], initial_cage=(V * 1.2, F), device=TEST_DEVICE)


def test_a_level_not_coarser_than_the_cage_made_inside_it_is_refused():
    from warpcage.nested import nested_cages

    V, F = perturbed_sphere(1, subdivisions=3)

    def coarse_first(V, F, **options):  # the first level comes out far coarser than asked
        return warpcage.generate_cage(V, F, **{**options, "vertices": 30 if options["vertices"] == 200 else
                                               options["vertices"]})

    with pytest.raises(InputError, match="not coarser than the cage of level 1"):
        nested_cages(coarse_first, V, F, {"vertices": [200, 100], "device": TEST_DEVICE})


def test_a_level_that_fails_ends_the_hierarchy(verify_fails):
    V, F = perturbed_sphere(1, subdivisions=3)
    levels = warpcage.generate_cage(V, F, vertices=[100, 40], strategy="paper", device=TEST_DEVICE)
    assert not levels.valid and len(levels.levels) == 1
    assert levels.status.startswith("no valid cage at level 1 of 2")


# ---------------------------------------------------------------------------------------------
# the command line


def test_the_command_line_writes_one_audited_file_per_level_and_verify_checks_one_level_against_the_next(
        capsys, tmp_path, blob):
    report_path = tmp_path / "report.json"
    code, out, err = run_command(capsys, "generate", blob, "-o", str(tmp_path / "cage_{level}.obj"),
                                 "--vertices", "200,80,30", "--device", TEST_DEVICE, "--report", str(report_path))
    assert code == cli.EXIT_VALID, err
    paths = [tmp_path / f"cage_{k}.obj" for k in (1, 2, 3)]
    inner = load_mesh(blob)
    for path in paths:
        cage = load_mesh(path)
        assert audit_cage(*cage, *inner)["valid"]
        inner = cage
    report = json.loads(report_path.read_text())
    assert report["valid"] and [lv["asked"] for lv in report["levels"]] == [200, 80, 30]
    assert all(lv["report"]["valid"] and lv["tightness"]["to_inner_max"] > 0 for lv in report["levels"])
    assert report["input"]["sha256"] and report["levels"][0]["report"]["input"]["sha256"]
    # warpcage verify INNER OUTER with cages as the inner mesh
    assert run_command(capsys, "verify", str(paths[0]), str(paths[1]), "--device", TEST_DEVICE)[0] == cli.EXIT_VALID
    assert run_command(capsys, "verify", str(paths[1]), str(paths[2]), "--device", TEST_DEVICE)[0] == cli.EXIT_VALID
    code, out, _ = run_command(capsys, "verify", str(paths[2]), str(paths[0]), "--device", TEST_DEVICE)
    assert code == cli.EXIT_INVALID and "NOT A VALID CAGE" in out  # the finer level does not enclose the coarser


@pytest.mark.parametrize("make_argv, fragment", [
    (lambda d: ["-o", str(d / "cage.obj"), "--vertices", "200,80"], "put {level} in the output name"),
    (lambda d: ["-o", str(d / "c_{level}.obj"), "--vertices", "80,200"], "must decrease strictly"),
    (lambda d: ["-o", str(d / "c_{level}.obj"), "--faces", "80,80"], "must decrease strictly"),
    (lambda d: ["-o", str(d / "c_{level}.obj"), "--vertices", "200,x"], "expected a whole number"),
    (lambda d: ["-o", str(d / "c_{level}.obj"), "--vertices", "5000,200"], "not coarser than the model"),
    (lambda d: ["-o", str(d / "c_{level}.xyz"), "--vertices", "200,80"], "unknown output format"),
])
def test_bad_levels_exit_2_with_one_line_and_write_nothing(capsys, tmp_path, blob, make_argv, fragment):
    before = folder_snapshot(tmp_path)
    code, _, err = run_command(capsys, "generate", blob, *make_argv(tmp_path), "--device", TEST_DEVICE, "-q")
    assert code == cli.EXIT_USAGE, err
    assert fragment in error_line(err)
    assert folder_snapshot(tmp_path) == before


def test_a_failed_level_exits_1_and_writes_nothing_unless_kept(capsys, tmp_path, blob, verify_fails):
    argv = [blob, "-o", str(tmp_path / "c_{level}.obj"), "--vertices", "100,40", "--strategy", "paper",
            "--device", TEST_DEVICE, "-q"]
    code, _, err = run_command(capsys, "generate", *argv)
    assert code == cli.EXIT_INVALID and err.strip().endswith("nothing written")
    assert sorted(os.listdir(tmp_path)) == ["model.ply"]
    code, _, err = run_command(capsys, "generate", *argv, "--keep-invalid")
    assert code == cli.EXIT_INVALID and "no valid cage at level 1 of 2" in err
    assert sorted(os.listdir(tmp_path)) == ["c_1.obj", "model.ply"]


def test_batch_refuses_levels(capsys, tmp_path, blob):
    code, _, err = run_command(capsys, "batch", blob, "-o", str(tmp_path / "out"), "--vertices", "100,40", "-q")
    assert code == cli.EXIT_USAGE and "for 'warpcage generate'" in err


# ---------------------------------------------------------------------------------------------
# deformation through the hierarchy


def _rotation(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("method", ["mvc", "green"])
@pytest.mark.parametrize("precision, tolerance", [("float64", 1e-8), ("float32", 1e-5)])
def test_moving_the_coarsest_cage_moves_the_model(spot, spot_levels, method, precision, tolerance):
    """At rest the model comes back (to the weights' precision, over three levels); a similarity of
    the coarsest cage moves it by the same similarity (both coordinates reproduce it)."""
    model_V = spot[0]
    binding = bind_hierarchy(model_V, spot_levels, method, device=TEST_DEVICE, precision=precision)
    assert binding.num_levels == 3 and binding.num_coarsest_vertices == len(spot_levels.numpy()[-1][0])
    coarsest = spot_levels.numpy()[-1][0]
    assert np.abs(deform_hierarchy(binding, coarsest) - model_V).max() < tolerance * np.ptp(model_V)
    R, shift = 1.3 * _rotation(0.4), np.array([0.5, -0.2, 0.1])
    moved = deform_hierarchy(binding, coarsest @ R.T + shift)
    assert np.abs(moved - (model_V @ R.T + shift)).max() < max(tolerance, 1e-6) * np.ptp(model_V)


def test_the_hierarchy_is_the_chain_of_its_bindings(spot, spot_levels):
    levels = spot_levels.numpy()
    binding = bind_hierarchy(spot[0], levels, "mvc", device=TEST_DEVICE)
    rng = np.random.default_rng(3)
    new = levels[-1][0] + rng.normal(scale=0.02, size=levels[-1][0].shape)
    chained = new
    for points, (V, F) in zip([levels[1][0], levels[0][0], spot[0]], [levels[2], levels[1], levels[0]]):
        chained = warpcage.deform(warpcage.bind(points, V, F, "mvc", device=TEST_DEVICE), chained)
    assert np.allclose(deform_hierarchy(binding, new), chained, atol=1e-10)
    on_device = deform_hierarchy(binding, wp.array(new, dtype=wp.vec3d, device=TEST_DEVICE))
    assert isinstance(on_device, wp.array) and np.allclose(on_device.numpy(), chained, atol=1e-10)


def test_a_bad_hierarchy_or_cage_is_refused(spot, spot_levels):
    with pytest.raises(InputError, match="at least one level"):
        bind_hierarchy(spot[0], [])
    binding = bind_hierarchy(spot[0], spot_levels, device=TEST_DEVICE)
    with pytest.raises(InputError, match="coarsest cage must be"):
        deform_hierarchy(binding, np.zeros((3, 3)))
    bad = spot_levels.numpy()[-1][0].copy()
    bad[0, 0] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        deform_hierarchy(binding, bad)


def test_the_documented_example_runs():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "nested.md").read_text()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    namespace: dict = {}
    exec(compile(code, "docs/nested.md", "exec"), namespace)  # noqa: S102
    assert namespace["moved_V"].shape == namespace["V"].shape
    assert namespace["within"].met


def test_the_paper_retry_shows_in_the_levels_attempts():
    """Kept or not, the paper's start tried alone on a level is listed in the level's attempts."""
    from types import SimpleNamespace

    from warpcage.nested import _paper_alone

    def run(strategy, valid, distance, faces=100):
        report = SimpleNamespace(attempts=[{"strategy": strategy, "valid": valid}],
                                 distances={"model_to_cage_max": distance}, final_cage={"faces": faces})
        return SimpleNamespace(valid=valid, report=report)

    # tighter and within the size: kept; looser: not; tighter but 30% over the 100 faces asked where
    # the level was within 10%: not; as far over as the level itself: kept
    for distance, faces, level_faces, kept in ((0.01, 100, 100, True), (0.05, 100, 100, False),
                                               (0.01, 130, 106, False), (0.01, 130, 130, True)):
        level = run("envelope", True, 0.03, level_faces)
        chosen, retry = _paper_alone(lambda *a, d=distance, n=faces, **k: run("paper", True, d, n), (None, None),
                                     level, {"faces": 100, "vertices": None})
        assert retry["kept"] is kept
        assert retry["size_ratio"] == faces / 100
        assert chosen.report.attempts == [{"strategy": "envelope", "valid": True},
                                          {"strategy": "paper", "valid": True, "paper_alone": True}]
