"""Strategies: the plan of ``auto``, every strategy's cage passing the independent audit, and
the errors for unknown strategies."""

from __future__ import annotations

import numpy as np
import pytest

import warpcage
import warpcage.starts as starts
from warpcage.audit import audit_cage
from warpcage.mesh import InputError
from warpcage.starts import plan

from synthetic import INPUTS, box, icosphere, perturbed_sphere
from conftest import TEST_DEVICE

pytest.importorskip("pymeshlab")


PAPER_FIRST = ["paper", "envelope", "envelope", "envelope", "hull"]
ENVELOPE_FIRST = ["envelope", "paper", "envelope", "envelope", "hull"]
NO_PAPER = ["envelope", "envelope", "envelope", "hull"]


@pytest.mark.parametrize(
    "closed, flat, components, faces, expected",
    [
        (True, False, 1, 10_000, PAPER_FIRST),
        (False, False, 1, 10_000, NO_PAPER),  # open: the paper's start cannot work
        (True, False, 3, 10_000, NO_PAPER),  # several parts
        (True, True, 1, 10_000, NO_PAPER),
        (True, False, 1, 5_000_000, ENVELOPE_FIRST),  # decimating the model costs more
    ],
)
def test_auto_plan(closed, flat, components, faces, expected):
    assert plan("auto", closed, flat, components, faces).starts == expected


def _evidence(asked: list | None = None, **values):
    """A stand-in for :class:`warpcage.starts.Evidence`: nothing against the paper's start but
    ``values``; the names asked for go into ``asked``."""
    values = {"folded_fraction": 0.0, "thin_fraction": 0.0, "target_faces": 1000, "preview_crossing": 0.0, **values}

    def measure(name):
        if asked is not None:
            asked.append(name)
        return values[name]

    return measure


def _around(limit: float) -> tuple[float, float, float]:
    """The float just below ``limit``, the limit, and the float just above."""
    return float(np.nextafter(limit, -np.inf)), limit, float(np.nextafter(limit, np.inf))


@pytest.mark.parametrize("name, threshold", [("folded_fraction", "ROUGH_FOLDS"), ("thin_fraction", "THIN_AREA"),
                                             ("preview_crossing", "PREVIEW_CROSSING")])
def test_each_measured_threshold_is_the_last_value_that_lets_the_paper_go_first(name, threshold):
    below, at, above = _around(getattr(starts, threshold))
    assert plan("auto", True, False, 1, 10_000, _evidence(**{name: below})).starts == PAPER_FIRST
    assert plan("auto", True, False, 1, 10_000, _evidence(**{name: at})).starts == PAPER_FIRST
    planned = plan("auto", True, False, 1, 10_000, _evidence(**{name: above}))
    assert planned.starts == ENVELOPE_FIRST
    assert planned.measurements[name] == above and planned.reason.startswith("envelope first")


def test_envelope_first_faces_is_the_largest_model_the_paper_goes_first_on():
    limit = starts.ENVELOPE_FIRST_FACES
    assert plan("auto", True, False, 1, limit - 1, _evidence()).starts == PAPER_FIRST
    assert plan("auto", True, False, 1, limit, _evidence()).starts == PAPER_FIRST
    asked = []
    assert plan("auto", True, False, 1, limit + 1, _evidence(asked)).starts == ENVELOPE_FIRST
    assert asked == []  # nothing measured on a large model


def test_preview_faces_is_the_smallest_target_previewed():
    """Below ``PREVIEW_FACES`` the preview is not made, however much it would cross."""
    limit = starts.PREVIEW_FACES
    asked = []
    planned = plan("auto", True, False, 1, 10_000, _evidence(asked, target_faces=limit - 1, preview_crossing=1.0))
    assert planned.starts == PAPER_FIRST and "preview_crossing" not in asked
    assert "no preview" in planned.reason
    for target in (limit, limit + 1):
        planned = plan("auto", True, False, 1, 10_000, _evidence(target_faces=target, preview_crossing=1.0))
        assert planned.starts == ENVELOPE_FIRST and planned.measurements["target_faces"] == target


def test_the_plan_measures_in_its_order_and_stops_at_the_first_test_that_holds():
    asked = []
    plan("auto", True, False, 1, 10_000, _evidence(asked, folded_fraction=1.0, thin_fraction=1.0))
    assert asked == ["folded_fraction"]
    asked.clear()
    plan("auto", True, False, 1, 10_000, _evidence(asked, thin_fraction=1.0))
    assert asked == ["folded_fraction", "thin_fraction"]
    asked.clear()
    planned = plan("auto", True, False, 1, 10_000, _evidence(asked))
    assert asked == ["folded_fraction", "thin_fraction", "target_faces", "preview_crossing"]
    assert planned.starts == PAPER_FIRST and planned.reason == "paper first: nothing against it"
    asked.clear()
    assert plan("auto", False, False, 1, 10_000, _evidence(asked)).starts == NO_PAPER and asked == []
    assert plan("auto", True, False, 1, 10_000, _evidence(preview_crossing=None)).starts == PAPER_FIRST  # no evidence


def test_a_thin_model_starts_from_the_envelope():
    assert plan("auto", True, False, 1, 10_000, _evidence(thin_fraction=0.5)).starts == ENVELOPE_FIRST
    # a named strategy is what was asked, and nothing is measured for it
    asked = []
    assert plan("paper", True, False, 1, 10_000, _evidence(asked, thin_fraction=0.5)).starts == ["paper"]
    assert asked == []


def test_thin_is_thinner_than_a_part_of_the_cage_edge_length():
    """:class:`warpcage.starts.Evidence` measures thinness against ``THIN_EDGE_FRACTION`` of the
    edge length of a cage of the size asked for over the model's area: a plate 0.01 thick is thin on
    nearly all its area where that length is 10% over its thickness, and nowhere 10% under it."""
    from warpcage.device import device_mesh
    from warpcage.starts import THIN_EDGE_FRACTION, Evidence

    thickness, size = 0.01, 100
    V, F = box(hi=(1.0, 1.0, thickness))
    model = device_mesh(V, F, winding=True)

    def thin(length):
        area = (length / THIN_EDGE_FRACTION) ** 2 * size * np.sqrt(3.0) / 2.0  # a cage edge of length / fraction
        return Evidence(model, V, F, area, size, None, "tight")("thin_fraction")

    assert thin(1.1 * thickness) > 0.9
    assert thin(thickness / 1.1) == 0.0


@pytest.mark.parametrize("over, usable", [(-1, True), (0, True), (1, False)])
def test_a_papers_start_crossing_itself_on_more_than_max_tangled_of_its_faces_is_unusable(monkeypatch, over, usable):
    """``MAX_TANGLED``: a decimated model with that share of its faces crossing others is still a
    start, with one face more it is not."""
    V, F = icosphere(3)
    monkeypatch.setattr(starts, "_tangled", lambda V, F: int(starts.MAX_TANGLED * len(F)) + over)
    _, cage_F, record = starts.paper_start(V, F, 60, None)
    assert record["usable"] is usable and record["tangled_faces"] == int(starts.MAX_TANGLED * len(cage_F)) + over
    assert ("why_not" in record) is not usable


def test_a_small_cage_is_planned_without_the_preview():
    """Below ``PREVIEW_FACES`` the preview is not made (small cages cross a lot and are repaired)."""
    from warpcage.starts import PREVIEW_FACES

    V, F = icosphere(4)
    report = warpcage.generate_cage(V, F, faces=PREVIEW_FACES - 100, device=TEST_DEVICE).report
    assert "preview_crossing" not in report.plan["measurements"]
    assert report.plan["measurements"]["target_faces"] == PREVIEW_FACES - 100
    assert report.plan["starts"] == PAPER_FIRST and "no preview" in report.plan["reason"]


def test_a_model_whose_preview_crosses_it_starts_from_the_envelope():
    assert plan("auto", True, False, 1, 10_000, _evidence(preview_crossing=0.5)).starts == ENVELOPE_FIRST
    assert plan("auto", True, False, 1, 10_000, _evidence(preview_crossing=0.0)).starts[0] == "paper"


def _spiky_ball(spikes: int, seed: int = 0):
    """An icosphere of 5120 faces with ``spikes`` of its vertices pulled out to narrow cones half its
    radius high: features that a 600-face decimation loses."""
    V, F = icosphere(4)
    V = V.copy()
    V[np.random.default_rng(seed).choice(len(V), spikes, replace=False)] *= 1.5
    return V, F


def test_the_preview_of_the_papers_start_sees_lost_features(monkeypatch):
    """The quick preview's share of offset faces crossing the model: small for a smooth ball, large
    for a ball with cones that its 600-face collapse cuts off; what auto plans on (here with the
    thinness and roughness measures out of the way: the cones are thin too), and in the report."""
    pytest.importorskip("fast_simplification")
    import warpcage
    from warpcage.device import device_mesh
    from warpcage.preview import offset_crossing_fraction
    from warpcage.starts import PREVIEW_CROSSING
    V, F = icosphere(4)
    smooth = offset_crossing_fraction(device_mesh(V, F, winding=True), V, F, 600, "tight")
    V, F = _spiky_ball(40)
    spiky = offset_crossing_fraction(device_mesh(V, F, winding=True), V, F, 600, "tight")
    assert smooth < PREVIEW_CROSSING < spiky
    pytest.importorskip("pymeshlab", reason="the starts decimate with pymeshlab")

    monkeypatch.setattr(starts, "THIN_AREA", 2.0)
    monkeypatch.setattr(starts, "ROUGH_FOLDS", 2.0)
    result = warpcage.generate_cage(V, F, faces=600, device=TEST_DEVICE)
    assert result.report.plan["measurements"]["preview_crossing"] == pytest.approx(spiky, abs=1e-4)
    assert result.report.plan["starts"] == ENVELOPE_FIRST and "preview" in result.report.plan["reason"]
    assert result.report.attempts[0]["strategy"] == "envelope"


def _plate(thickness=0.01):
    """A closed, single, non-flat disc: an icosphere squashed to ``thickness`` along z."""
    V, F = icosphere(3)
    return V * np.array([1.0, 1.0, 0.5 * thickness]), F


def test_thin_fraction_tells_a_plate_from_a_ball():
    """A disc 0.02 thick is thin against a cage edge of 0.5 on nearly all its area (not at its rim);
    a ball of radius 1 nowhere; every ray through the ball is shorter than 2.5."""
    from warpcage.device import device_mesh
    from warpcage.thickness import thin_fraction
    V, F = _plate(0.02)
    assert thin_fraction(device_mesh(V, F), V, F, 0.25 * 0.5) > 0.9
    V, F = icosphere(3)
    assert thin_fraction(device_mesh(V, F), V, F, 0.25 * 0.5) == 0.0
    assert thin_fraction(device_mesh(V, F), V, F, 2.5) == 1.0


def test_auto_skips_the_papers_start_on_a_thin_plate():
    """The planner measures the disc thin and goes to the envelope first, which makes a valid cage;
    the paper's start is not paid for."""
    V, F = _plate(0.01)
    result = warpcage.generate_cage(V, F, faces=200, device=TEST_DEVICE)
    assert result.report.plan["measurements"]["thin_fraction"] > 0.5
    assert [a["strategy"] for a in result.report.attempts] == ["envelope"]
    assert result.valid


def test_named_strategy_is_tried_alone():
    assert plan("hull", True, False, 1, 100).starts == ["hull"]
    assert plan("envelope", True, False, 1, 100).starts == ["envelope", "envelope", "envelope"]  # its three tries
    assert plan("auto", True, False, 1, 100, given=True).starts == ["given"]


def test_unknown_strategy_is_an_input_error():
    V, F = perturbed_sphere(0, subdivisions=2)
    with pytest.raises(InputError, match="unknown strategy 'fast'"):
        warpcage.generate_cage(V, F, vertices=50, strategy="fast", device=TEST_DEVICE)


@pytest.mark.parametrize("strategy", ["paper", "envelope", "hull"])
def test_every_strategy_gives_an_audited_cage(strategy):
    V, F = perturbed_sphere(3, subdivisions=3)
    result = warpcage.generate_cage(V, F, vertices=80, strategy=strategy, device=TEST_DEVICE)
    assert result.valid, result.report.status
    assert result.report.strategy == strategy
    assert [a["strategy"] for a in result.report.attempts] == [strategy]  # the first try made it
    assert audit_cage(*result.numpy(), V, F)["valid"]
    assert result.report.quality["min_angle"] >= result.report.quality["min_angle_allowed"]


@pytest.mark.parametrize("name", INPUTS)
def test_auto_cages_every_kind_of_input_from_the_envelope(name):
    V, F = INPUTS[name]()
    result = warpcage.generate_cage(V, F, vertices=100, device=TEST_DEVICE)
    assert result.valid, result.report.status
    assert result.report.strategy == "envelope"  # no wasted attempt at the paper's start
    assert result.report.attempts[0]["strategy"] == "envelope"
    assert audit_cage(*result.numpy(), V, F)["valid"]


def test_weights_still_set_the_distance_on_the_envelope_start():
    V, F = INPUTS["open"]()
    tight = warpcage.generate_cage(V, F, vertices=100, weights="tight", device=TEST_DEVICE).report
    loose = warpcage.generate_cage(V, F, vertices=100, weights="loose", device=TEST_DEVICE).report
    assert tight.strategy == loose.strategy == "envelope"
    assert loose.distances["model_to_cage_mean"] > 1.2 * tight.distances["model_to_cage_mean"]


def test_stalled_start_falls_through_to_the_next(monkeypatch):
    """When the first start gives no valid cage, the next one in the plan is tried and kept."""
    import warpcage.pipeline as pipeline

    real = pipeline.paper_start

    def broken(model_V, model_F, vertices, faces, **options):
        V, F, record = real(model_V, model_F, vertices, faces, **options)
        return 0.5 * V, F, record  # shrunk into the model: step 3 cannot finish in one iteration

    monkeypatch.setattr(pipeline, "paper_start", broken)
    V, F = perturbed_sphere(5, subdivisions=3)
    result = warpcage.generate_cage(V, F, vertices=80, max_iterations=1, device=TEST_DEVICE)
    assert [a["strategy"] for a in result.report.attempts] == ["paper", "envelope"]  # the first envelope made it
    assert [a["valid"] for a in result.report.attempts] == [False, True]
    assert result.valid and result.report.strategy == "envelope"
    assert result.report.resolve["iterations"] <= 1 or result.report.initial_cage["source"].endswith("envelope")


def test_a_failed_envelope_is_tried_for_shape_then_wider(monkeypatch):
    """When the envelope gives no valid cage, the next try decimates it for shape, the one after
    doubles its clearance."""
    import warpcage.pipeline as pipeline

    tries = []
    real = pipeline.envelope_start

    def recording(model, model_V, model_F, vertices, faces, attempt=0, shells=None, **options):
        tries.append(attempt)
        V, F, record = real(model, model_V, model_F, vertices, faces, attempt, shells, **options)
        return (V if attempt == 2 else 0.9 * V), F, record  # the first two shells sunk into the model

    monkeypatch.setattr(pipeline, "envelope_start", recording)
    V, F = INPUTS["open"]()
    result = warpcage.generate_cage(V, F, vertices=80, max_iterations=1, device=TEST_DEVICE)
    assert tries == [0, 1, 2]
    assert [a["strategy"] for a in result.report.attempts] == ["envelope"] * 3
    assert result.valid and result.report.initial_cage["envelope"]["widen"] == 2.0


def test_hull_shrinking_keeps_to_the_time_limit():
    """With no time left the hull is not shrunk at all: still a valid cage, and said so."""
    V, F = perturbed_sphere(3, subdivisions=3)
    free = warpcage.generate_cage(V, F, vertices=80, strategy="hull", device=TEST_DEVICE)
    rushed = warpcage.generate_cage(V, F, vertices=80, strategy="hull", time_limit=1e-6, device=TEST_DEVICE)
    assert free.valid and rushed.valid
    assert rushed.report.attempts[0]["stopped"] == "time limit" and free.report.attempts[0]["stopped"] == "done"
    assert rushed.report.initial_cage["moves"] == 0 < free.report.initial_cage["moves"]


def test_the_envelope_start_of_a_thin_hook_does_not_cross_itself(models_dir):
    """The hook's shell is thin (two sides of a plate a few cells apart), and its pre-reduction
    pinches them: the start that comes of it still crosses itself nowhere."""
    from warpcage.device import device_mesh
    from warpcage.geometry import unit_frame
    from warpcage.mesh import clean_mesh
    from warpcage.starts import _tangled, envelope_start

    V, F = warpcage.load_mesh(models_dir / "hook.ply")
    V, F, _ = clean_mesh(V, F)
    centre, scale = unit_frame(V)
    V = (V - centre) / scale
    cage_V, cage_F, record = envelope_start(device_mesh(V, F, winding=True), V, F, None, 1000)
    assert record["usable"] and _tangled(cage_V, cage_F) == 0


def test_a_shell_decimated_across_itself_is_decimated_for_shape_instead(monkeypatch):
    """Where the decimation for fidelity crosses itself (here made to, by a vertex pushed through
    the shell), the start decimates for shape too and keeps that one; and a later try at the same
    clearance reuses the shell (its time is not paid twice)."""
    import warpcage.starts as starts
    from warpcage.device import device_mesh
    real = starts.decimate

    def crossing(V, F, target, shapely=False, **kwargs):
        V, F = real(V, F, target, shapely=shapely, **kwargs)
        if not shapely:
            V = V.copy()
            V[0] = V.mean(axis=0) + 1.5 * (V.mean(axis=0) - V[0])  # through the middle, out beyond the other side
        return V, F

    monkeypatch.setattr(starts, "decimate", crossing)
    V, F = icosphere(4)
    model = device_mesh(V, F, winding=True)
    shells = {}
    cage_V, cage_F, record = starts.envelope_start(model, V, F, None, 200, shells=shells)
    assert record["decimated_for_shape"] and starts._tangled(cage_V, cage_F) == 0
    _, _, again = starts.envelope_start(model, V, F, None, 200, attempt=1, shells=shells)
    assert again["envelope"]["made_by_an_earlier_try"] and again["envelope"]["seconds"] == 0.0


def test_the_hull_of_a_flat_model_is_an_answer_not_a_crash():
    """qhull finds no hull of coplanar points (found by the fuzz tests: one triangle, 40 vertices
    asked); the hull start lifts them off their plane, and the run answers, valid or said not to be."""
    from warpcage.shrinkwrap import convex_hull

    V = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 133.0, 0.0]])
    hull_V, hull_F = convex_hull(V)
    assert len(hull_F) >= 4 and np.ptp(hull_V[:, 0]) > 0  # a solid around the flat triangle
    result = warpcage.generate_cage(V, np.array([[0, 1, 2]]), vertices=40, time_limit=2.0, device=TEST_DEVICE)
    assert result.valid or "no start gave a valid cage" in result.report.status
