"""The entry points called from several threads at once: the same results as one call after another.

``generate_cage``, ``bind``, ``deform`` and ``verify_files`` run in threads of this process on
inputs of every kind (the paper's start and the envelope's, closed, open, several overlapping
parts), started together behind a barrier so that their stages overlap; each result is compared
with the same call made alone, bit for bit. ``warpcage.locks`` names what is serialized; the
device lease (``device.use_device``) is checked here with a stand-in for Warp's current device.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

import warpcage
from conftest import TEST_DEVICE
from synthetic import icosphere, perturbed_sphere, torus
from warpcage import device as device_module
from warpcage import transfers
from warpcage.data import bundled_model
from warpcage.mesh import load_mesh, save_mesh
from warpcage.verify_files import verify_files

THREADS = 4


def _open_sphere():
    V, F = perturbed_sphere(3, subdivisions=3)
    return V, F[V[F].mean(axis=1)[:, 2] < 0.6]  # a cap cut off: an open model


def _overlapping_parts():
    V, F = icosphere(3)
    return np.concatenate([V, V + (0.7, 0.1, 0.0)]), np.concatenate([F, F + len(V)])


CASES = {  # name -> (V, F, options): both starts, closed, open and several parts
    "spot": (*load_mesh(bundled_model()), {"vertices": 120}),
    "torus": (*torus(), {"faces": 300}),
    "open": (*_open_sphere(), {"vertices": 100}),
    "parts": (*_overlapping_parts(), {"faces": 200}),
    "bumpy": (*perturbed_sphere(5, subdivisions=4), {"vertices": 150, "weights": "loose"}),
}


def in_threads(calls: list, threads: int = THREADS) -> list:
    """``[call() for call in calls]``, run by ``threads`` threads that start together."""
    results, errors = [None] * len(calls), []
    barrier = threading.Barrier(threads)
    lock = threading.Lock()
    todo = list(range(len(calls)))

    def worker():
        barrier.wait()
        while True:
            with lock:
                if not todo:
                    return
                i = todo.pop(0)
            try:
                results[i] = calls[i]()
            except BaseException as error:  # noqa: B036 - reported below, with its call
                errors.append((i, error))

    pool = [threading.Thread(target=worker) for _ in range(threads)]
    for t in pool:
        t.start()
    for t in pool:
        t.join()
    assert not errors, errors
    return results


def _cage(name):
    V, F, options = CASES[name]
    return lambda: warpcage.generate_cage(V, F, device=TEST_DEVICE, **options)


@pytest.fixture(scope="module")
def alone():
    """Each case's cage, made alone."""
    return {name: _cage(name)() for name in CASES}


def test_the_cases_cover_both_starts_and_are_valid(alone):
    assert all(result.valid for result in alone.values())
    sources = {name: result.report.attempts[-1]["strategy"] for name, result in alone.items()}
    assert "envelope" in sources.values() and "paper" in sources.values(), sources


def test_generate_cage_in_threads_gives_the_cages_made_alone(alone):
    names = list(CASES) * 2  # each case twice: the same model in two threads at once too
    results = in_threads([_cage(name) for name in names])
    for name, result in zip(names, results):
        V, F = result.numpy()
        assert np.array_equal(V, alone[name].numpy()[0]) and np.array_equal(F, alone[name].numpy()[1]), name
        assert result.valid and result.report.checks == alone[name].report.checks, name


def test_transfer_counts_are_the_calling_threads(alone):
    """A run's transfer records count its own copies only, however many runs go on beside it."""
    results = in_threads([_cage("spot")] * THREADS)
    expected = alone["spot"].report.resolve["transfers"]
    assert all(r.report.resolve["transfers"] == expected for r in results)


def test_bind_and_deform_in_threads(alone):
    model_V, _, _ = CASES["spot"]
    cage_V, cage_F = alone["spot"].numpy()
    rng = np.random.default_rng(0)
    poses = [cage_V + rng.normal(scale=0.01, size=cage_V.shape) for _ in range(6)]

    def bind_and_deform(method, pose):
        return lambda: warpcage.deform(warpcage.bind(model_V, cage_V, cage_F, method=method, device=TEST_DEVICE), pose)

    calls = [bind_and_deform(method, pose) for method in ("mvc", "green") for pose in poses]
    expected = [call() for call in calls]
    for got, want in zip(in_threads(calls), expected):
        assert np.array_equal(np.asarray(got), np.asarray(want))


def test_verify_files_in_threads(alone, tmp_path):
    paths = {}
    for name, (V, F, _) in CASES.items():
        paths[name] = (tmp_path / f"{name}.ply", tmp_path / f"{name}_cage.ply")
        save_mesh(paths[name][0], V, F)
        save_mesh(paths[name][1], *alone[name].numpy())
    calls = [lambda p=p: verify_files(*p, device=TEST_DEVICE) for p in paths.values()]
    for got, want in zip(in_threads(calls), [call() for call in calls]):
        assert got.valid and got.counts == want.counts


# ---------------------------------------------------------------------------------------------
# the device lease, with a stand-in for Warp's current device (the CPU is the only device in CI)


class FakeWarp:
    """``wp.get_device`` and ``wp.set_device`` of one current device, a string."""

    def __init__(self, current):
        self.current, self.history = current, []

    def get_device(self, ident=None):
        return self.current if ident is None else ident

    def set_device(self, ident):
        self.current = ident
        self.history.append(ident)


@pytest.fixture
def fake_warp(monkeypatch):
    fake = FakeWarp("users-device")
    monkeypatch.setattr(device_module, "wp", fake)
    return fake


def test_lease_puts_the_callers_device_back_after_interleaved_scopes(fake_warp):
    """Thread a enters, b enters, a leaves, b leaves: ``wp.ScopedDevice`` would leave a's device
    current; the lease puts back the device current before either."""
    lease = device_module._Lease()
    entered, a_left = threading.Event(), threading.Event()

    def a():
        previous = lease.enter("cpu")
        entered.set()
        b_in.wait()
        lease.leave(previous)
        a_left.set()

    def b():
        entered.wait()
        previous = lease.enter("cpu")
        b_in.set()
        a_left.wait()
        assert fake_warp.current == "cpu"  # a has left: b's device is still current
        lease.leave(previous)

    b_in = threading.Event()
    threads = [threading.Thread(target=a), threading.Thread(target=b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert fake_warp.current == "users-device"
    assert lease.holders == {} and lease.device is None


def test_lease_makes_another_device_wait_until_the_first_is_left(fake_warp):
    lease = device_module._Lease()
    first = lease.enter("cuda:0")
    seen = []

    def other():
        previous = lease.enter("cpu")
        seen.append(fake_warp.current)
        lease.leave(previous)

    t = threading.Thread(target=other)
    t.start()
    t.join(timeout=0.3)
    assert t.is_alive() and not seen  # waits while cuda:0 is held
    lease.leave(first)
    t.join(timeout=5)
    assert seen == ["cpu"] and fake_warp.current == "users-device"


def test_lease_allows_a_nested_switch_and_switches_back(fake_warp):
    lease = device_module._Lease()
    outer = lease.enter("cpu")
    inner = lease.enter("cuda:0")
    assert fake_warp.current == "cuda:0"
    lease.leave(inner)
    assert fake_warp.current == "cpu"
    lease.leave(outer)
    assert fake_warp.current == "users-device"


def test_use_device_restores_warps_device_when_the_scope_raises():
    before = device_module.wp.get_device()
    with pytest.raises(RuntimeError):
        with device_module.use_device(TEST_DEVICE):
            raise RuntimeError("inside")
    assert device_module.wp.get_device() == before and device_module._lease.holders == {}


def test_counts_are_per_thread():
    before = transfers.counts()
    done = threading.Event()

    def elsewhere():
        transfers.upload(np.zeros(4), device_module.wp.float64, device="cpu")
        done.set()

    t = threading.Thread(target=elsewhere)
    t.start()
    t.join()
    assert done.is_set() and transfers.counts().minus(before).uploads == 0


# ---------------------------------------------------------------------------------------------
# a fresh process whose first use of warpcage is on a thread that then ends (warpcage.locks)

FIRST_USE_ON_A_THREAD = """
import sys, threading
import warpcage
from warpcage.data import bundled_model

def run():
    V, F = warpcage.load_mesh(bundled_model())
    result = warpcage.generate_cage(V, F, vertices=60, device=sys.argv[1])
    print("valid" if result.valid else "invalid")

threads = [threading.Thread(target=run) for _ in range(2)]
for t in threads:
    t.start()
for t in threads:
    t.join()
"""


def test_first_use_on_threads_that_end_leaves_a_sound_process(tmp_path):
    """pymeshlab's and Warp's libraries first loaded by a thread that ends had corrupted the heap,
    found when the process exited (signal 6)."""
    import subprocess
    import sys

    script = tmp_path / "first_use.py"
    script.write_text(FIRST_USE_ON_A_THREAD)
    done = subprocess.run([sys.executable, str(script), TEST_DEVICE], capture_output=True, text=True, timeout=600,
                          cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["valid", "valid"] and "malloc" not in done.stderr, done.stderr[-2000:]


def test_every_kernel_module_a_run_launches_is_loaded_before_it(alone):
    """Warp loads a module on its first launch, and two threads loading one at once break the
    launches of the first (``device.load_kernels``): every module the cases above launched (both
    starts, binding and deformation by both methods) is one that the entry points load first."""
    try:
        from warp._src.context import user_modules
    except ImportError:
        pytest.skip("this Warp keeps its modules elsewhere")
    V, F, _ = CASES["spot"]
    cage_V, cage_F = alone["spot"].numpy()
    for method in ("mvc", "green"):
        warpcage.deform(warpcage.bind(V, cage_V, cage_F, method=method, device=TEST_DEVICE), cage_V)
    launched = {name for name, module in user_modules.items() if module.execs and name.startswith("warp")}
    preloaded = {m for m in launched if m.startswith("warpcage.kernels.")} | set(device_module.WARP_KERNEL_MODULES)
    assert launched and launched <= preloaded, launched - preloaded
    assert device_module.wp.get_device(TEST_DEVICE).alias in device_module._kernels_loaded
