"""Shared fixtures: the real-model folder and the Warp devices under test.

Two kinds of tests, two device rules (as Warp's own suite registers a test once per device):

* tests marked ``every_device`` (kernel- and query-level modules set ``pytestmark``) run once per
  device Warp sees: ``cpu`` always, ``cuda:0`` and further GPUs where present. Their ids carry the
  device (``test_x[cpu]``, ``test_x[cuda_0]``); the ``device`` fixture gives its name.
* every other test (end to end: the pipeline, the CLI, batch) runs once, on ``TEST_DEVICE``.

``WARPCAGE_TEST_DEVICE`` (one name, or a comma list such as ``cpu,cuda:0``) overrides both: the
``every_device`` tests run on the listed devices only, the others on the first. Unset, the others
run on the CPU, so on a machine without a GPU every test runs exactly once, on the CPU.
``WARPCAGE_TEST_DEVICE=cuda:0 pytest`` runs the whole suite on the GPU.
"""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

if importlib.util.find_spec("bpy") is not None:  # Blender before pymeshlab (tests/blender_env.py says why)
    import blender_env  # noqa: F401

import pytest
import warp as wp

from warpcage.device import init_warp

MODELS_DIR = Path(
    os.environ.get("WARPCAGE_MODELS", Path(__file__).resolve().parents[1] / ".." / "shared" / "models")
).resolve()
# The devices named by WARPCAGE_TEST_DEVICE, if any; the first is the end-to-end tests' device.
REQUESTED_DEVICES = [name.strip() for name in os.environ.get("WARPCAGE_TEST_DEVICE", "").split(",") if name.strip()]
# The Warp device the end-to-end tests run on: the CPU in CI; ``WARPCAGE_TEST_DEVICE=cuda:0`` runs them on a GPU.
TEST_DEVICE = REQUESTED_DEVICES[0] if REQUESTED_DEVICES else "cpu"


def devices_under_test() -> list[str]:
    """The devices an ``every_device`` test runs on: those requested, else every device Warp sees."""
    if REQUESTED_DEVICES:
        return list(REQUESTED_DEVICES)
    return ["cpu"] + [str(d) for d in wp.get_cuda_devices()]


def device_id(name: str) -> str:
    """The device's part of a test id: ``cpu``, ``cuda_0`` (as Warp's tests name them)."""
    return name.replace(":", "_")


def pytest_configure(config):
    wp.config.log_level = wp.LOG_WARNING
    init_warp()  # wp.init() without Warp's note that there is no CUDA driver
    config.addinivalue_line("markers", "every_device: run the test once per Warp device (ids carry the device)")
    for name in REQUESTED_DEVICES:  # a mistyped or missing device fails the session, not each test
        try:
            wp.get_device(name)
        except Exception as error:
            raise pytest.UsageError(f"WARPCAGE_TEST_DEVICE names {name!r}, which Warp cannot use: {error}") from None


def pytest_generate_tests(metafunc):
    """Parametrise ``every_device`` tests over the devices (module scope: module fixtures per device)."""
    if metafunc.definition.get_closest_marker("every_device") is not None:
        devices = devices_under_test()
        metafunc.parametrize("warp_device", devices, ids=[device_id(d) for d in devices], scope="module")


@pytest.fixture(scope="session")
def models_dir() -> Path:
    """The folder of real test meshes (``WARPCAGE_MODELS``, default ``../shared/models``)."""
    if not (MODELS_DIR / "manifest.json").is_file():
        pytest.skip(f"no test models at {MODELS_DIR} (set WARPCAGE_MODELS)")
    return MODELS_DIR


@pytest.fixture(scope="session")
def manifest(models_dir) -> dict:
    return {entry["name"]: entry for entry in json.loads((models_dir / "manifest.json").read_text())}


@pytest.fixture(scope="session")
def warp_device() -> str:
    """The device of the test: ``TEST_DEVICE``, or for ``every_device`` tests each device in turn."""
    return TEST_DEVICE


@pytest.fixture(scope="module")
def device(warp_device) -> str:
    """The Warp device under test, by name (see the module's docstring)."""
    return warp_device


@pytest.fixture(autouse=True)
def test_device(warp_device):
    with wp.ScopedDevice(warp_device):
        yield


@pytest.fixture
def verify_fails(monkeypatch):
    """Make every verification in the pipeline report one self-intersecting cage face."""
    import numpy as np

    import warpcage.pipeline

    real = warpcage.pipeline.verify_cage

    def failing(*args, **kwargs):
        check = real(*args, **kwargs)
        check.counts["self_intersections"] = 1
        check.details["self_intersecting_faces"] = np.array([0])
        check.valid = False
        return check

    monkeypatch.setattr(warpcage.pipeline, "verify_cage", failing)
