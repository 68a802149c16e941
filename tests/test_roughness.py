"""The roughness evidence of the start plan: the share of edge length folded inwards, against
trimesh's own adjacency angles and convexity, on smooth, creased and noisy surfaces."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import warpcage
from warpcage.roughness import FOLD_DEGREES, folded_fraction
from warpcage.starts import ROUGH_FOLDS, plan

from synthetic import box, icosphere, torus
from conftest import TEST_DEVICE


def _trimesh_folded_fraction(V, F) -> float:
    """The same measure from trimesh: adjacent face pairs, their angle and whether they are convex."""
    mesh = trimesh.Trimesh(V, F, process=False)
    edges = mesh.face_adjacency_edges
    length = np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1)
    folded = (~mesh.face_adjacency_convex) & (mesh.face_adjacency_angles > np.radians(FOLD_DEGREES))
    return float(length[folded].sum() / length.sum())


def _noisy(V, amplitude, seed=0):
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    return V + np.random.default_rng(seed).normal(scale=amplitude * diag, size=V.shape)


@pytest.mark.parametrize("make", [lambda: icosphere(4), lambda: torus(n_major=48, n_minor=24), box],
                         ids=["sphere", "torus", "box"])
def test_smooth_and_creased_surfaces_do_not_fold_inwards(make):
    """Convex creases (a box's edges) and smooth saddles (a torus' inner ring) are no folds."""
    V, F = make()
    assert folded_fraction(V, F) < 0.02
    assert folded_fraction(V, F) == pytest.approx(_trimesh_folded_fraction(V, F), abs=1e-9)


@pytest.mark.parametrize("amplitude", [0.002, 0.004])
def test_a_noisy_scan_folds_inwards_on_a_large_share(amplitude, monkeypatch):
    """On every edge, trimesh's measure exactly; on the sample of ``MAX_EDGES`` (this sphere has
    30720 edges), within 0.01 of it."""
    import warpcage.roughness as roughness

    V, F = icosphere(5)
    rough = _noisy(V, amplitude)
    sampled = folded_fraction(rough, F)
    assert sampled > ROUGH_FOLDS and len(F) * 3 // 2 > roughness.MAX_EDGES
    monkeypatch.setattr(roughness, "MAX_EDGES", len(F) * 3)
    exact = folded_fraction(rough, F)
    assert exact == pytest.approx(_trimesh_folded_fraction(rough, F), abs=1e-9)
    assert sampled == pytest.approx(exact, abs=0.01) and sampled != exact


def test_a_mesh_without_paired_edges_has_no_folds():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    assert folded_fraction(V, np.array([[0, 1, 2]])) == 0.0
    assert folded_fraction(V, np.zeros((0, 3), dtype=np.int64)) == 0.0


def test_a_rough_model_starts_from_the_envelope():
    def rough(name):
        return {"folded_fraction": 0.5}[name]  # asked first; nothing else is asked of a rough model

    assert plan("auto", True, False, 1, 10_000, rough).starts == ["envelope", "paper", "envelope", "envelope", "hull"]
    assert plan("paper", True, False, 1, 10_000, rough).starts == ["paper"]


def test_auto_records_the_roughness_and_plans_on_it():
    """A smooth sphere takes the paper's start; the same sphere with scanner noise the envelope's,
    and both give cages the independent audit passes."""
    from warpcage.audit import audit_cage

    V, F = icosphere(4)
    smooth = warpcage.generate_cage(V, F, faces=200, device=TEST_DEVICE)
    rough_V = _noisy(V, 0.004)
    rough = warpcage.generate_cage(rough_V, F, faces=200, device=TEST_DEVICE)
    assert smooth.report.plan["measurements"]["folded_fraction"] < ROUGH_FOLDS
    assert rough.report.plan["measurements"]["folded_fraction"] > ROUGH_FOLDS
    assert smooth.report.attempts[0]["strategy"] == "paper"
    assert rough.report.attempts[0]["strategy"] == "envelope"
    for result, model_V in ((smooth, V), (rough, rough_V)):
        assert result.valid
        assert audit_cage(*result.numpy(), model_V, F)["valid"]
