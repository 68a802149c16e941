"""Tests of :mod:`warpcage.cli`: exit codes, one-line errors, and that nothing is written on failure."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys

import numpy as np
import pytest
import trimesh
import warp as wp

from commands import error_line, run_command
import warpcage.mesh
import warpcage.pipeline
from snapshots import folder_snapshot
from synthetic import perturbed_sphere
from warpcage import cli
from warpcage.data import bundled_model
from warpcage.audit import audit_cage
from warpcage.mesh import load_mesh
from conftest import TEST_DEVICE

pytest.importorskip("pymeshlab", reason="the cages of these tests are decimated, and audited, with pymeshlab")

IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
OPTIONS = ("--vertices", "--faces", "--weights", "--strategy", "--max-steps", "--max-iterations", "--max-growth",
           "--time-limit", "--device", "--report", "--keep-invalid", "--no-tighten")


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    """Run ``warpcage generate ARGV`` in this process (see :func:`commands.run_command`)."""
    return run_command(capsys, "generate", *argv)


def assert_valid_cage(cage_path, model_path) -> None:
    """Load the written cage and check it against the model with the independent audit."""
    V, F = load_mesh(cage_path)
    mV, mF = load_mesh(model_path)
    audit = audit_cage(V, F, mV, mF)
    assert audit["valid"], audit


@pytest.fixture
def model(tmp_path) -> str:
    """A small closed blob (642 vertices) written as PLY in the test folder."""
    V, F = perturbed_sphere(1, subdivisions=3)
    path = tmp_path / "model.ply"
    trimesh.Trimesh(V, F, process=False).export(path)
    return str(path)


def _restore_permissions(folder) -> None:
    """Give back read and write permission on everything under ``folder``, so that it can be removed."""
    for root, dirs, files in os.walk(folder):
        for name in dirs:
            os.chmod(os.path.join(root, name), 0o755)
        for name in files:
            os.chmod(os.path.join(root, name), 0o644)


# ---------------------------------------------------------------------------------------------
# success


def test_writes_a_valid_cage(capsys, tmp_path, model):
    cage = tmp_path / "cage.obj"
    code, out, err = run_cli(capsys, model, "-o", str(cage), "--vertices", "60", "--device", TEST_DEVICE)
    assert code == cli.EXIT_VALID, err
    assert "Traceback" not in err
    assert "valid cage:" in out and f"wrote {cage}" in out
    assert_valid_cage(cage, model)
    # only the model and the cage: no temporary files left behind
    assert sorted(os.listdir(tmp_path)) == ["cage.obj", "model.ply"]


@pytest.mark.parametrize("ext", [".ply", ".off", ".stl"])
def test_writes_each_output_format(capsys, tmp_path, model, ext):
    cage, report_path = tmp_path / f"cage{ext}", tmp_path / "report.json"
    code, _, err = run_cli(capsys, model, "-o", str(cage), "--faces", "120", "--device", TEST_DEVICE, "-q",
                           "--report", str(report_path))
    assert code == cli.EXIT_VALID, err
    report = json.loads(report_path.read_text())
    assert report["initial_cage"]["target_kind"] == "faces" and report["initial_cage"]["target"] == 120
    _, F = load_mesh(cage)
    assert len(F) == report["final_cage"]["faces"]
    if ext == ".off":  # written exactly
        assert_valid_cage(cage, model)


def test_report_json(capsys, tmp_path, model):
    cage, report_path = tmp_path / "cage.obj", tmp_path / "report.json"
    code, _, err = run_cli(capsys, model, "-o", str(cage), "--vertices", "60", "--device", TEST_DEVICE, "-q",
                           "--report", str(report_path))
    assert code == cli.EXIT_VALID, err
    report = json.loads(report_path.read_text())
    assert report["valid"] is True
    assert report["status"] == "valid"
    checks = report["checks"]
    for key in ("boundary_edges", "non_manifold_edges", "inconsistent_edges", "non_manifold_vertices",
                "cage_model_intersections", "self_intersections", "model_vertices_outside"):
        assert checks[key] == 0, key
    assert checks["outward"] is True
    seconds = report["seconds"]
    assert seconds["total"] > 0
    assert seconds["total"] == pytest.approx(sum(v for k, v in seconds.items() if k != "total"), abs=1e-3)
    assert report["output"] == os.path.abspath(cage)
    assert report["input"]["path"] == os.path.abspath(model)
    V, F = load_mesh(cage)
    assert report["final_cage"] == {"vertices": len(V), "faces": len(F)}


def test_no_tighten_keeps_step_3_cage(capsys, tmp_path):
    """Spot has outlying vertices at some cage size (which one follows the last bits of decimation):
    pulled in by default, left where they are with the flag."""
    def run(size, *flag):
        cage, report_path = tmp_path / "cage.obj", tmp_path / f"report{len(flag)}.json"
        code, _, err = run_cli(capsys, "-o", str(cage), "--vertices", str(size), "--device", TEST_DEVICE, "-q",
                               "--report", str(report_path), *flag)
        assert code == cli.EXIT_VALID, err
        return json.loads(report_path.read_text())

    size = next((n for n in (120, 100, 80, 70, 150, 60) if run(n)["tighten"]["moved"] > 0), None)
    assert size is not None, "no size of Spot's cage between 60 and 150 vertices has an outlier to pull in"
    reports = {False: run(size), True: run(size, "--no-tighten")}
    assert reports[False]["options"]["tighten"] is True and reports[False]["tighten"]["moved"] > 0
    assert "tighten" in reports[False]["seconds"]
    assert reports[True]["options"]["tighten"] is False and reports[True]["tighten"] == {}
    assert "tighten" not in reports[True]["seconds"]
    assert reports[False]["distances"]["cage_to_model_max"] < reports[True]["distances"]["cage_to_model_max"]


def test_bundled_model_is_the_default(capsys, tmp_path):
    cage = tmp_path / "spot.obj"
    code, _, err = run_cli(capsys, "-o", str(cage), "--vertices", "100", "--device", TEST_DEVICE, "-q")
    assert code == cli.EXIT_VALID, err
    assert_valid_cage(cage, bundled_model())


def test_target_larger_than_the_model_uses_the_model(capsys, tmp_path, model):
    cage, report_path = tmp_path / "cage.obj", tmp_path / "report.json"
    code, _, err = run_cli(capsys, model, "-o", str(cage), "--vertices", "5000", "--device", TEST_DEVICE, "-q",
                           "--report", str(report_path))
    assert code == cli.EXIT_VALID, err
    assert_valid_cage(cage, model)
    initial = json.loads(report_path.read_text())["initial_cage"]
    assert initial["source"].startswith("the model itself")
    assert (initial["vertices"], initial["faces"]) == (642, 1280)


def test_relative_obj_indices_are_a_valid_model(capsys, tmp_path):
    model = tmp_path / "relative.obj"
    model.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf -4 -2 -3\nf -4 -3 -1\nf -4 -1 -2\nf -3 -2 -1\n")
    cage = tmp_path / "cage.obj"
    code, _, err = run_cli(capsys, str(model), "-o", str(cage), "--device", TEST_DEVICE, "-q")
    assert code == cli.EXIT_VALID, err
    assert_valid_cage(cage, model)


# ---------------------------------------------------------------------------------------------
# bad input and usage: exit 2, one line, nothing written


def _write(path, data) -> str:
    """Write ``data`` (str or bytes) at ``path`` and return the path as a string."""
    if isinstance(data, str):
        path.write_text(data)
    else:
        path.write_bytes(data)
    return str(path)


def _mkdir(path, mode=None) -> str:
    """Make the folder ``path``, with permission bits ``mode`` if given, and return it as a string."""
    path.mkdir()
    if mode is not None:
        os.chmod(path, mode)
    return str(path)


def _out(d) -> str:
    """The default cage path in the test folder ``d``."""
    return str(d / "cage.obj")


def _locked_folder(d) -> str:
    """A folder its owner may read but not write."""
    return _mkdir(d / "locked", stat.S_IRUSR | stat.S_IXUSR)


def _unreadable_file(d) -> str:
    """A mesh file with no read permission."""
    path = _write(d / "secret.obj", _TET + _TET_FACES)
    os.chmod(path, 0)
    return path


_TET = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"
_TET_FACES = "f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
_PLY_TET = ("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 4\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
            "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 {last}\n")

BAD_INPUTS = [
    pytest.param(lambda d, m: [str(d / "missing.ply"), "-o", _out(d)], "not found", id="missing-file"),
    pytest.param(lambda d, m: [_mkdir(d / "folder"), "-o", _out(d)], "directory", id="directory-input"),
    pytest.param(lambda d, m: [_write(d / "empty.obj", b""), "-o", _out(d)], "empty", id="empty-file"),
    pytest.param(lambda d, m: [_write(d / "noise.ply", np.random.default_rng(1).bytes(4096)), "-o", _out(d)],
                 "could not read", id="random-bytes-ply"),
    pytest.param(lambda d, m: [_write(d / "noise.obj", np.random.default_rng(2).bytes(4096)), "-o", _out(d)],
                 ("could not read", "no faces", "no triangle mesh"), id="random-bytes-obj"),
    pytest.param(lambda d, m: [_write(d / "points.obj", _TET), "-o", _out(d)], "no faces", id="points-only"),
    pytest.param(lambda d, m: [_write(d / "range.obj", _TET + "f 1 3 2\nf 1 2 9\n"), "-o", _out(d)],
                 "could not read", id="obj-index-out-of-range"),
    pytest.param(lambda d, m: [_write(d / "range.ply", _PLY_TET.format(last=7)), "-o", _out(d)],
                 "out of range", id="ply-index-out-of-range"),
    pytest.param(lambda d, m: [_write(d / "negative.ply", _PLY_TET.format(last=-1)), "-o", _out(d)],
                 "out of range", id="ply-negative-index"),
    pytest.param(lambda d, m: [_write(d / "nan.obj", _TET.replace("v 1 0 0", "v nan 0 0") + _TET_FACES), "-o", _out(d)],
                 "non-finite", id="nan-coordinates"),
    pytest.param(lambda d, m: [_write(d / "inf.obj", _TET.replace("v 0 0 1", "v 0 0 inf") + _TET_FACES), "-o", _out(d)],
                 "non-finite", id="inf-coordinates"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--strategy", "fast"], "invalid choice", id="unknown-strategy"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--decimator", "fast"], "invalid choice", id="unknown-decimator"),
    pytest.param(lambda d, m: [m, "-o", _locked_folder(d) + "/cage.obj"], "not writable",
                 id="unwritable-output-folder",
                 marks=pytest.mark.skipif(IS_ROOT, reason="permissions do not bind root")),
    pytest.param(lambda d, m: [_unreadable_file(d), "-o", _out(d)], "not readable", id="unreadable-input",
                 marks=pytest.mark.skipif(IS_ROOT, reason="permissions do not bind root")),
    pytest.param(lambda d, m: [m, "-o", str(d / "model.ply" / "cage.obj")], "output folder is a file",
                 id="output-folder-is-a-file"),
    pytest.param(lambda d, m: [m, "-o", str(d / "no" / "such" / "cage.obj"), "--vertices", "3"], "at least 4",
                 id="output-folder-missing-and-bad-size"),
    pytest.param(lambda d, m: [m, "-o", m], "input file", id="output-is-input"),
    pytest.param(lambda d, m: [m, "-o", _mkdir(d / "sub") and str(d / "sub" / ".." / "model.ply")], "input file",
                 id="output-is-input-other-spelling"),
    pytest.param(lambda d, m: [m, "-o", _mkdir(d / "cage.obj")], "directory", id="output-is-directory"),
    pytest.param(lambda d, m: [m, "-o", str(d / "cage.xyz")], "unknown output format", id="unknown-extension"),
    pytest.param(lambda d, m: [m, "-o", str(d / "cage")], "unknown output format", id="no-extension"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--vertices", "0"], "must be at least 4; got 0", id="vertices-0"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--vertices", "-5"], "must be at least 4; got -5",
                 id="vertices-negative"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--vertices", "many"], "whole number", id="vertices-not-a-number"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--vertices", "3", "--device", TEST_DEVICE], "at least 4",
                 id="vertices-3"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--faces", "3", "--device", TEST_DEVICE], "at least 4", id="faces-3"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--faces", "100", "--vertices", "60"], "not allowed",
                 id="faces-and-vertices"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--weights", "0.5,0.5,0.5,0.5", "--device", TEST_DEVICE], "sum to 1",
                 id="weights-sum"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--weights=-0.1,0.4,0.4,0.3", "--device", TEST_DEVICE], "non-negative",
                 id="weights-negative"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--weights", "nan,0,0,1", "--device", TEST_DEVICE], "finite",
                 id="weights-nan"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--weights", "0.5,0.5", "--device", TEST_DEVICE], "four numbers",
                 id="weights-two-numbers"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--weights", "snug", "--device", TEST_DEVICE], "preset",
                 id="weights-unknown-preset"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--device", "tpu"], "unknown or unavailable device",
                 id="device-unknown"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--device", "cuda:99"], "unknown or unavailable device",
                 id="device-absent"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--max-steps", "0"], "--max-steps: must be at least 1; got 0",
                 id="max-steps-0"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--max-steps", "2.5"], "expected a whole number",
                 id="max-steps-float"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--max-iterations", "-1"], "must be at least 1; got -1",
                 id="max-iterations-negative"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--max-growth", "0.5"], "--max-growth: must be at least 1; got 0.5",
                 id="max-growth-small"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--max-growth", "lots"], "expected a number", id="max-growth-word"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--time-limit", "0"], "must be more than 0; got 0", id="time-limit-0"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--time-limit", "nan"], "must be a finite number; got nan",
                 id="time-limit-nan"),
    pytest.param(lambda d, m: [m], "required", id="no-output"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--report", str(d / "model.ply" / "report.json")],
                 "output folder is a file", id="report-folder-is-a-file"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--report", _mkdir(d / "report.json")], "directory",
                 id="report-is-directory"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--report", m], "input file", id="report-is-input"),
    pytest.param(lambda d, m: [m, "-o", _out(d), "--report", _out(d), "--device", TEST_DEVICE], "report",
                 id="report-is-output"),
]


@pytest.mark.parametrize("make_argv, fragment", BAD_INPUTS)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(capsys, tmp_path, model, make_argv, fragment):
    argv = make_argv(tmp_path, model)
    before = folder_snapshot(tmp_path)
    try:
        code, _, err = run_cli(capsys, *argv, "-q")
        after = folder_snapshot(tmp_path)
    finally:
        _restore_permissions(tmp_path)
    assert code == cli.EXIT_USAGE, err
    line = error_line(err)
    fragments = (fragment,) if isinstance(fragment, str) else fragment
    assert any(f in line for f in fragments), line
    assert after == before


PROC_FILE = "/proc/warpcage-cage.obj"  # a folder where permissions say "writable" and creating fails

EARLY_ERRORS = [
    pytest.param(["--weights", "0.5,0.5,0.5,0.5"], "sum to 1", id="weights"),
    pytest.param(["--device", "tpu"], "unknown or unavailable device", id="device"),
    pytest.param(["--device", "cuda:99"], "unknown or unavailable device", id="device-absent"),
    pytest.param(["--vertices", "3"], "at least 4", id="vertices-3"),
    pytest.param(["-o", str(PROC_FILE)], "not writable", id="proc-output",
                 marks=pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux's /proc")),
]


@pytest.mark.parametrize("extra, fragment", EARLY_ERRORS)
def test_bad_options_and_outputs_are_found_before_the_model_is_read(capsys, tmp_path, model, monkeypatch, extra,
                                                                     fragment):
    def no_loading(path):
        raise AssertionError("the model was read before the options were checked")

    monkeypatch.setattr(warpcage.mesh, "load_mesh", no_loading)
    before = folder_snapshot(tmp_path)
    code, _, err = run_cli(capsys, model, "-o", _out(tmp_path), *extra, "-q")
    assert code == cli.EXIT_USAGE, err
    assert fragment in error_line(err)
    assert folder_snapshot(tmp_path) == before
    assert not os.path.exists(PROC_FILE)


# ---------------------------------------------------------------------------------------------
# no valid cage: exit 1


def test_missing_output_folders_are_made(capsys, tmp_path, model):
    """``-o DIR/cage.obj`` and ``-o DIR/cage_{level}.obj`` make DIR, as ``batch -o`` makes its folder."""
    cage = tmp_path / "new" / "deeper" / "cage.obj"
    code, _, err = run_cli(capsys, model, "-o", str(cage), "--vertices", "60", "--device", TEST_DEVICE, "-q",
                           "--report", str(tmp_path / "reports" / "cage.json"))
    assert code == cli.EXIT_VALID, err
    assert cage.exists() and (tmp_path / "reports" / "cage.json").exists()
    code, _, err = run_cli(capsys, model, "-o", str(tmp_path / "levels" / "cage_{level}.obj"), "--vertices", "200,60",
                           "--device", TEST_DEVICE)
    assert code == cli.EXIT_VALID, err
    assert sorted(os.listdir(tmp_path / "levels")) == ["cage_1.obj", "cage_2.obj"]
    assert "level 2: start: " in err and "iteration" not in err  # a hierarchy's progress: no line per iteration


def test_a_failed_run_leaves_no_folder_it_made(capsys, tmp_path, model, verify_fails):
    before = folder_snapshot(tmp_path)
    code, _, err = run_cli(capsys, model, "-o", str(tmp_path / "new" / "cage.obj"), "--vertices", "60",
                           "--device", TEST_DEVICE, "-q", "--strategy", "paper")
    assert code == cli.EXIT_INVALID, err
    assert folder_snapshot(tmp_path) == before


def test_a_large_max_distance_in_model_units_is_warned_of(capsys, tmp_path, model):
    """``--max-distance 2`` on a model of diagonal about 3.5 is in model units: one warning line."""
    code, _, err = run_cli(capsys, model, "-o", _out(tmp_path), "--max-distance", "2", "--vertices", "40",
                           "--device", TEST_DEVICE)
    assert code == cli.EXIT_VALID, err
    warnings = [line for line in err.splitlines() if "warning" in line]
    assert len(warnings) == 1 and "in model units" in warnings[0] and "2%" in warnings[0], err
    code, _, err = run_cli(capsys, model, "-o", _out(tmp_path), "--max-distance", "5%", "--vertices", "40",
                           "--device", TEST_DEVICE)
    assert "warning" not in err


def test_a_time_limit_failure_is_one_sentence(capsys, tmp_path, model):
    code, _, err = run_cli(capsys, model, "-o", _out(tmp_path), "--time-limit", "1e-6", "--strategy", "paper",
                           "--device", TEST_DEVICE, "-q")
    assert code == cli.EXIT_INVALID, err
    line = err.strip().splitlines()[-1]
    assert line == ("warpcage: no valid cage: time limit reached: the 1e-06 s ran out before step 2 of the paper "
                    "start, so no cage was verified; nothing written"), line


def test_the_compile_line_comes_only_with_a_cold_kernel_cache(capsys, tmp_path, model, monkeypatch):
    import warpcage.device

    monkeypatch.setattr(warpcage.device, "kernels_compiled", lambda device: False)
    code, _, err = run_cli(capsys, model, "-o", _out(tmp_path), "--vertices", "40", "--device", TEST_DEVICE)
    assert code == cli.EXIT_VALID and sum("compiling the" in line for line in err.splitlines()) == 1, err
    code, _, err = run_cli(capsys, model, "-o", _out(tmp_path), "--vertices", "40", "--device", TEST_DEVICE, "-q")
    assert err == ""
    monkeypatch.undo()
    code, _, err = run_cli(capsys, model, "-o", _out(tmp_path), "--vertices", "40", "--device", TEST_DEVICE)
    assert code == cli.EXIT_VALID and "compiling the" not in err, err  # loaded in this process already


def test_kernels_compiled_finds_them_in_warps_cache(monkeypatch):
    """After loading, every module's binary is in Warp's kernel cache, where the check looks (not only in
    this process's record of what it loaded)."""
    import warpcage.device
    from warpcage.device import kernels_compiled, load_kernels

    load_kernels(TEST_DEVICE)
    monkeypatch.setattr(warpcage.device, "_kernels_loaded", set())
    assert kernels_compiled(TEST_DEVICE) is True


def test_no_valid_cage_exits_1_and_writes_no_cage(capsys, tmp_path, model, verify_fails):
    cage, report_path = tmp_path / "cage.obj", tmp_path / "report.json"
    code, out, err = run_cli(capsys, model, "-o", str(cage), "--vertices", "60", "--device", TEST_DEVICE, "-q",
                             "--report", str(report_path))
    assert code == cli.EXIT_INVALID
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("warpcage: no valid cage:")
    assert err.strip().endswith("nothing written")
    assert not cage.exists()
    assert sorted(os.listdir(tmp_path)) == ["model.ply", "report.json"]
    report = json.loads(report_path.read_text())
    assert report["valid"] is False and report["status"] != "valid"
    assert "1 self-intersecting cage faces" in report["status"]
    assert [a["strategy"] for a in report["attempts"]] == ["paper"] + ["envelope"] * 3 + ["hull"]  # the whole plan
    assert not any(a["valid"] for a in report["attempts"])
    assert report["output"] == ""  # nothing was written


def test_keep_invalid_writes_the_best_attempt(capsys, tmp_path, model, verify_fails):
    cage, report_path = tmp_path / "cage.obj", tmp_path / "report.json"
    code, _, err = run_cli(capsys, model, "-o", str(cage), "--vertices", "60", "--device", TEST_DEVICE, "-q",
                           "--keep-invalid", "--report", str(report_path))
    assert code == cli.EXIT_INVALID
    assert "Traceback" not in err
    assert f"best attempt written to {cage}" in err
    V, F = load_mesh(cage)
    report = json.loads(report_path.read_text())
    assert report["valid"] is False
    assert report["output"] == os.path.abspath(cage)
    assert report["final_cage"] == {"vertices": len(V), "faces": len(F)}


def test_internal_error_is_one_line_and_writes_nothing(capsys, tmp_path, model, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(warpcage.pipeline, "verify_cage", broken)
    before = folder_snapshot(tmp_path)
    code, _, err = run_cli(capsys, model, "-o", str(tmp_path / "cage.obj"), "--vertices", "60", "--device", TEST_DEVICE,
                           "-q", "--report", str(tmp_path / "report.json"))
    assert code == cli.EXIT_INVALID
    assert "internal error (RuntimeError: boom)" in error_line(err)
    assert folder_snapshot(tmp_path) == before


def test_internal_error_with_multiline_message_is_one_line(capsys, tmp_path, model, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("Failed to apply filter\nDetails: more")

    monkeypatch.setattr(warpcage.pipeline, "verify_cage", broken)
    code, _, err = run_cli(capsys, model, "-o", str(tmp_path / "cage.obj"), "--vertices", "60", "--device", TEST_DEVICE,
                           "-q")
    assert code == cli.EXIT_INVALID
    assert "internal error" in error_line(err)


def test_write_failure_is_one_line_and_leaves_nothing(capsys, tmp_path, model, monkeypatch):
    def failing_export(self, *args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(trimesh.Trimesh, "export", failing_export)
    before = folder_snapshot(tmp_path)
    code, _, err = run_cli(capsys, model, "-o", str(tmp_path / "cage.obj"), "--vertices", "60", "--device", TEST_DEVICE,
                           "-q")
    assert code != cli.EXIT_VALID
    assert "No space left on device" in error_line(err)
    assert folder_snapshot(tmp_path) == before


# ---------------------------------------------------------------------------------------------
# help


def test_help_lists_every_option(capsys):
    code, out, _ = run_cli(capsys, "--help")
    assert code == 0
    for option in OPTIONS + ("--output", "--quiet", "INPUT"):
        assert option in out, option


def test_the_cage_options_are_the_declared_ones():
    """``generate`` and ``batch`` take every option of the declaration that has a flag, with its default."""
    from warpcage.options import OPTIONS

    for command in ("generate", "batch"):
        parser = cli.build_parser()._subparsers._group_actions[0].choices[command]
        flags = {flag: action for action in parser._actions for flag in action.option_strings}
        for option in OPTIONS:
            if option.flag is None:
                assert f"--{option.name.replace('_', '-')}" not in flags, option.name
                continue
            action = flags[option.flag]
            assert action.dest == option.name and action.default == option.default, option.name
            if option.choices is not None:
                assert tuple(action.choices) == tuple(option.choices)
        options = cli._cage_options(parser.parse_args(["-o", "out", *(["in.ply"] if command == "batch" else [])]))
        assert options == {o.name: o.default for o in OPTIONS if o.flag is not None and o.name != "device"}


def test_max_growth_reaches_the_report(capsys, tmp_path, model):
    report_path = tmp_path / "report.json"
    code, _, err = run_cli(capsys, model, "-o", _out(tmp_path), "--vertices", "60", "--max-growth", "2",
                           "--device", TEST_DEVICE, "-q", "--report", str(report_path))
    assert code == cli.EXIT_VALID, err
    assert json.loads(report_path.read_text())["options"]["max_growth"] == 2.0


def test_help_says_a_time_limit_makes_runs_machine_dependent(capsys):
    _, out, _ = run_cli(capsys, "--help")
    text = " ".join(out.split())
    assert "--time-limit" in text and "machine's speed" in text


def test_top_level_help_and_missing_command(capsys):
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        cli.main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "generate" in out and "render" in out
    with pytest.raises(SystemExit) as info:
        cli.main([])
    assert info.value.code == cli.EXIT_USAGE
    assert "Traceback" not in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# the real process


def _run_module(*argv: str, cwd) -> subprocess.CompletedProcess:
    """Run ``python -m warpcage.cli generate ARGV`` in a new process, in the folder ``cwd``."""
    return subprocess.run([sys.executable, "-m", "warpcage.cli", "generate", *argv], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def test_process_exit_codes(tmp_path, model):
    cage = tmp_path / "cage.obj"
    ok = _run_module(model, "-o", str(cage), "--vertices", "60", "--device", TEST_DEVICE, cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr
    assert "Traceback" not in ok.stderr
    assert f"wrote {cage}" in ok.stdout
    assert_valid_cage(cage, model)

    missing = tmp_path / "missing.ply"
    bad = _run_module(str(missing), "-o", str(tmp_path / "other.obj"), cwd=tmp_path)
    assert bad.returncode == 2
    assert "Traceback" not in bad.stderr
    assert bad.stderr.strip().splitlines()[-1] == f"warpcage: error: input file not found: {missing}"
    assert not (tmp_path / "other.obj").exists()


def test_process_quiet_prints_nothing_on_stdout(tmp_path, model):
    done = _run_module(model, "-o", str(tmp_path / "cage.obj"), "--vertices", "60", "--device", TEST_DEVICE, "-q",
                       cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout == ""


@pytest.mark.parametrize(
    "text",
    [
        pytest.param("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n", id="flat-square"),
        pytest.param("v 0 0 0\nv 1 0.5 0.2\nv 0.3 1 0.7\nf 1 2 3\n", id="single-tilted-triangle"),
    ],
)
def test_flat_inputs_get_a_thin_shell(tmp_path, text):
    source = _write(tmp_path / "flat.obj", text)
    out = tmp_path / "cage.obj"
    report = tmp_path / "report.json"
    code = cli.main(["generate", source, "-o", str(out), "--vertices", "40", "--device", TEST_DEVICE, "-q",
                     "--report", str(report)])
    assert code == 0 and out.is_file()
    data = json.loads(report.read_text())
    assert data["valid"] and data["strategy"] == "envelope" and data["input"]["flat"]


@pytest.mark.parametrize("strategy", ["paper", "envelope", "hull"])
def test_strategy_option_names_the_start(tmp_path, strategy):
    out, report = tmp_path / "cage.obj", tmp_path / "report.json"
    code = cli.main(["generate", "-o", str(out), "--vertices", "100", "--strategy", strategy, "--device", TEST_DEVICE,
                     "-q", "--report", str(report)])
    data = json.loads(report.read_text())
    # one start only (a cage over the size asked is made again from the same start, smaller: pipeline._resized)
    assert code == 0 and data["strategy"] == strategy and {a["strategy"] for a in data["attempts"]} == {strategy}


CUDA_AVAILABLE = wp.is_cuda_available()


@pytest.mark.skipif(TEST_DEVICE != "cpu", reason="about runs on the CPU")
@pytest.mark.parametrize("device", [["--device", "cpu"], [], ["--device", "cpu", "-q"]],
                         ids=["cpu", "default", "quiet"])
def test_process_says_nothing_about_cuda_unless_asked(tmp_path, model, device):
    if not device and CUDA_AVAILABLE:
        pytest.skip("the default device is a GPU here")
    done = _run_module(model, "-o", str(tmp_path / "cage.obj"), "--vertices", "60", *device, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "CUDA" not in done.stderr and "CUDA" not in done.stdout


@pytest.mark.skipif(CUDA_AVAILABLE, reason="CUDA is available here")
def test_process_asking_for_missing_cuda_is_one_line(tmp_path, model):
    done = _run_module(model, "-o", str(tmp_path / "cage.obj"), "--device", "cuda:0", cwd=tmp_path)
    assert done.returncode == cli.EXIT_USAGE
    assert done.stderr.strip().splitlines() == [
        "warpcage: error: unknown or unavailable device 'cuda:0': no CUDA driver or GPU found (available: cpu)"]
    assert not (tmp_path / "cage.obj").exists()
