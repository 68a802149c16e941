"""Shared fixtures: the real-model folder and the Warp set-up for CPU tests."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import warp as wp

MODELS_DIR = Path(os.environ.get("WARPCAGE_MODELS", Path(__file__).resolve().parents[1] / ".." / "shared" / "models")).resolve()


def pytest_configure(config):
    wp.config.log_level = wp.LOG_WARNING
    wp.init()


@pytest.fixture(scope="session")
def models_dir() -> Path:
    """The folder of real test meshes (``WARPCAGE_MODELS``, default ``../shared/models``)."""
    if not (MODELS_DIR / "manifest.json").is_file():
        pytest.skip(f"no test models at {MODELS_DIR} (set WARPCAGE_MODELS)")
    return MODELS_DIR


@pytest.fixture(scope="session")
def manifest(models_dir) -> dict:
    return {entry["name"]: entry for entry in json.loads((models_dir / "manifest.json").read_text())}


@pytest.fixture(autouse=True)
def cpu_device():
    with wp.ScopedDevice("cpu"):
        yield
