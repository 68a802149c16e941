"""``time_limit`` over every stage: a run that finds it spent stops at the next stage boundary, is not
called valid, and says so; the stage it was in (a decimation, the envelope's grid) is the most it
runs past the limit."""

from __future__ import annotations

import time

import pytest

import warpcage
from conftest import TEST_DEVICE
from synthetic import perturbed_sphere

LATER_STAGES = ("offset", "resolve", "tighten", "verify")
SLACK = 10.0  # seconds past the limit and the stage it ran into, on a loaded machine


@pytest.fixture(scope="module")
def model():
    return perturbed_sphere(1, subdivisions=6)  # 82k faces: decimating it alone takes longer than the limit


@pytest.mark.parametrize("strategy", ["paper", "envelope"])
def test_a_spent_limit_stops_the_run_at_the_next_stage(model, strategy):
    V, F = model
    limit = 0.05
    tic = time.perf_counter()
    result = warpcage.generate_cage(V, F, vertices=300, strategy=strategy, time_limit=limit, device=TEST_DEVICE)
    wall = time.perf_counter() - tic
    report = result.report
    assert not result.valid
    assert report.status.startswith("time limit reached: ")
    assert f"time limit of {limit:g} s reached before step 2" in report.attempts[0]["stopped"]
    assert report.attempts[0]["problems"] == ["not verified: time limit reached"]
    assert len(report.attempts) == 1
    assert not set(LATER_STAGES) & set(report.seconds)  # nothing ran after the start
    begun = report.seconds["total"] - report.seconds.get("envelope", 0.0) - report.seconds.get("decimate", 0.0)
    assert begun < limit + SLACK and wall < report.seconds["total"] + SLACK


def test_a_limit_in_step_4_leaves_the_cage_unverified(model, monkeypatch):
    """The limit runs out during step 4's first pull: the second pull and the verification are skipped."""
    import warpcage.pipeline as pipeline

    real = pipeline.tighten_outliers

    def slow(*args, **kwargs):
        out = real(*args, **kwargs)
        time.sleep(1.0)
        return out

    V, F = perturbed_sphere(1, subdivisions=3)
    free = warpcage.generate_cage(V, F, vertices=100, strategy="paper", device=TEST_DEVICE)
    assert free.valid
    monkeypatch.setattr(pipeline, "tighten_outliers", slow)
    limit = free.report.seconds["total"] - free.report.seconds["verify"] + 0.2  # past step 3, not past the pull
    result = warpcage.generate_cage(V, F, vertices=100, strategy="paper", time_limit=limit, device=TEST_DEVICE)
    assert not result.valid and result.report.status.startswith("time limit reached")
    assert "verify" not in result.report.seconds and "tighten" in result.report.seconds
