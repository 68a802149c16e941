"""Step 5: a valid cage shrunk onto the model (``warpcage.hug``), and the clearance the user asks for.

The stage alone on synthetic shapes (a loose cage around a ball and around a cratered ball: nearer,
still a cage, deterministic; a clearance kept), and through ``generate_cage`` on both starts: the
cage is tighter than the same run without the stage, valid, passed by the independent audit,
and loose weights still stand further out than tight ones. Bad clearances are one-line errors.
"""

from __future__ import annotations

import numpy as np
import pytest

import warpcage
from conftest import TEST_DEVICE
from commands import run_command
from synthetic import icosphere, perturbed_sphere, torus
from warpcage.audit import audit_cage
from warpcage.data import bundled_model
from warpcage.device import device_mesh
from warpcage.hug import HUG_AIM, hug_aim, hug_cage
from warpcage.queries import cage_self_hits, faces_hitting, nearest_on
from warpcage.verify import verify_cage


def _distances(V, F, cage_V, cage_F):
    """Max and mean distance from the model's vertices to the cage, and the least distance of the
    cage's vertices from the model."""
    to_cage = np.linalg.norm(nearest_on(device_mesh(cage_V, cage_F, device=TEST_DEVICE), V, with_sign=False,
                                        normals=False)[0] - V, axis=1)
    to_model = np.linalg.norm(nearest_on(device_mesh(V, F, device=TEST_DEVICE), cage_V, with_sign=False,
                                         normals=False)[0] - cage_V, axis=1)
    return to_cage.max(), to_cage.mean(), to_model.min()


def _cratered_ball():
    V, F = icosphere(3)
    top = V[:, 2] > np.cos(np.radians(25.0))
    V[top] *= 0.6
    return V, F


@pytest.mark.parametrize("shape", ["ball", "crater"])
def test_a_loose_cage_comes_in_and_stays_a_cage(shape):
    V, F = icosphere(3) if shape == "ball" else _cratered_ball()
    model = device_mesh(V, F, winding=True, device=TEST_DEVICE)
    cage_V, cage_F = icosphere(2, radius=1.2)
    out_V, out_F, record = hug_cage(cage_V, cage_F, model, V, paper_distance=0.1)
    before, after = _distances(V, F, cage_V, cage_F), _distances(V, F, out_V, out_F)
    assert after[0] < 0.6 * before[0] and after[1] < 0.5 * before[1], (before, after)
    assert record["moved"] > 0 and record["aim"] == pytest.approx(HUG_AIM * 0.1)
    assert record["faces_after"] == len(out_F) == len(cage_F) + 2 * record["splits"]
    assert not np.any(cage_self_hits(device_mesh(out_V, out_F, device=TEST_DEVICE)) >= 0)
    assert not np.any(faces_hitting(model, out_V, out_F) >= 0)
    assert verify_cage(out_V, out_F, V, F, model).valid
    again_V, again_F, _ = hug_cage(cage_V, cage_F, model, V, paper_distance=0.1)
    np.testing.assert_array_equal(again_V, out_V)
    np.testing.assert_array_equal(again_F, out_F)
    pytest.importorskip("pymeshlab", reason="the independent audit needs pymeshlab")
    assert audit_cage(out_V, out_F, V, F)["valid"]


def test_a_clearance_is_kept_where_the_cage_can_get_it():
    """A cage that steps 2-3 left touching the model (radius 1.0005 around a unit ball): with a
    clearance of 0.05 it is pushed out to it; no vertex of the hug comes nearer."""
    V, F = icosphere(3)
    model = device_mesh(V, F, winding=True, device=TEST_DEVICE)
    cage_V, cage_F = icosphere(2, radius=1.0 / np.cos(np.radians(12)))  # its faces just clear the ball
    out_V, out_F, record = hug_cage(cage_V, cage_F, model, V, paper_distance=0.1, clearance=0.05)
    assert _distances(V, F, cage_V, cage_F)[2] < 0.05
    assert record["pushed_out"] > 0 and _distances(V, F, out_V, out_F)[2] >= 0.05
    to_cage = np.linalg.norm(nearest_on(device_mesh(out_V, out_F, device=TEST_DEVICE), V, with_sign=False,
                                        normals=False)[0] - V, axis=1)
    assert to_cage.min() >= 0.05
    assert verify_cage(out_V, out_F, V, F, model).valid


def test_the_aim_follows_the_weights_and_the_clearance():
    assert hug_aim(0.02, None) == pytest.approx(HUG_AIM * 0.02)
    assert hug_aim(0.02, 0.5) == 0.5
    assert hug_aim(0.02, 0.001) == pytest.approx(HUG_AIM * 0.02)


CASES = {
    "spot": (*warpcage.load_mesh(bundled_model()), {"vertices": 200}),
    "torus": (*torus(), {"faces": 400}),
    "bumpy": (*perturbed_sphere(4, subdivisions=4), {"vertices": 200}),
}


@pytest.fixture(scope="module")
def runs():
    """Each case with and without step 5 (``tighten=False`` turns off steps 4 and 5; the report of
    the run with them has both)."""
    out = {}
    for name, (V, F, options) in CASES.items():
        out[name] = {t: warpcage.generate_cage(V, F, device=TEST_DEVICE, tighten=t, **options) for t in (True, False)}
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_generate_cage_is_tighter_with_the_stage(runs, name):
    hugged, plain = runs[name][True], runs[name][False]
    assert hugged.valid and plain.valid
    assert "hug" in hugged.report.tighten and not hugged.report.tighten["hug"].get("taken_back")
    assert hugged.report.seconds["hug"] > 0
    d, e = hugged.report.distances, plain.report.distances
    assert d["model_to_cage_mean"] < 0.8 * e["model_to_cage_mean"], (d, e)
    assert d["model_to_cage_max"] <= e["model_to_cage_max"], (d, e)
    assert d["cage_volume_ratio"] < e["cage_volume_ratio"]
    V, F, _ = CASES[name]
    pytest.importorskip("pymeshlab", reason="the independent audit needs pymeshlab")
    assert audit_cage(*hugged.numpy(), V, F)["valid"]


def test_loose_weights_stay_further_out():
    V, F, options = CASES["spot"]
    tight = warpcage.generate_cage(V, F, device=TEST_DEVICE, **options)
    loose = warpcage.generate_cage(V, F, device=TEST_DEVICE, weights="loose", **options)
    assert loose.report.tighten["hug"]["aim"] > tight.report.tighten["hug"]["aim"]
    assert loose.report.distances["model_to_cage_mean"] > tight.report.distances["model_to_cage_mean"]


def test_a_clearance_through_generate_cage_is_reported(runs):
    V, F, options = CASES["spot"]
    result = warpcage.generate_cage(V, F, device=TEST_DEVICE, clearance="1%", **options)
    assert result.valid
    hug = result.report.tighten["hug"]
    assert hug["clearance"] == pytest.approx(0.01) and hug["aim"] >= 0.01
    assert result.report.distances["min_clearance"] > runs["spot"][True].report.distances["min_clearance"]
    assert result.report.options["clearance"] == "1%"
    text = result.report.summary()
    assert "least" in text
    reached = result.report.distances["min_clearance"] >= 0.01 * (1 - 1e-9)
    assert ("clearance not reached" in text) != reached


@pytest.mark.parametrize("value, message", [
    ("-1", "clearance must be more than 0"),
    ("200%", "clearance must be at most 20%"),
    ("wide", "clearance must be a number"),
])
def test_bad_clearances_are_one_line_errors_and_write_nothing(capsys, tmp_path, value, message):
    out = tmp_path / "cage.obj"
    code, _, err = run_command(capsys, "generate", str(bundled_model()), "-o", str(out), f"--clearance={value}",
                               "--device", TEST_DEVICE)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_a_clearance_in_model_units_is_measured_against_the_model():
    V, F, _ = CASES["spot"]
    diagonal = np.linalg.norm(V.max(axis=0) - V.min(axis=0))
    with pytest.raises(warpcage.InputError, match="clearance must be at most 20%"):
        warpcage.generate_cage(V, F, device=TEST_DEVICE, clearance=0.3 * diagonal)
