"""Step 5's edge flips: where the furthest model points lie under a cage edge, the other diagonal of
its two faces, where nearer; no model point comes further from the cage, and it stays a cage."""

from __future__ import annotations

import numpy as np
import pytest

import warpcage
import warpcage.hug as hug
from warpcage.audit import audit_cage
from warpcage.data import bundled_model
from warpcage.device import device_mesh
from warpcage.hug_flips import flip_nearer
from warpcage.queries import distances_to
from warpcage.topology import is_closed_manifold

from conftest import TEST_DEVICE


def _cage(monkeypatch, flips: bool, faces: int = 400):
    """The bundled model's cage at ``faces`` with step 5's flips or without, and the cage the flips
    were given (None without them)."""
    given = {}

    def recorded(cage, model, model_V):
        given["cage"], given["model"], given["model_V"] = cage, model, model_V
        return flip_nearer(cage, model, model_V) if flips else (cage, 0)

    monkeypatch.setattr(hug, "flip_nearer", recorded)
    V, F = warpcage.load_mesh(bundled_model())
    return V, F, warpcage.generate_cage(V, F, faces=faces, device=TEST_DEVICE), given


def test_flips_bring_the_furthest_points_nearer_and_keep_a_valid_cage(monkeypatch):
    V, F, plain, _ = _cage(monkeypatch, flips=False)
    _, _, flipped, _ = _cage(monkeypatch, flips=True)
    assert flipped.valid and flipped.report.tighten["hug"]["flips"] > 0
    assert len(flipped.F) == len(plain.F)  # a flip keeps the face count
    before, after = plain.report.distances, flipped.report.distances
    # the furthest point comes nearer where a flip reaches it (on the CPU here; CUDA's cage differs in
    # its last bits, and there none does): never further
    assert after["model_to_cage_max"] <= before["model_to_cage_max"]
    assert after["model_to_cage_mean"] < before["model_to_cage_mean"]
    _, _, again, _ = _cage(monkeypatch, flips=True)
    np.testing.assert_array_equal(again.F, flipped.F)
    pytest.importorskip("pymeshlab", reason="the independent audit needs pymeshlab")
    assert audit_cage(flipped.V, flipped.F, V, F)["valid"]


def test_no_model_point_comes_further_from_the_cage(monkeypatch):
    """The flips' own promise, on the cage step 5 gave them: no model vertex ends further than the
    largest distance was, their distances fall on the whole, and the faces stay a closed manifold."""
    _, _, _, given = _cage(monkeypatch, flips=False)
    cage, model, model_V = given["cage"], given["model"], given["model_V"]
    out, made = flip_nearer(cage, model, model_V)
    assert made > 0 and is_closed_manifold(out.F, len(out.V))
    np.testing.assert_array_equal(out.V, cage.V)  # only faces change
    before, after = distances_to(cage, model.points), distances_to(out, model.points)
    assert after.max() <= before.max() and after.mean() < before.mean()
    changed = np.flatnonzero(np.any(np.sort(out.F, axis=1) != np.sort(cage.F, axis=1), axis=1))
    assert len(changed) == 2 * made


def test_flips_of_a_convex_cage_dip_towards_the_model_and_never_into_it():
    """On a convex cage every flip makes a reflex edge, nearer the ball inside: those made keep the
    cage clear of the ball and of itself, and a cage nearer the ball has fewer of them made."""
    from synthetic import icosphere
    from warpcage.device import device_cage
    from warpcage.queries import cage_self_hits, faces_hitting

    V, F = icosphere(3)
    model = device_mesh(V, F, winding=True, device=TEST_DEVICE)
    made = {}
    for radius in (1.02, 1.1):
        cage_V, cage_F = icosphere(2, radius=radius)
        cage = device_cage(cage_V, cage_F, model.device)
        out, made[radius] = flip_nearer(cage, model, V)
        assert not np.any(faces_hitting(model, out.V, out.F) >= 0)
        assert not np.any(cage_self_hits(device_mesh(out.V, out.F, device=TEST_DEVICE)) >= 0)
        assert distances_to(out, model.points).max() <= distances_to(cage, model.points).max()
    assert made[1.1] > made[1.02]


def test_a_hierarchy_makes_no_flips():
    """A level around a finer level is a cage of that level: its flips would keep the finer level's
    vertices from coming further, not the model's; and flips on the first level left the coarse
    levels looser. So no level of a hierarchy flips, though a cage of the first level's size does."""
    V, F = warpcage.load_mesh(bundled_model())
    levels = warpcage.generate_cage(V, F, faces=[400, 150], device=TEST_DEVICE).levels
    assert [level.report.tighten["hug"]["flips"] for level in levels] == [0, 0]
    assert warpcage.generate_cage(V, F, faces=400, device=TEST_DEVICE).report.tighten["hug"]["flips"] > 0
