"""End to end: generate_cage on synthetic meshes and on the real models of ``../shared/models``.

Every result called valid is re-checked by :func:`warpcage.audit.audit_cage`, which shares no code
with the pipeline's own verification.
"""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

import warpcage
from warpcage.audit import audit_cage
from warpcage.hug import FACE_SLACK
from warpcage.mesh import InputError, clean_mesh
from warpcage.pipeline import RESIZE_TRIES

from synthetic import icosphere, perturbed_sphere
from conftest import TEST_DEVICE

CLOSED_MODELS = ["bunny", "spot", "hand_smpl", "hook", "three_holes", "fandisk", "adis16480", "rabbit_parts", "igea"]
OPEN_OR_RAW_MODELS = ["camelhead", "beetle", "bunny_raw_zipper"]


def _audit(result, V, F):
    model_V, model_F, _ = clean_mesh(V, F)
    cage_V, cage_F = result.numpy()
    return audit_cage(cage_V, cage_F, model_V, model_F)


@pytest.fixture(scope="module")
def loaded(models_dir):
    cache = {}

    def load(name):
        if name not in cache:
            cache[name] = warpcage.load_mesh(models_dir / f"{name}.ply")
        return cache[name]

    return load


@pytest.mark.parametrize("weights", ["tight", "loose"])
@pytest.mark.parametrize("size", [300, 1500])
@pytest.mark.parametrize("name", CLOSED_MODELS + OPEN_OR_RAW_MODELS)
def test_every_model_gets_a_valid_cage(loaded, name, size, weights, device):
    """Closed, open, multi-part and raw models alike: a valid cage, confirmed by the audit."""
    pytest.importorskip("pymeshlab", reason="decimation and the audit need pymeshlab")
    V, F = loaded(name)
    result = warpcage.generate_cage(V, F, vertices=size, weights=weights, device=device)
    report = result.report
    assert result.valid, report.status
    assert report.status == "valid"
    checks = report.checks
    assert checks["boundary_edges"] == 0 and checks["non_manifold_edges"] == 0
    assert checks["cage_model_intersections"] == 0 and checks["self_intersections"] == 0
    assert checks["model_vertices_outside"] == 0 and checks["outward"]
    audit = _audit(result, V, F)
    assert audit["valid"], audit


def test_initial_cage_lands_near_target(loaded, device):
    """On closed inputs the decimated initial cage is within 2% of the vertex target."""
    pytest.importorskip("pymeshlab", reason="decimation and the audit need pymeshlab")
    for name in ("bunny", "hand_smpl", "hook"):
        V, F = loaded(name)
        result = warpcage.generate_cage(V, F, vertices=1000, device=device)
        assert abs(result.report.initial_cage["vertices"] - 1000) <= 20, name


def test_face_target(loaded, device):
    pytest.importorskip("pymeshlab", reason="decimation and the audit need pymeshlab")
    V, F = loaded("bunny")
    result = warpcage.generate_cage(V, F, faces=800, device=device)
    initial = result.report.initial_cage
    assert initial["target_faces"] == round(800 * initial.get("resized", 1.0))
    assert abs(initial["faces"] - initial["target_faces"]) <= 16
    assert result.valid


def test_a_cage_over_the_size_asked_is_made_again_from_a_smaller_start(loaded, device):
    """spot and the hand at 300 faces: step 3's splits take the paper's cage to 1.2 times the size
    asked (364 and 368 faces); made again from smaller starts, the cage kept is within FACE_SLACK of
    it, valid, and the report lists every try with its scale."""
    pytest.importorskip("pymeshlab", reason="decimation and the audit need pymeshlab")
    for name in ("spot", "hand_smpl"):
        V, F = loaded(name)
        result = warpcage.generate_cage(V, F, faces=300, device=device)
        assert result.valid, (name, result.report.status)
        assert 300 / FACE_SLACK <= len(result.F) <= FACE_SLACK * 300, name
        attempts = result.report.attempts
        assert attempts[0]["faces"] > FACE_SLACK * 300 and "resized" not in attempts[0], name
        assert all(0 < a["resized"] < 1 for a in attempts[1:]) and len(attempts) <= 1 + RESIZE_TRIES, name
        assert 0 < result.report.initial_cage["resized"] < 1
        assert _audit(result, V, F)["valid"], name


def test_synthetic_blob_is_valid_and_audited(device):
    pytest.importorskip("pymeshlab", reason="decimation and the audit need pymeshlab")
    V, F = perturbed_sphere(seed=3)
    result = warpcage.generate_cage(V, F, vertices=80, device=device)
    assert result.valid, result.report.status
    assert audit_cage(result.V, result.F, *clean_mesh(V, F)[:2])["valid"]


def test_report_fields(device):
    pytest.importorskip("pymeshlab", reason="decimation and the audit need pymeshlab")
    V, F = icosphere(3)
    result = warpcage.generate_cage(V, F, vertices=60, device=device)
    d = result.report.as_dict()
    for key in ("valid", "status", "strategy", "input", "initial_cage", "final_cage", "resolve", "checks", "distances",
                "seconds"):
        assert key in d
    assert d["final_cage"]["vertices"] == len(result.V) and d["final_cage"]["faces"] == len(result.F)
    assert set(d["seconds"]) >= {"load", "decimate", "offset", "resolve", "verify", "total"}
    assert 0 < d["distances"]["model_to_cage_max"] < 1


def test_given_initial_cage_needs_no_decimation(device):
    V, F = icosphere(3)
    coarse = icosphere(1, radius=1.05)
    result = warpcage.generate_cage(V, F, initial_cage=coarse, device=device)
    assert result.valid
    assert result.report.initial_cage["source"] == "given"
    assert "decimate" not in result.report.seconds  # nothing was decimated


def test_warp_arrays_in_and_out(device):
    pytest.importorskip("pymeshlab", reason="decimation and the audit need pymeshlab")
    V, F = icosphere(3)
    V_wp = wp.array(V.astype(np.float32), dtype=wp.vec3, device=device)
    F_wp = wp.array(F.reshape(-1).astype(np.int32), dtype=wp.int32, device=device)
    result = warpcage.generate_cage(V_wp, F_wp, vertices=60, device=device)
    assert isinstance(result.V, wp.array) and isinstance(result.F, wp.array)
    assert result.V.device == wp.get_device(device)
    assert result.V.dtype == wp.vec3d and result.F.dtype == wp.vec3i
    V_np, F_np = result.numpy()
    assert V_np.shape == (result.V.shape[0], 3) and F_np.shape == (result.F.shape[0], 3)
    assert result.valid


@pytest.mark.parametrize("kwargs, message", [
    ({"weights": "medium"}, "weights"),
    ({"weights": (0.5, 0.5, 0.5, 0.5)}, "sum to 1"),
    ({"weights": (-0.5, 0.5, 0.5, 0.5)}, "non-negative"),
    ({"vertices": 2}, "at least 4"),
    ({"vertices": 100, "faces": 100}, "exactly one"),
    ({"max_steps": 0}, "max_steps"),
])
def test_bad_options_raise_input_error(kwargs, message, device):
    V, F = icosphere(2)
    with pytest.raises(InputError, match=message):
        warpcage.generate_cage(V, F, device=device, **kwargs)


def test_unknown_device_is_a_value_error():
    V, F = icosphere(2)
    with pytest.raises(ValueError, match="device"):
        warpcage.generate_cage(V, F, vertices=40, device="tpu:7")


def test_a_refused_start_is_reported_plainly(loaded, device):
    """adis16480 at 300 vertices defeats the paper's method (its decimation self-intersects): the
    paper's start alone is tried, refused as a start, and said so."""
    pytest.importorskip("pymeshlab", reason="decimation and the audit need pymeshlab")
    V, F = loaded("adis16480")
    result = warpcage.generate_cage(V, F, vertices=300, strategy="paper", device=device, max_iterations=30)
    assert not result.valid
    assert result.report.strategy == "paper" and len(result.report.attempts) == 1
    assert "no start gave a valid cage; tried paper (the decimated model crosses itself" in result.report.status
    remaining = result.report.remaining
    assert remaining["intersecting_faces"]["count"] == result.report.checks["cage_model_intersections"]
    assert len(remaining["intersecting_faces"]["centroids"]) == min(200, remaining["intersecting_faces"]["count"])


def test_fallback_off_tries_only_the_first_start(verify_fails, device):
    V, F = icosphere(3)
    result = warpcage.generate_cage(V, F, vertices=60, fallback=False, device=device)
    assert not result.valid and [a["strategy"] for a in result.report.attempts] == ["paper"]
    assert result.report.status.startswith("no start gave a valid cage; tried paper (done: ")
    assert result.report.options["fallback"] is False


def test_a_valid_cage_given_without_offset_comes_back_unchanged():
    V, F = icosphere(2)
    first = warpcage.generate_cage(V, F, vertices=60, device=TEST_DEVICE)
    assert first.valid
    again = warpcage.generate_cage(V, F, initial_cage=first.numpy(), offset=False, tighten=False, device=TEST_DEVICE)
    assert again.valid and again.report.strategy == "given"
    assert np.array_equal(again.numpy()[0], first.numpy()[0]) and np.array_equal(again.numpy()[1], first.numpy()[1])
    moved = warpcage.generate_cage(V, F, initial_cage=first.numpy(), tighten=False, device=TEST_DEVICE)
    assert not np.array_equal(moved.numpy()[0], first.numpy()[0])  # the default offsets it again


def test_start_records_are_read_once():
    """A start's dict becomes a StartRecord: usable or not and why, and the hull's stop, typed."""
    from warpcage.pipeline import StartRecord
    from warpcage.resolve import Stop, StopKind

    fine = StartRecord.read({"source": "decimated model", "usable": True, "target": 60})
    assert fine.usable and fine.stop() is None and fine.record["target"] == 60
    crossed = StartRecord.read({"usable": False, "why_not": "the decimated model crosses itself (88 faces)"})
    assert crossed.stop() == Stop(StopKind.UNUSABLE_START, "the decimated model crosses itself (88 faces)")
    assert str(StartRecord.read({"usable": False}).stop()) == "the start is not a closed manifold"
    hull = StartRecord.read({"source": "hull", "stopped": "time limit"})
    assert hull.stop().kind is StopKind.TIME and str(hull.stop()) == "time limit"


def test_attempts_report_their_stop_as_text(device):
    V, F = icosphere(3)
    result = warpcage.generate_cage(V, F, vertices=60, max_iterations=1, strategy="paper", device=device)
    attempt = result.report.attempts[0]
    assert isinstance(attempt["stopped"], str) and attempt["stopped"] == result.report.resolve["stopped"]
    assert attempt["stopped"] in ("done", "iteration budget")


@pytest.mark.parametrize("strategy", ["paper", "envelope"])
def test_extreme_scales_give_the_same_cage(strategy, device):
    """A model at 1e-12 and at 1e30 of its size, far from the origin, gets the cage it gets at scale 1,
    scaled and moved with it (every stage works in a unit frame; the float32 BVHs would otherwise
    lose the model or overflow), valid and audited."""
    V, F = perturbed_sphere(1, subdivisions=3)
    cages = {}
    for scale in (1.0, 1e-12, 1e30):
        result = warpcage.generate_cage(V * scale + 3.0 * scale, F, vertices=120, strategy=strategy, device=device)
        assert result.valid, (scale, result.report.status)
        cage_V, cage_F = result.numpy()
        cages[scale] = ((cage_V - 3.0 * scale) / scale, cage_F)
        if scale != 1.0:
            assert audit_cage(cage_V, cage_F, V * scale + 3.0 * scale, F)["valid"]
    for scale in (1e-12, 1e30):
        np.testing.assert_array_equal(cages[scale][1], cages[1.0][1])
        np.testing.assert_allclose(cages[scale][0], cages[1.0][0], atol=1e-9)


def test_no_start_begins_after_the_time_limit(verify_fails, device):
    """With every verification failing, ``auto`` would try five starts; a time limit spent by the
    first stops there, and the report says so."""
    V, F = icosphere(3)
    result = warpcage.generate_cage(V, F, vertices=60, time_limit=1e-3, device=device)
    assert not result.valid and len(result.report.attempts) == 1
    assert result.report.status.endswith("so no cage was verified and no other start was tried")
    everything = warpcage.generate_cage(V, F, vertices=60, device=device)
    assert len(everything.report.attempts) > 1


@pytest.mark.parametrize("times", [1, 4])
def test_an_offset_cage_is_hopeless_from_hopeless_min_faces_up(times):
    """Below ``HOPELESS_MIN_FACES`` faces the crossing is not even counted; from there on, the cage
    is given up where more than ``HOPELESS_CROSSING`` of its faces cross the model."""
    from warpcage.pipeline import HOPELESS_CROSSING, HOPELESS_MIN_FACES, _hopeless

    def never():
        raise AssertionError("counted below HOPELESS_MIN_FACES")

    assert _hopeless(HOPELESS_MIN_FACES - 1, never) is None
    for faces in (times * HOPELESS_MIN_FACES, times * HOPELESS_MIN_FACES + 1):
        most = int(HOPELESS_CROSSING * faces)  # the most crossing faces a cage may have and go on
        assert _hopeless(faces, lambda count=most - 1: count) is None
        assert _hopeless(faces, lambda count=most: count) is None
        stop = _hopeless(faces, lambda count=most + 1: count)
        assert stop is not None and stop.kind.value == "the offset cage crosses the model"
        assert f"{most + 1} of {faces} faces" in str(stop)


def test_a_start_with_another_after_it_has_short_patience(monkeypatch, device):
    """Step 3 of an attempt that is not the plan's last gives up after ``SHORT_PATIENCE``
    iterations without progress; the last one keeps the full patience."""
    import warpcage.pipeline as pipeline
    from warpcage.resolve import NO_PROGRESS_ITERATIONS

    seen = []
    real = pipeline.resolve_intersections

    def spy(V, F, model, options=None, progress=None):
        seen.append(options.patience)
        return real(V, F, model, options, progress=progress)

    monkeypatch.setattr(pipeline, "resolve_intersections", spy)
    V, F = perturbed_sphere(3, subdivisions=3)
    assert warpcage.generate_cage(V, F, vertices=80, device=device).report.attempts[0]["strategy"] == "paper"
    assert seen[0] == pipeline.SHORT_PATIENCE < NO_PROGRESS_ITERATIONS  # the envelope is left after it
    seen.clear()
    warpcage.generate_cage(V, F, vertices=80, strategy="paper", device=device)
    assert seen[0] == NO_PROGRESS_ITERATIONS  # the only start
