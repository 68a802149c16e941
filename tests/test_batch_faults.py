"""Faults of ``warpcage batch``: killed at any point and resumed, two batches on one folder, an output
folder that is read-only or full, and the cages of an earlier batch inside the input folder.

The batches run as real processes (``python -m warpcage.cli``, from a folder outside the checkout)
in a session of their own, so that SIGKILL reaches the main process and its workers together, as a
job killed by a scheduler is. Read-only and full folders are tmpfs mounts in a user namespace
(``unshare``), skipped where the system refuses one; a disk filling up half-way is simulated in this
process.
"""

from __future__ import annotations

import csv
import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from conftest import TEST_DEVICE
from synthetic import perturbed_sphere, torus
from warpcage import cli
from warpcage.batch import OutputWriteError, plan_jobs, run_batch, run_model
from warpcage.data import bundled_model
from warpcage.executors import Failure
from warpcage.mesh import load_mesh, save_mesh
from warpcage.outdir import LOCK_NAME, OutputLock, remove_leftovers
from warpcage.mesh import InputError

NAMES = ("a_sphere", "b_spot", "c_torus", "d_big")
OPTIONS = ["--vertices", "80", "--device", TEST_DEVICE]


@pytest.fixture(scope="module")
def models(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("models")
    save_mesh(folder / "a_sphere.ply", *perturbed_sphere(1, subdivisions=3))
    shutil.copy(bundled_model(), folder / "b_spot.ply")
    save_mesh(folder / "c_torus.obj", *torus())
    save_mesh(folder / "d_big.ply", *perturbed_sphere(2, subdivisions=6))  # 82k faces: a model to be killed in
    return folder


def start_batch(models: Path, out: Path, *extra: str, cwd: Path) -> subprocess.Popen:
    """``warpcage batch`` in a new session (its own process group, workers included)."""
    argv = [sys.executable, "-m", "warpcage.cli", "batch", str(models), "-o", str(out), *OPTIONS, *extra]
    return subprocess.Popen(argv, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def run_batch_process(models: Path, out: Path, *extra: str, cwd: Path, prefix=()) -> subprocess.CompletedProcess:
    argv = [*prefix, sys.executable, "-m", "warpcage.cli", "batch", str(models), "-o", str(out), *OPTIONS, *extra]
    return subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=600)


def wait_for(condition, process: subprocess.Popen, limit: float = 300.0) -> None:
    tic = time.monotonic()
    while not condition():
        assert process.poll() is None, f"the batch ended before the kill point: {process.communicate()}"
        assert time.monotonic() - tic < limit, "the kill point never came"
        time.sleep(0.02)


def reports(out: Path) -> list[Path]:
    return sorted(out.glob("*.report.json"))


def kill_group(process: subprocess.Popen) -> None:
    os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=60)
    deadline = time.monotonic() + 30  # the workers die with the main process (PR_SET_PDEATHSIG)
    while _group_alive(process.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _group_alive(process.pid), "a worker of the killed batch lives on"


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def summary_rows(out: Path) -> list[dict]:
    with open(out / "summary.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def assert_complete(out: Path, names=NAMES) -> list[dict]:
    """Every model once in the summary, valid, its cage a closed mesh beside its report; nothing else."""
    rows = summary_rows(out)
    assert sorted(r["model"] for r in rows) == sorted(names)
    assert all(r["status"] == "valid" for r in rows), rows
    expected = {f"{n}.ply" for n in names} | {f"{n}.report.json" for n in names} | {"summary.csv", "summary.md"}
    assert {p.name for p in out.iterdir()} == expected  # no temporary file, no lock, nothing partial
    for name in names:
        V, F = load_mesh(out / f"{name}.ply")
        mesh = trimesh.Trimesh(V, F, process=False)
        assert mesh.is_watertight and mesh.volume > 0
        report = json.loads((out / f"{name}.report.json").read_text())
        assert report["valid"] and report["output"] == str(out / f"{name}.ply")
    return rows


def kill_points():
    """When to SIGKILL the batch: once it holds the folder, after its first model, after two, and in
    the middle of the big model (a worker with its own process, killed with the main one)."""
    return {
        "started": lambda out: (out / LOCK_NAME).exists(),
        "first_done": lambda out: len(reports(out)) >= 1,
        "two_done": lambda out: len(reports(out)) >= 2,
        "in_big": lambda out: len(reports(out)) >= 3,  # the big model is last, and takes seconds
    }


@pytest.mark.parametrize("point", list(kill_points()))
def test_sigkill_then_resume_finishes_every_model_once(models, tmp_path, point):
    out = tmp_path / "out"
    workers = "2" if point == "two_done" else "1"
    process = start_batch(models, out, "--workers", workers, cwd=tmp_path)
    wait_for(lambda: kill_points()[point](out), process)
    kill_group(process)
    assert not (out / "summary.csv").exists()
    kept = {p.name for p in reports(out)}
    done = run_batch_process(models, out, "--resume", "--workers", "1", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    rows = assert_complete(out)
    resumed = {r["model"] for r in rows if r["resumed"] == "True"}
    assert resumed == {name.removesuffix(".report.json") for name in kept}  # finished before: not redone


def test_resume_clears_what_a_kill_mid_write_leaves(models, tmp_path):
    """The states a kill between two writes leaves, made by hand: a temporary file of an atomic
    write, a cage without its report, a report cut short. The resumed batch removes or redoes them."""
    out = tmp_path / "out"
    first = run_batch_process(models, out, "--workers", "1", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    (out / ".warpcage-abc123.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 90")
    (out / "a_sphere.report.json").unlink()  # killed after the cage, before its report
    (out / "c_torus.report.json").write_text('{"valid": true, "inp')  # not possible with atomic writes, but cheap
    (out / "summary.csv").unlink()
    done = run_batch_process(models, out, "--resume", "--workers", "1", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    rows = {r["model"]: r for r in assert_complete(out)}
    assert rows["a_sphere"]["resumed"] == rows["c_torus"]["resumed"] == "False"
    assert rows["b_spot"]["resumed"] == rows["d_big"]["resumed"] == "True"


def test_second_batch_on_one_folder_is_refused(models, tmp_path):
    out = tmp_path / "out"
    first = start_batch(models, out, "--workers", "1", cwd=tmp_path)
    wait_for(lambda: (out / LOCK_NAME).exists() and (out / LOCK_NAME).read_text().strip().isdigit(), first)
    os.killpg(first.pid, signal.SIGSTOP)  # paused, holding the lock: it cannot finish before the second starts
    try:
        second = run_batch_process(models, out, "--workers", "1", cwd=tmp_path)
    finally:
        os.killpg(first.pid, signal.SIGCONT)
    assert second.returncode == 2
    message = second.stderr.strip()
    assert len(message.splitlines()) == 1 and "in use by another warpcage batch" in message
    assert f"pid {first.pid}" in message
    stdout, stderr = first.communicate(timeout=600)
    assert first.returncode == 0, stderr
    assert_complete(out)


def test_lock_of_a_dead_batch_is_taken(models, tmp_path):
    """A lock file left by a killed batch (its pid long gone) holds nothing: flock died with it."""
    out = tmp_path / "out"
    out.mkdir()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          cwd=tmp_path)
    (out / LOCK_NAME).write_text(dead.stdout)
    done = run_batch_process(models, out, "--workers", "1", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert_complete(out)


def test_lock_in_process(tmp_path):
    with OutputLock(str(tmp_path)):
        with pytest.raises(InputError, match=f"in use by another warpcage batch \\(pid {os.getpid()}\\)"):
            OutputLock(str(tmp_path)).acquire()
    assert not (tmp_path / LOCK_NAME).exists()
    with OutputLock(str(tmp_path)):  # free again
        pass


def test_earlier_cages_inside_the_input_folder_are_not_inputs(models, tmp_path):
    """Cages of cages: a batch writing inside its input folder, then another batch over that folder."""
    inputs = tmp_path / "in"
    shutil.copytree(models, inputs)
    (inputs / "d_big.ply").unlink()
    names = NAMES[:3]
    first = run_batch_process(inputs, inputs / "cages", "--workers", "1", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    assert_complete(inputs / "cages", names)
    again = run_batch_process(inputs, inputs / "cages", "--workers", "1", "--resume", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert_complete(inputs / "cages", names)
    other = run_batch_process(inputs, tmp_path / "other", "--workers", "1", cwd=tmp_path)
    assert other.returncode == 0, other.stderr
    assert_complete(tmp_path / "other", names)  # the same stems: no cage of a cage, no renaming


def _tmpfs_prefix(mount: Path, options: str) -> list[str]:
    """A command prefix running the rest in a user and mount namespace with a tmpfs at ``mount``,
    or skip where the system refuses one."""
    probe = subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "sh", "-c",
                            f"mount -t tmpfs -o {options} tmpfs '{mount}'"], capture_output=True, cwd=mount)
    if probe.returncode != 0:
        pytest.skip(f"no tmpfs in a user namespace here: {probe.stderr.decode(errors='replace').strip()}")
    return ["unshare", "--user", "--map-root-user", "--mount", "sh", "-c",
            f"mount -t tmpfs -o {options} tmpfs '{mount}' && exec \"$@\"", "sh"]


@pytest.mark.parametrize("options, reason", [("ro,size=1m", "not writable"), ("size=32k", "cannot take files")])
def test_read_only_or_full_folder_is_one_line_before_any_work(models, tmp_path, options, reason):
    out = tmp_path / "out"
    out.mkdir()
    done = run_batch_process(models, out, "--workers", "1", cwd=tmp_path, prefix=_tmpfs_prefix(out, options))
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and reason in lines[0] and str(out) in lines[0], done.stderr
    assert "[1/" not in done.stderr  # no model was started


class InlineExecutor:
    """The jobs in this process, one by one, failures as ProcessExecutor reports them."""

    def run(self, fn, jobs, timeout=None):
        for job in jobs:
            try:
                yield job, fn(job, TEST_DEVICE)
            except Exception as exc:
                yield job, Failure("error", f"{type(exc).__name__}: {exc}", 0.0)


class FillingDisk:
    """``os.fdopen`` whose files take ``budget`` bytes in all, then raise ENOSPC, as a full disk."""

    def __init__(self, budget: int):
        self.left = budget
        self.real = os.fdopen

    def __call__(self, fd, mode="r", *args, **kwargs):
        handle = self.real(fd, mode, *args, **kwargs)
        if "w" not in mode:
            return handle
        disk, write = self, handle.write

        def limited(data):
            if len(data) > disk.left:
                disk.left = 0
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            disk.left -= len(data)
            return write(data)

        handle.write = limited
        return handle


def test_disk_full_half_way_leaves_only_whole_files(models, tmp_path, monkeypatch):
    inputs = sorted(p for p in models.iterdir() if p.stem != "d_big")
    out = tmp_path / "out"
    out.mkdir()
    jobs = plan_jobs([str(p) for p in inputs], [p.stem for p in inputs], str(out),
                     {"vertices": 80}, "ply")
    run_model(jobs[0], TEST_DEVICE)  # the size of one model's files
    one_model = sum(p.stat().st_size for p in out.iterdir())
    for p in out.iterdir():
        p.unlink()
    monkeypatch.setattr(os, "fdopen", FillingDisk(int(one_model * 1.5)))
    with pytest.raises(OutputWriteError, match="No space left on device.*--resume"):
        run_batch(jobs, InlineExecutor(), quiet=True)
    monkeypatch.undo()
    left = {p.name for p in out.iterdir()}
    assert not [n for n in left if n.startswith(".")]  # no temporary file
    assert left == {f"{jobs[0].name}.ply", f"{jobs[0].name}.report.json"}  # the second model's cage went too
    V, F = load_mesh(out / f"{jobs[0].name}.ply")
    assert len(F) > 0 and np.isfinite(V).all()
    json.loads((out / f"{jobs[0].name}.report.json").read_text())


def test_summary_on_a_full_disk_is_one_line_and_no_file(models, tmp_path, monkeypatch, capsys):
    """The workers write every cage; the batch's own last writes, the summary, find the disk full."""
    out = tmp_path / "out"
    monkeypatch.setattr(os, "fdopen", FillingDisk(0))
    code = cli.main(["batch", str(models / "c_torus.obj"), "-o", str(out), *OPTIONS, "--workers", "1", "-q"])
    err = capsys.readouterr().err.strip()
    assert code == 1 and len(err.splitlines()) == 1 and "could not write the summary" in err
    assert {p.name for p in out.iterdir()} == {"c_torus.ply", "c_torus.report.json"}


def test_remove_leftovers_takes_only_temporary_files(tmp_path):
    for name in (".warpcage-x.ply", ".warpcage-probe-1", "a.ply", ".hidden", LOCK_NAME):
        (tmp_path / name).write_text("x")
    removed = remove_leftovers(str(tmp_path))
    assert sorted(Path(p).name for p in removed) == [".warpcage-probe-1", ".warpcage-x.ply"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([".hidden", "a.ply", LOCK_NAME])

