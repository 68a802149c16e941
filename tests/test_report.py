"""Tests of :mod:`warpcage.report`: plain-JSON ``to_dict``, strict ``to_json``, short ``repr``, units."""

from __future__ import annotations

import json

import numpy as np
import pytest

import warpcage
import warpcage.pipeline
from snapshots import folder_snapshot
from synthetic import icosphere
from warpcage.report import UNITS, Report

PLAIN_TYPES = (dict, list, str, int, float, bool, type(None))


def assert_plain(value, where="report") -> None:
    """Every value under ``value`` is a JSON type (dict keys str), and no float is NaN or infinite."""
    assert type(value) in PLAIN_TYPES, (where, type(value))
    if isinstance(value, float):
        assert np.isfinite(value), where
    if isinstance(value, dict):
        for key, item in value.items():
            assert type(key) is str, (where, key)
            assert_plain(item, f"{where}.{key}")
    if isinstance(value, list):
        for i, item in enumerate(value):
            assert_plain(item, f"{where}[{i}]")


def _strict_loads(text: str):
    def no_constants(name):
        raise AssertionError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=no_constants)


@pytest.fixture(scope="module")
def result(device):
    V, F = icosphere(3)
    return warpcage.generate_cage(V, F, vertices=60, device=device)


@pytest.fixture
def failed(verify_fails, device):
    """A run whose verification always finds a self-intersection: its report holds numpy locations."""
    V, F = icosphere(2)
    return warpcage.generate_cage(V, F, vertices=40, device=device)


def test_to_dict_is_plain_json_types(result, failed):
    for run in (result, failed):
        d = run.report.to_dict()
        assert_plain(d)
        assert json.dumps(d)  # what json.dumps(result.report) users want
    assert isinstance(failed.report.remaining["self_intersecting_faces"]["centroids"], np.ndarray)
    assert failed.report.to_dict()["remaining"]["self_intersecting_faces"]["count"] == 1


def test_to_json_is_strict_and_round_trips(result, failed):
    for run in (result, failed):
        assert _strict_loads(run.report.to_json()) == run.report.to_dict()
    assert "\n" not in result.report.to_json(indent=None)


def test_as_dict_is_to_dict(result):
    assert result.report.as_dict() == result.report.to_dict()


def test_non_finite_numbers_become_null():
    report = Report(distances={"a": float("nan"), "b": np.float32("inf"), "c": np.array([1.0, np.nan])},
                    checks={"n": np.int64(3), "ok": np.bool_(True)})
    d = report.to_dict()
    assert d["distances"] == {"a": None, "b": None, "c": [1.0, None]}
    assert d["checks"] == {"n": 3, "ok": True} and type(d["checks"]["n"]) is int and type(d["checks"]["ok"]) is bool
    _strict_loads(report.to_json())


def test_write_gives_the_json_atomically(tmp_path, result):
    path = tmp_path / "report.json"
    result.report.write(path)
    assert path.read_text() == result.report.to_json() + "\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json"]


def test_write_failure_leaves_nothing(tmp_path, result, monkeypatch):
    (tmp_path / "report.json").write_text("previous\n")
    before = folder_snapshot(tmp_path)

    def broken(self, indent=2):
        raise RuntimeError("encoding failed")

    monkeypatch.setattr(Report, "to_json", broken)
    with pytest.raises(RuntimeError):
        result.report.write(tmp_path / "report.json")
    assert folder_snapshot(tmp_path) == before


def test_repr_of_result_and_report_is_one_short_line(result, failed):
    for run in (result, failed):
        for text in (repr(run), str(run), repr(run.report)):
            assert "\n" not in text and len(text) < 300, text
            assert f"valid={run.valid}" in text and f"strategy={run.report.strategy!r}" in text
            assert f"vertices={len(run.numpy()[0])}" in text and f"faces={len(run.numpy()[1])}" in text
            assert f"seconds={run.report.seconds['total']}" in text
    assert repr(result).startswith("CageResult(") and repr(result.report).startswith("Report(")
    assert "status=" in repr(failed) and "status=" not in repr(result)


def test_units_say_what_lengths_are_relative_to(result):
    units = result.report.to_dict()["units"]
    assert units == UNITS
    for name in ("mean_offset", "median_clearance", "distances", "bounding-box diagonal"):
        assert name in units["lengths"]
    assert "one-sided" in units["distances"] and "model vertex" in units["distances"]
    # and the numbers they describe are there, as fractions of the diagonal
    d = result.report.to_dict()
    assert 0 < d["initial_cage"]["mean_offset"] < 1
    assert 0 < d["distances"]["model_to_cage_max"] < 1


def test_report_gives_peak_memory(result, device):
    memory = result.report.to_dict()["memory"]
    assert set(memory) == {"peak_host_mb", "peak_device_mb"}
    assert memory["peak_host_mb"] > 50  # Warp and numpy alone take more
    assert (memory["peak_device_mb"] is None) == (not device.startswith("cuda"))
    assert "peak_host_mb" in result.report.units["memory"]


def test_no_empty_fallback_field(result):
    """The attempts say what was tried; there is no ``fallback`` field that nothing fills."""
    assert "fallback" not in result.report.to_dict() and result.report.to_dict()["attempts"]
    assert result.report.to_dict()["schema_version"] == 3


def test_the_plan_is_reported_with_its_reason_and_measurements(result):
    """``plan``: the starts in order, why, what was measured; the summary says it in one line, and
    the measurements are no longer in ``input``."""
    plan = result.report.to_dict()["plan"]
    assert plan["starts"] == ["paper", "envelope", "envelope", "envelope", "hull"]
    assert plan["reason"].startswith("paper first")
    assert set(plan["measurements"]) == {"folded_fraction", "thin_fraction", "target_faces"}  # no preview this small
    assert not {"folded_fraction", "thin_fraction", "preview_crossing"} & set(result.report.input)
    lines = result.report.summary().splitlines()
    assert f"plan: paper, envelope x3, hull ({plan['reason']})" in lines


def test_a_given_cage_is_the_whole_plan(device):
    V, F = icosphere(3)
    report = warpcage.generate_cage(V, F, initial_cage=(1.5 * V, F), device=device).report
    assert report.plan == {"starts": ["given"], "reason": "an initial cage was given", "measurements": {}}
