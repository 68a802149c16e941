"""``warpcage batch --scheduler`` on a real Dask cluster: a scheduler and workers started as their own
processes, the ordinary way (``dask scheduler``, ``dask worker ADDRESS --nthreads 2``), on loopback.

Workers with two threads each run two cages at once in one process (``warpcage.locks`` says what is
serialized there); the batch must give every cage, valid and the same as a local batch's, with no
worker restarted. A worker killed mid-batch is restarted by its nanny and its tasks run again
elsewhere: still every cage, each written once.
"""

from __future__ import annotations

import csv
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import TEST_DEVICE
from synthetic import icosphere, perturbed_sphere, torus
from warpcage.data import bundled_model
from warpcage.mesh import save_mesh

pytest.importorskip("distributed")

OPTIONS = ["--vertices", "80", "--device", TEST_DEVICE, "-q"]
START_SECONDS = 120  # for the scheduler and the workers to come up (a cold machine imports slowly)


def _models(folder: Path, copies: int) -> list[str]:
    """Closed, open and several-part models (both starts), ``copies`` of each under new names."""
    V, F = perturbed_sphere(2, subdivisions=3)
    opened = F[V[F].mean(axis=1)[:, 0] < 0.7]
    ball_V, ball_F = icosphere(2)
    parts = np.concatenate([ball_V, ball_V + 0.8]), np.concatenate([ball_F, ball_F + len(ball_V)])
    shapes = {"sphere": (V, F), "open": (V, opened), "torus": torus(), "parts": parts}
    names = []
    for k in range(copies):
        shutil.copy(bundled_model(), folder / f"spot{k}.ply")
        names.append(f"spot{k}")
        for name, shape in shapes.items():
            save_mesh(folder / f"{name}{k}.ply", *shape)
            names.append(f"{name}{k}")
    return names


class Cluster:
    """A scheduler and ``workers`` worker processes (nannies) of ``threads`` threads each."""

    def __init__(self, folder: Path, workers: int, threads: int):
        self.file = folder / "scheduler.json"
        env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
        dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
        self.scheduler = subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                           "--scheduler-file", str(self.file)], env=env, cwd=folder,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                          start_new_session=True)
        worker = [sys.executable, "-m", "distributed.cli.dask_worker"]
        self.workers = subprocess.Popen([*worker, "--scheduler-file", str(self.file), "--nworkers", str(workers),
                                         "--nthreads", str(threads), "--host", "127.0.0.1", "--no-dashboard"],
                                        env=env, cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                        start_new_session=True)
        from dask.distributed import Client

        tic = time.monotonic()
        while not self.file.exists():
            assert time.monotonic() - tic < START_SECONDS, "the scheduler did not start"
            time.sleep(0.1)
        self.client = Client(scheduler_file=str(self.file), timeout=START_SECONDS)
        self.client.wait_for_workers(workers, timeout=START_SECONDS)
        self.address = self.client.scheduler.address

    def worker_pids(self) -> dict[str, int]:
        return self.client.run(os.getpid)

    def close(self):
        self.client.close()
        for process in (self.workers, self.scheduler):
            try:
                os.killpg(process.pid, signal.SIGTERM)
                process.wait(timeout=30)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                os.killpg(process.pid, signal.SIGKILL)


@pytest.fixture
def cluster(tmp_path):
    made = Cluster(tmp_path, workers=2, threads=2)
    yield made
    made.close()


def batch(models: Path, out: Path, *extra: str, address: str | None = None) -> subprocess.Popen:
    argv = [sys.executable, "-m", "warpcage.cli", "batch", str(models), "-o", str(out), *OPTIONS, *extra]
    if address:
        argv += ["--scheduler", address]
    # Run outside the checkout: ``-m`` puts the working directory first on sys.path, and the checkout's
    # ``warpcage/`` (without ``kernels/``, which installs as ``warpcage.kernels``) would shadow the install.
    return subprocess.Popen(argv, cwd=out.parent, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def rows(out: Path) -> list[dict]:
    with open(out / "summary.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def test_workers_of_two_threads_make_every_cage_and_none_restarts(cluster, tmp_path):
    models = tmp_path / "models"
    models.mkdir()
    names = _models(models, copies=2)
    local = batch(models, tmp_path / "local", "--workers", "1")
    before = cluster.worker_pids()
    remote = batch(models, tmp_path / "dask", address=cluster.address)
    for process in (remote, local):
        _, err = process.communicate(timeout=900)
        assert process.returncode == 0, err
    got = rows(tmp_path / "dask")
    assert sorted(r["model"] for r in got) == sorted(names)
    assert all(r["status"] == "valid" for r in got), got
    assert cluster.worker_pids() == before, "a worker was restarted"
    for name in names:  # threads in one worker give the cages one process alone gives
        assert (tmp_path / "dask" / f"{name}.ply").read_bytes() == (tmp_path / "local" / f"{name}.ply").read_bytes()


def test_a_worker_killed_mid_batch_is_survived(cluster, tmp_path):
    models = tmp_path / "models"
    models.mkdir()
    names = _models(models, copies=3)
    out = tmp_path / "dask"
    process = batch(models, out, address=cluster.address)
    tic = time.monotonic()
    while len(list(out.glob("*.report.json"))) < 2:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() - tic < 600, "no cage came"
        time.sleep(0.05)
    victim = next(iter(cluster.worker_pids().values()))
    os.kill(victim, signal.SIGKILL)
    _, err = process.communicate(timeout=900)
    assert process.returncode == 0, (err, rows(out) if (out / "summary.csv").exists() else "no summary")
    got = rows(out)
    assert sorted(r["model"] for r in got) == sorted(names)  # each once
    assert all(r["status"] == "valid" for r in got), got
    assert {p.name for p in out.iterdir()} == ({f"{n}.ply" for n in names} | {f"{n}.report.json" for n in names}
                                                | {"summary.csv", "summary.md"})
