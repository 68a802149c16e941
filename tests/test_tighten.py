"""Pulling outlying cage vertices in: only the outliers move, they end near the median clearance,
and the cage stays valid."""

from __future__ import annotations

import numpy as np
import pytest

from warpcage.audit import audit_cage
from warpcage.device import device_mesh
from warpcage.queries import cage_self_hits, faces_hitting, nearest_on
from warpcage.device import device_cage
from warpcage.geometry import vertex_normals
from warpcage.tighten import (ENVELOPE_AIM, ENVELOPE_SLACK, OUTLIER_FACTOR, pull_in, tighten_envelope, tighten_outliers,
                              traced_targets)

from synthetic import icosphere, perturbed_sphere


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


def _clearance(model, V):
    nearest, _, _ = nearest_on(model, V, with_sign=False, normals=False)
    return np.linalg.norm(nearest - V, axis=1)


def test_envelope_cage_is_pulled_in_to_the_papers_distance():
    """A cage 0.3 off a bumpy sphere, pulled in to 0.05: all at once, still clear of the model and of
    itself, every vertex nearer, most of them near 0.05; the same result on a second run."""
    V, F = perturbed_sphere(3, subdivisions=3)
    model = device_mesh(V, F, winding=True)
    cage_V, cage_F = icosphere(2, radius=1.4)
    before = _clearance(model, cage_V)
    out_V, out_F, record = tighten_envelope(cage_V, cage_F, model, 0.05)
    np.testing.assert_array_equal(out_F, cage_F)
    after = _clearance(model, out_V)
    assert record["candidates"] == int((before > ENVELOPE_SLACK * ENVELOPE_AIM * 0.05).sum()) and record["moved"] > 0
    assert record["aim"] == pytest.approx(ENVELOPE_AIM * 0.05)
    assert np.all(after <= before + 1e-12) and np.median(after) < 0.5 * np.median(before)
    assert np.all(after > 0)
    moved = device_mesh(out_V, out_F)
    assert not np.any(cage_self_hits(moved) >= 0)
    assert not np.any(faces_hitting(model, out_V, out_F) >= 0)
    again, _, _ = tighten_envelope(cage_V, cage_F, model, 0.05)
    np.testing.assert_array_equal(again, out_V)  # deterministic
    pytest.importorskip("pymeshlab", reason="the independent audit needs pymeshlab")
    assert audit_cage(out_V, out_F, V, F)["valid"]


def test_envelope_pull_stops_at_the_model():
    """Asked to end inside the model (a negative distance), no vertex crosses it."""
    V, F = icosphere(3)
    model = device_mesh(V, F, winding=True)
    cage_V, cage_F = icosphere(2, radius=1.3)
    out_V, out_F, record = tighten_envelope(cage_V, cage_F, model, -0.2)
    assert record["moved"] > 0
    assert np.linalg.norm(out_V, axis=1).min() > 0.99
    assert not np.any(faces_hitting(model, out_V, out_F) >= 0)


def test_traced_targets_go_in_along_the_normals_and_stop_at_the_clearance():
    """A cage of radius 2 around a ball of radius 0.5 at (1, 0, 0): the vertices whose inward
    normal meets the ball go in along it to 0.1 from the ball, no point of the way nearer; those
    whose normal passes it by take the fallback target."""
    V, F = icosphere(3, radius=0.5)
    V = V + [1.0, 0.0, 0.0]
    model = device_mesh(V, F, winding=True)
    cage_V, cage_F = icosphere(2, radius=2.0)
    cage = device_cage(cage_V, cage_F, model.device)
    everyone = np.arange(len(cage_V))
    fallback = np.full((len(cage_V), 3), 7.0)
    targets = traced_targets(cage, model, everyone, 0.1, fallback)
    took_fallback = np.all(targets == 7.0, axis=1)
    inward = -vertex_normals(cage_V, cage_F)
    axis_distance = np.linalg.norm(np.cross(inward, [1.0, 0.0, 0.0] - cage_V), axis=1)  # ray to the ball's centre
    hits = axis_distance < 0.45  # rays that enter the ball clearly
    assert hits.sum() >= 3 and (~hits & (axis_distance > 0.7)).sum() >= 3
    assert not took_fallback[hits].any() and took_fallback[~hits & (axis_distance > 0.7)].all()
    went = targets[hits] - cage_V[hits]
    np.testing.assert_allclose(np.cross(went, inward[hits]), 0.0, atol=1e-9)  # along the normal
    assert np.all((went * inward[hits]).sum(axis=1) > 0)
    np.testing.assert_allclose(_clearance(model, targets[hits]), 0.1, rtol=0.05)
    way = cage_V[hits][:, None] + np.linspace(0.0, 1.0, 20)[None, :, None] * went[:, None]
    assert _clearance(model, way.reshape(-1, 3)).min() >= 0.1 * (1 - 1e-6)
