"""Tests of ``warpcage batch``: inputs, executors, failure isolation, resume, summary and Dask.

One batch over five models is run once for the module (spot, two synthetic shapes, a corrupt file
and a 327k-face sphere that cannot finish within ``TIMEOUT``, while the others take well under a
second) and then resumed, changed and rerun through a Dask ``LocalCluster``.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import shutil
import time
from datetime import datetime

import pytest

from commands import run_command
import warpcage
from synthetic import icosphere, perturbed_sphere, torus
from warpcage import cli
from warpcage.data import bundled_model
from warpcage.audit import audit_cage
from warpcage.batch import Job, resumed_row
from warpcage.executors import Failure, ProcessExecutor
from warpcage.inputs import gather_inputs, output_names
from warpcage.mesh import InputError, load_mesh, save_mesh
from conftest import TEST_DEVICE

TIMEOUT = "3"  # seconds: the small models take under 1 s in a warm worker, the big one (1.3M faces) about 8 s
OPTIONS = ["--vertices", "100", "--device", TEST_DEVICE, "--timeout-per-model", TIMEOUT]
EXPECTED = {"big": "timeout", "corrupt": "error", "sphere": "valid", "spot": "valid", "torus": "valid"}


def run_batch_cli(capsys, *argv: str) -> tuple[int, str, str]:
    return run_command(capsys, "batch", *argv)


def summary(outdir) -> dict[str, dict]:
    with open(os.path.join(outdir, "summary.csv"), newline="") as handle:
        return {row["model"]: row for row in csv.DictReader(handle)}


def sha256(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    folder = tmp_path_factory.mktemp("models")
    shutil.copy(bundled_model(), folder / "spot.ply")
    save_mesh(folder / "sphere.ply", *perturbed_sphere(1, subdivisions=3))
    save_mesh(folder / "torus.obj", *torus())
    save_mesh(folder / "big.ply", *icosphere(8))
    (folder / "corrupt.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 9\n\x00\x01garbage")
    return folder


@pytest.fixture(scope="module")
def first_run(models, tmp_path_factory):
    """The batch run once with 2 workers: (exit code, output folder)."""
    outdir = tmp_path_factory.mktemp("out") / "cages"  # made by the batch
    code = cli.main(["batch", str(models), "-o", str(outdir), "--workers", "2", "-q", *OPTIONS])
    return code, outdir


# ---------------------------------------------------------------------------------------------
# gathering inputs


def test_inputs_from_folders_globs_and_lists(tmp_path):
    (tmp_path / "a" / "deep").mkdir(parents=True)
    for name in ("a/x.ply", "a/deep/y.obj", "a/notes.md", "b.stl"):
        (tmp_path / name).write_text("-")
    listing = tmp_path / "list.txt"
    listing.write_text("# models\nb.stl\n\nmissing.ply\na/x.ply\n")
    found = gather_inputs([str(tmp_path / "a"), str(tmp_path / "*.stl"), str(listing)])
    assert [os.path.relpath(p, tmp_path) for p in found] == ["a/x.ply", "a/deep/y.obj", "b.stl", "missing.ply"]
    # the output folder is never an input, even inside an input folder
    assert gather_inputs([str(tmp_path / "a")], exclude=str(tmp_path / "a" / "deep")) == [str(tmp_path / "a" / "x.ply")]
    for bad in (str(tmp_path / "nope.ply"), str(tmp_path / "*.off"), str(tmp_path / "a" / "deep")):
        with pytest.raises(InputError):
            gather_inputs([bad], exclude=str(tmp_path / "a" / "deep") if bad.endswith("deep") else None)


def test_output_names_are_distinct():
    assert output_names(["/m/a/x.ply", "/m/b/x.ply", "/m/y.obj"]) == ["a_x", "b_x", "y"]
    assert output_names(["/m/x.ply", "/m/x.obj"]) == ["x_ply", "x_obj"]


# ---------------------------------------------------------------------------------------------
# the local executor: results, and a crash, a timeout and an exception isolated


def _toy(job, device):
    """A per-model function with every way of failing, by job."""
    if job == "crash":
        os._exit(3)
    if job == "hang":
        time.sleep(60)
    if job == "raise":
        raise ValueError("bad job\nsecond line")
    return {"job": job, "device": device}


def test_process_executor_isolates_failures():
    jobs = ["a", "crash", "b", "hang", "raise", "c"]
    outcomes = dict(ProcessExecutor(["cpu", "cpu"]).run(_toy, jobs, timeout=2.0))
    assert set(outcomes) == set(jobs)
    for job in ("a", "b", "c"):
        assert outcomes[job]["job"] == job and outcomes[job]["device"] == "cpu"
    assert isinstance(outcomes["crash"], Failure) and outcomes["crash"].kind == "crash"
    assert "exit code 3" in outcomes["crash"].message
    assert outcomes["hang"].kind == "timeout" and 2.0 <= outcomes["hang"].seconds < 10
    assert outcomes["raise"].kind == "error" and outcomes["raise"].message == "ValueError: bad job"


# ---------------------------------------------------------------------------------------------
# one batch: every model gets its row, failures included


def test_batch_records_every_model(first_run, models):
    code, outdir = first_run
    assert code == cli.EXIT_INVALID  # some models got no valid cage
    rows = summary(outdir)
    assert {name: row["status"] for name, row in rows.items()} == EXPECTED
    assert "timed out after 3 s" in rows["big"]["error"]
    assert "could not read a mesh" in rows["corrupt"]["error"]
    for name in ("spot", "sphere", "torus"):
        row = rows[name]
        assert row["valid"] == "True" and row["error"] == "" and row["strategy"]
        assert int(row["cage_vertices"]) >= 4 and float(row["model_to_cage_max"]) > 0
        assert os.path.isfile(outdir / f"{name}.ply")
    assert not (outdir / "big.ply").exists() and not (outdir / "corrupt.ply").exists()
    assert not [f for f in os.listdir(outdir) if f.startswith(".warpcage-")]  # no partial writes
    table = (outdir / "summary.md").read_text()
    assert "3 valid, 1 error, 1 timeout" in table and table.count("\n| ") == 6  # header and 5 models


def test_batch_cages_pass_the_independent_audit(first_run, models):
    _, outdir = first_run
    V, F = load_mesh(outdir / "torus.ply")
    mV, mF = load_mesh(models / "torus.obj")
    assert audit_cage(V, F, mV, mF)["valid"]


def test_batch_reports_carry_version_hash_options_and_time(first_run, models):
    _, outdir = first_run
    report = json.loads((outdir / "spot.report.json").read_text())
    assert report["warpcage_version"] == warpcage.__version__ and report["schema_version"] >= 1
    assert report["input"]["sha256"] == sha256(models / "spot.ply")
    assert report["input"]["path"] == str(models / "spot.ply")
    assert report["request"]["vertices"] == 100 and report["options"]["vertices"] == 100
    assert datetime.fromisoformat(report["created"]).tzinfo is not None
    failed = json.loads((outdir / "big.report.json").read_text())
    assert failed["valid"] is False and failed["status"].startswith("timeout")


# ---------------------------------------------------------------------------------------------
# resume


def test_resume_redoes_only_what_changed(capsys, first_run, models, tmp_path):
    _, first = first_run
    outdir = tmp_path / "out"
    shutil.copytree(first, outdir)
    inputs = tmp_path / "models"
    shutil.copytree(models, inputs)
    mtimes = {n: os.stat(outdir / f"{n}.ply").st_mtime_ns for n in ("spot", "sphere", "torus")}

    code, _, err = run_batch_cli(capsys, str(inputs), "-o", str(outdir), "--workers", "2", "--resume", *OPTIONS)
    assert code == cli.EXIT_INVALID, err
    rows = summary(outdir)
    assert {n: r["status"] for n, r in rows.items()} == EXPECTED  # still all listed
    assert {n for n, r in rows.items() if r["resumed"] == "True"} == {"spot", "sphere", "torus"}
    assert all(os.stat(outdir / f"{n}.ply").st_mtime_ns == t for n, t in mtimes.items())
    assert "3 models unchanged since the last run, kept" in err

    save_mesh(inputs / "sphere.ply", *perturbed_sphere(2, subdivisions=3))  # a changed input
    code, _, err = run_batch_cli(capsys, str(inputs), "-o", str(outdir), "--workers", "2", "--resume", "-q", *OPTIONS)
    rows = summary(outdir)
    assert {n for n, r in rows.items() if r["resumed"] == "True"} == {"spot", "torus"}
    assert rows["sphere"]["status"] == "valid"
    report = json.loads((outdir / "sphere.report.json").read_text())
    assert report["input"]["sha256"] == sha256(inputs / "sphere.ply")

    spot = inputs / "spot.ply"  # a changed option: redone
    code, _, err = run_batch_cli(capsys, str(spot), "-o", str(outdir), "--resume", "-q", "--vertices", "90",
                                 "--device", TEST_DEVICE)
    assert code == cli.EXIT_VALID, err
    assert summary(outdir)["spot"]["resumed"] == "False"
    assert json.loads((outdir / "spot.report.json").read_text())["request"]["vertices"] == 90


def test_resume_compares_the_resolved_options_not_the_words(capsys, models, tmp_path):
    """The default size given explicitly, or the tight weights spelled out, is the same option set:
    the model is kept; another size is not."""
    sphere = str(models / "sphere.ply")
    outdir = tmp_path / "out"
    code, _, err = run_batch_cli(capsys, sphere, "-o", str(outdir), "-q", "--device", TEST_DEVICE)
    assert code == cli.EXIT_VALID, err
    for same in (["--vertices", "500"], ["--weights", "0.25,0.25,0.25,0.25", "--max-growth", "8"]):
        code, _, err = run_batch_cli(capsys, sphere, "-o", str(outdir), "--resume", "--device", TEST_DEVICE, *same)
        assert code == cli.EXIT_VALID, err
        assert summary(outdir)["sphere"]["resumed"] == "True", same
        assert "1 models unchanged since the last run, kept" in err
    code, _, err = run_batch_cli(capsys, sphere, "-o", str(outdir), "--resume", "--device", TEST_DEVICE,
                                 "--vertices", "499")
    assert code == cli.EXIT_VALID, err
    assert summary(outdir)["sphere"]["resumed"] == "False"
    assert "1 models were made before with other options (vertices): made again, their cages replaced" in err
    report = json.loads((outdir / "sphere.report.json").read_text())
    assert report["request"]["vertices"] == 499 and report["options"]["vertices"] == 499


def test_resume_needs_the_cage_the_report_and_the_same_options(first_run, models):
    _, outdir = first_run
    job = Job("spot", str(models / "spot.ply"), str(outdir / "spot.ply"), str(outdir / "spot.report.json"),
              json.loads((outdir / "spot.report.json").read_text())["request"])
    assert resumed_row(job)["resumed"] is True
    assert resumed_row(Job(**{**job.__dict__, "options": {**job.options, "weights": "loose"}})) is None
    assert resumed_row(Job(**{**job.__dict__, "options": {**job.options, "max_steps": 15}})) is None
    assert resumed_row(Job(**{**job.__dict__, "options": {**job.options, "max_steps": 16}}))["resumed"] is True
    assert resumed_row(Job(**{**job.__dict__, "cage": str(outdir / "spot.obj")})) is None
    assert resumed_row(Job(**{**job.__dict__, "name": "big", "report": str(outdir / "big.report.json")})) is None


# ---------------------------------------------------------------------------------------------
# Dask: the same batch on a LocalCluster of 2 processes, on loopback


def test_dask_local_cluster_gives_the_same_cages(capsys, first_run, models, tmp_path):
    pytest.importorskip("distributed")
    _, first = first_run
    outdir = tmp_path / "dask"
    code, _, err = run_batch_cli(capsys, str(models), "-o", str(outdir), "--scheduler", "local", "--workers", "2",
                                 "-q", *OPTIONS)
    assert code == cli.EXIT_INVALID, err
    rows = summary(outdir)
    assert {n: r["status"] for n, r in rows.items()} == EXPECTED
    for name in ("spot", "sphere", "torus"):
        assert (outdir / f"{name}.ply").read_bytes() == (first / f"{name}.ply").read_bytes(), name


# ---------------------------------------------------------------------------------------------
# usage errors: exit 2, one line


@pytest.mark.parametrize("extra, message", [
    (["--weights", "1,2"], "weights"),
    (["--device", "nosuch"], "unknown or unavailable device"),
    (["--scheduler", "local", "--device", "cpu,cpu"], "one device"),
])
def test_bad_usage_exits_2(capsys, models, tmp_path, extra, message):
    code, _, err = run_batch_cli(capsys, str(models / "spot.ply"), "-o", str(tmp_path / "o"), *extra)
    assert code == cli.EXIT_USAGE
    assert err.strip().splitlines()[-1].startswith("warpcage: error: ") and message in err


def test_bad_inputs_and_outputs_exit_2(capsys, models, tmp_path):
    code, _, err = run_batch_cli(capsys, str(tmp_path / "missing.ply"), "-o", str(tmp_path / "o"))
    assert code == cli.EXIT_USAGE and "input not found" in err
    (tmp_path / "file").write_text("-")
    code, _, err = run_batch_cli(capsys, str(models / "spot.ply"), "-o", str(tmp_path / "file"))
    assert code == cli.EXIT_USAGE and "not a folder" in err


def test_scheduler_without_dask_exits_2(capsys, models, tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "distributed" else real(name, *a))
    code, _, err = run_batch_cli(capsys, str(models / "spot.ply"), "-o", str(tmp_path / "o"), "--scheduler", "local")
    assert code == cli.EXIT_USAGE and "pip install 'dask[distributed]'" in err


def test_device_list_gives_one_worker_per_entry(capsys, tmp_path):
    """``--device cpu,cpu``: the device-list path of multi-GPU runs (``cuda:0,cuda:1``), on the CPU:
    one worker per entry, every model done once, the same cages as one worker makes."""
    inputs = tmp_path / "in"
    inputs.mkdir()
    save_mesh(inputs / "sphere.ply", *perturbed_sphere(1, subdivisions=3))
    save_mesh(inputs / "torus.obj", *torus())
    code, _, err = run_batch_cli(capsys, str(inputs), "-o", str(tmp_path / "two"), "-q", "--vertices", "60",
                                 "--device", f"{TEST_DEVICE},{TEST_DEVICE}")
    assert code == cli.EXIT_VALID, err
    code, _, err = run_batch_cli(capsys, str(inputs), "-o", str(tmp_path / "one"), "-q", "--vertices", "60",
                                 "--device", TEST_DEVICE, "--workers", "1")
    assert code == cli.EXIT_VALID, err
    for name in ("sphere", "torus"):
        assert sha256(tmp_path / "two" / f"{name}.ply") == sha256(tmp_path / "one" / f"{name}.ply")
    assert set(summary(tmp_path / "two")) == {"sphere", "torus"}


class _Future:
    """A finished future's stand-in as a Dask client may see it: ``status`` and what it holds."""

    def __init__(self, status, value=None, error=None):
        self.status, self.value, self.error = status, value, error

    def result(self):
        if self.error is not None:
            raise self.error
        return self.value

    def exception(self):
        return self.error


def test_a_dask_task_computed_again_after_its_worker_died_gives_its_result():
    """A task whose worker dies after it finished is pending again while the cluster computes it
    once more: its outcome is the result it then has, not an error."""
    pytest.importorskip("distributed")
    from dask.distributed import KilledWorker

    from warpcage.executors import _dask_outcome

    assert _dask_outcome(_Future("pending", value={"status": "valid"}), 0.0) == {"status": "valid"}
    assert _dask_outcome(_Future("finished", value={"status": "valid"}), 0.0) == {"status": "valid"}
    crashed = _dask_outcome(_Future("error", error=KilledWorker("key", "worker", 3)), 0.0)
    assert isinstance(crashed, Failure) and crashed.kind == "crash"
    failed = _dask_outcome(_Future("error", error=ValueError("bad mesh")), 0.0)
    assert isinstance(failed, Failure) and failed.kind == "error" and "bad mesh" in failed.message
