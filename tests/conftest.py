"""Shared fixtures: the real-model folder and the Warp device under test."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import warp as wp

from warpcage.device import init_warp

MODELS_DIR = Path(os.environ.get("WARPCAGE_MODELS", Path(__file__).resolve().parents[1] / ".." / "shared" / "models")).resolve()
# The Warp device the tests run on: the CPU in CI; ``WARPCAGE_TEST_DEVICE=cuda:0`` runs the same tests on a GPU.
TEST_DEVICE = os.environ.get("WARPCAGE_TEST_DEVICE", "cpu")


def pytest_configure(config):
    wp.config.log_level = wp.LOG_WARNING
    init_warp()  # wp.init() without Warp's note that there is no CUDA driver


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
def device() -> str:
    """The Warp device under test (``WARPCAGE_TEST_DEVICE``, default ``cpu``)."""
    return TEST_DEVICE


@pytest.fixture(autouse=True)
def test_device():
    with wp.ScopedDevice(TEST_DEVICE):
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
