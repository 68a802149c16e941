"""Row-split launches give the plain launch's result, bit for bit, on any number of threads (on
every Warp device: on CUDA a row launch is one plain launch, and must give the same)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

import warpcage.launch as launch
from warpcage.device import device_mesh
from warpcage.kernels.winding import nearest_points, winding_numbers

from synthetic import icosphere

pytestmark = pytest.mark.every_device


def _nearest(points, mesh, split: bool):
    k, device = len(points), mesh.device
    outs = [wp.empty(k, dtype=wp.vec3d, device=device), wp.empty(k, dtype=wp.vec3d, device=device),
            wp.empty(k, dtype=wp.int32, device=device), wp.empty(k, dtype=wp.int32, device=device)]
    inputs = [mesh.view, wp.array(points, dtype=wp.vec3d, device=device), 1.0e30, 1]
    if split:
        launch.launch_rows(nearest_points, k, inputs, outs,
                           rows=("points", "out_nearest", "out_normal", "out_inside", "out_face"), device=device)
    else:
        wp.launch(nearest_points, dim=k, inputs=inputs, outputs=outs, device=device)
    return [o.numpy() for o in outs]


@pytest.mark.parametrize("threads", ["1", "2", "3", "7"])
def test_split_launch_is_the_plain_launch(monkeypatch, threads, device):
    monkeypatch.setenv("WARPCAGE_CPU_THREADS", threads)
    monkeypatch.setattr(launch, "MIN_ROWS_PER_CHUNK", 100)  # split even this small launch
    V, F = icosphere(2)
    mesh = device_mesh(V, F, winding=True, device=device)
    points = np.random.default_rng(int(threads)).normal(size=(1001, 3))
    for plain, split in zip(_nearest(points, mesh, False), _nearest(points, mesh, True)):
        np.testing.assert_array_equal(plain, split)


def test_split_launch_of_exact_winding_numbers(monkeypatch, device):
    monkeypatch.setenv("WARPCAGE_CPU_THREADS", "4")
    monkeypatch.setattr(launch, "MIN_ROWS_PER_CHUNK", 10)
    V, F = icosphere(1)
    points = np.random.default_rng(1).uniform(-1.5, 1.5, size=(333, 3))
    args = [wp.array(points, dtype=wp.vec3d, device=device), wp.array(V, dtype=wp.vec3d, device=device),
            wp.array(F.astype(np.int32), dtype=wp.vec3i, device=device)]
    plain = wp.empty(len(points), dtype=wp.float64, device=device)
    split = wp.empty(len(points), dtype=wp.float64, device=device)
    wp.launch(winding_numbers, dim=len(points), inputs=args, outputs=[plain], device=device)
    launch.launch_rows(winding_numbers, len(points), args, [split], rows=("points", "out_winding"), device=device)
    np.testing.assert_array_equal(plain.numpy(), split.numpy())
    assert 0 < (split.numpy() > 0.5).sum() < len(points)  # both inside and outside points


def test_unknown_row_names_are_refused():
    with pytest.raises(ValueError, match="no arguments"):
        launch.launch_rows(winding_numbers, 1, [], [], rows=("queries",))


def test_cpu_threads_follows_the_environment(monkeypatch):
    monkeypatch.setenv("WARPCAGE_CPU_THREADS", "3")
    assert launch.cpu_threads() == 3
    monkeypatch.delenv("WARPCAGE_CPU_THREADS")
    assert launch.cpu_threads() >= 1


@wp.kernel
def _rows_from_first(first: int, out: wp.array(dtype=wp.int32)):
    out[first + wp.tid()] = first + wp.tid()


@pytest.mark.parametrize("threads", ["1", "2", "5"])
def test_split_launch_passes_each_chunk_its_first_row(monkeypatch, threads, device):
    """A kernel that reads its row from ``first + wp.tid()`` covers every row once, uncut arrays."""
    monkeypatch.setenv("WARPCAGE_CPU_THREADS", threads)
    out = wp.full(1001, -1, dtype=wp.int32, device=device)
    launch.launch_rows(_rows_from_first, 1001, [0], [out], rows=(), first="first", min_rows=10, device=device)
    np.testing.assert_array_equal(out.numpy(), np.arange(1001))


def test_split_evaluation_of_candidates_is_the_plain_one(monkeypatch, device):
    """Step 3's candidate test, split across threads, flags every candidate as one launch does."""
    from warpcage.device import device_cage
    from warpcage.resolve import test_candidates
    from warpcage.topology import vertex_move_fans

    V, F = icosphere(3)
    cage_V, cage_F = icosphere(2, radius=1.05)
    model = device_mesh(V, F, winding=True, device=device)
    cage = device_cage(cage_V, cage_F, device=device)
    fans = vertex_move_fans(cage.V, cage.F, np.arange(0, len(cage_V), 3))
    dirs = -cage.V[fans.apex_vertex] * 0.04  # inwards, into the model after a few steps
    runs = []
    for threads, rows in (("1", 10**9), ("3", 8)):
        monkeypatch.setenv("WARPCAGE_CPU_THREADS", threads)
        monkeypatch.setattr(launch, "MIN_COSTLY_ROWS_PER_CHUNK", rows)
        monkeypatch.setattr("warpcage.resolve.MIN_COSTLY_ROWS_PER_CHUNK", rows)
        runs.append(test_candidates(cage, fans, fans.start, dirs, np.ones(len(fans)), 6, model))
    for plain, split in zip(*runs):
        np.testing.assert_array_equal(plain, split)
    assert runs[0][0].any() and not runs[0][0].all()  # some candidates hit the model, some do not


def test_the_thread_pool_is_kept_and_follows_the_thread_count(monkeypatch):
    """One pool serves every split launch of a process; a new one when the thread count changes."""
    from warpcage import launch

    monkeypatch.setenv("WARPCAGE_CPU_THREADS", "3")
    first = launch._pool()
    assert launch._pool() is first and first._max_workers == 2  # the calling thread runs a chunk too
    monkeypatch.setenv("WARPCAGE_CPU_THREADS", "4")
    assert launch._pool() is not first
