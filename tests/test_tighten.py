"""Pulling outlying cage vertices in: only the outliers move, they end near the median clearance,
and the cage stays valid."""

from __future__ import annotations

import numpy as np
import pytest

from warpcage.audit import audit_cage
from warpcage.device import device_mesh
from warpcage.tighten import OUTLIER_FACTOR, pull_in, tighten_outliers

from synthetic import icosphere


def _sphere_and_spiky_cage(spikes):
    V, F = icosphere(3)
    cage_V, cage_F = icosphere(2, radius=1.1)
    cage_V[spikes] *= 1.6 / 1.1  # 0.6 out, six times the others' 0.1
    return V, F, cage_V, cage_F


def test_only_outliers_move_and_end_near_the_median_clearance():
    spikes = np.array([0, 5])
    V, F, cage_V, cage_F = _sphere_and_spiky_cage(spikes)
    model = device_mesh(V, F, winding=True)
    out_V, out_F, record = tighten_outliers(cage_V, cage_F, model)
    assert record["outliers"] == 2 and record["moved"] == 2
    np.testing.assert_array_equal(out_F, cage_F)  # moves change positions only
    per_batch = record["transfers"]["per_iteration"]
    assert sum(per_batch["bvh_builds"]) == 0 and sum(per_batch["bvh_refits"]) >= 1  # refitted, not rebuilt
    others = np.setdiff1d(np.arange(len(cage_V)), spikes)
    np.testing.assert_array_equal(out_V[others], cage_V[others])
    radius = np.linalg.norm(out_V[spikes], axis=1)
    assert np.all(radius < 1.0 + OUTLIER_FACTOR * 0.1 * 0.5), radius  # well inside the outlier bound
    assert np.all(radius > 1.0)
    pytest.importorskip("pymeshlab", reason="the independent audit needs pymeshlab")
    assert audit_cage(cage_V, cage_F, V, F)["valid"]  # a valid cage before, and after
    assert audit_cage(out_V, out_F, V, F)["valid"]


def test_an_even_cage_is_left_alone():
    V, F = icosphere(3)
    cage_V, cage_F = icosphere(2, radius=1.1)
    out_V, out_F, record = tighten_outliers(cage_V, cage_F, device_mesh(V, F, winding=True))
    assert record["outliers"] == 0 and record["moved"] == 0
    np.testing.assert_array_equal(out_V, cage_V)


def test_a_move_that_would_cross_the_model_is_not_made():
    """Asked to end 0.2 inside the model, every vertex stops at a clear position outside it."""
    V, F = icosphere(3)
    cage_V, cage_F = icosphere(2, radius=1.3)
    model = device_mesh(V, F, winding=True)
    out_V, out_F, moves = pull_in(cage_V, cage_F, model, -0.2, np.arange(len(cage_V)), rounds=2, steps=8,
                                  rng=np.random.default_rng(0))
    assert moves > 0
    assert np.linalg.norm(out_V, axis=1).min() > 0.99
    pytest.importorskip("pymeshlab", reason="the independent audit needs pymeshlab")
    assert audit_cage(out_V, out_F, V, F)["valid"]
