"""The distance bound (:mod:`warpcage.bound`): the coarsest cage within ``max_distance`` of the model,
checked by an independent distance and the audit; the search's steps on known distance laws; the
bound's errors and the command line's exit codes."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
import trimesh

import warpcage
from commands import error_line, run_command
from conftest import TEST_DEVICE
from snapshots import folder_snapshot
from synthetic import perturbed_sphere
from warpcage import cli
from warpcage.audit import audit_cage
from warpcage.bound import CLOSE_ENOUGH, MAX_TRIES, BoundResult, Try, next_size
from warpcage.data import bundled_model
from warpcage.mesh import InputError, load_mesh

pytest.importorskip("pymeshlab", reason="the cages of these tests are decimated, and audited, with pymeshlab")


@pytest.fixture(scope="module")
def spot():
    return load_mesh(bundled_model())


@pytest.fixture(scope="module")
def spot_within_2_percent(spot):
    return warpcage.generate_cage(*spot, max_distance="2%", device=TEST_DEVICE)


@pytest.fixture
def blob(tmp_path) -> str:
    V, F = perturbed_sphere(1, subdivisions=3)  # 642 vertices
    path = tmp_path / "model.ply"
    trimesh.Trimesh(V, F, process=False).export(path)
    return str(path)


def surface_distance(model, cage) -> float:
    """The largest distance from the model's vertices and face centroids to the cage's surface, by
    pymeshlab (vcglib), relative to the model's bounding-box diagonal."""
    import pymeshlab

    V, F = model
    points = np.concatenate([V, V[F].mean(axis=1)])
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(points))
    ms.add_mesh(pymeshlab.Mesh(np.asarray(cage[0], np.float64), np.asarray(cage[1], np.int32)))
    found = ms.get_hausdorff_distance(sampledmesh=0, targetmesh=1, samplevert=True, sampleedge=False,
                                      sampleface=False, samplenum=len(points))
    return found["max"] / float(np.linalg.norm(np.ptp(V, axis=0)))


# ---------------------------------------------------------------------------------------------
# the search on known distance laws (no cages)


def _search(distance, start: int, bound: float, largest: int = 100_000) -> list[Try]:
    """The sizes :func:`next_size` tries against a made-up law ``distance(size)``."""
    tries, size = [], start
    while size is not None and len(tries) < MAX_TRIES:
        tries.append(Try(size, size, 2 * size, True, distance(size), 0.0))
        size = next_size(tries, bound, largest)
    return tries


@pytest.mark.parametrize("start", [20, 500, 20_000])
@pytest.mark.parametrize("exponent", [0.5, 0.3, 1.0])
def test_the_search_brackets_the_smallest_passing_size_to_within_10_percent(start, exponent):
    law = lambda n: 0.5 * n ** -exponent  # noqa: E731
    bound = 0.02
    smallest = math.ceil((0.5 / bound) ** (1 / exponent))  # law(n) <= bound from here on
    tries = _search(law, start, bound)
    passing = [t.size for t in tries if t.distance <= bound]
    assert passing and min(passing) >= smallest
    assert min(passing) <= CLOSE_ENOUGH * smallest + 1
    assert len(tries) < MAX_TRIES


def test_a_bound_out_of_reach_ends_at_the_largest_size():
    tries = _search(lambda n: 0.05 + 1.0 / n, 500, 0.01, largest=3000)
    assert tries[-1].size == 3000 and all(t.distance > 0.01 for t in tries)
    assert [t.size for t in tries] == sorted(t.size for t in tries)  # it only grew


def test_a_bound_met_everywhere_ends_at_the_smallest_size():
    tries = _search(lambda n: 0.001, 500, 0.01)
    assert tries[-1].size == 4


def test_the_search_ends_on_a_law_that_is_not_monotonic():
    rng = np.random.default_rng(0)
    noise = {}
    tries = _search(lambda n: noise.setdefault(n, 0.5 * n ** -0.5 * rng.uniform(0.7, 1.4)), 500, 0.02)
    assert len(tries) <= MAX_TRIES and len({t.size for t in tries}) == len(tries)


def test_invalid_tries_count_as_too_far():
    tries = [Try(500, 0, 0, False, math.inf, 0.0)]
    assert next_size(tries, 0.02, 10_000) == 1000  # twice the size, no distance to go by


# ---------------------------------------------------------------------------------------------
# real cages


def test_the_cage_found_is_valid_within_the_bound_and_a_tenth_smaller_is_not(spot, spot_within_2_percent):
    result = spot_within_2_percent
    assert isinstance(result, BoundResult) and result.met and result.valid
    V, F = result.numpy()
    assert audit_cage(V, F, *spot)["valid"]
    assert surface_distance(spot, (V, F)) <= 0.02 * (1 + 1e-5)
    assert result.distance == pytest.approx(surface_distance(spot, (V, F)), rel=1e-4)
    kept = min((t for t in result.tries if t.passes(0.02)), key=lambda t: t.faces)
    assert kept.faces == len(F)
    below = [t for t in result.tries if not t.passes(0.02) and t.size < kept.size]
    assert below and max(t.size for t in below) * CLOSE_ENOUGH >= kept.size  # bracketed to within 10%


def test_the_report_gives_the_distance_reached_and_the_sizes_tried(spot_within_2_percent):
    report = spot_within_2_percent.to_dict()
    bound = report["distance_bound"]
    assert bound["met"] and bound["asked"] == "2%" and bound["max_distance"] == 0.02
    assert bound["distance"] == pytest.approx(spot_within_2_percent.distance)
    assert [t["size"] for t in bound["tried"]] == [t.size for t in spot_within_2_percent.tries]
    assert bound["tried"][0]["size"] == 500  # the default size is the first guess
    json.dumps(report, allow_nan=False)


def test_a_bound_in_model_units_is_the_same_search(spot, spot_within_2_percent):
    from warpcage.geometry import bbox_diagonal
    from warpcage.mesh import clean_mesh

    diag = bbox_diagonal(clean_mesh(*spot)[0])
    result = warpcage.generate_cage(*spot, max_distance=0.02 * diag, device=TEST_DEVICE)
    assert [t.size for t in result.tries] == [t.size for t in spot_within_2_percent.tries]
    assert result.max_distance == pytest.approx(0.02)


def test_a_size_given_is_the_first_guess():
    V, F = perturbed_sphere(1, subdivisions=3)
    result = warpcage.generate_cage(V, F, faces=100, max_distance="5%", device=TEST_DEVICE)
    assert result.kind == "faces" and result.tries[0].size == 100
    assert result.met and result.distance <= 0.05


def test_an_unreachable_bound_returns_the_closest_cage_not_met():
    V, F = perturbed_sphere(1, subdivisions=2)  # 162 vertices: the largest size is cheap
    result = warpcage.generate_cage(V, F, max_distance="0.01%", device=TEST_DEVICE)
    assert not result.met and not result.valid and result.cage.valid
    assert result.tries[-1].size == len(V)
    assert result.distance == min(t.distance for t in result.tries if t.valid) > 0.0001
    assert "no cage within 0.01%" in result.status and "closest" in result.status
    assert "parts" not in result.status  # one part: nothing inside another sets the floor


def test_an_unreachable_bound_on_a_model_of_overlapping_parts_says_what_sets_the_floor():
    V, F = perturbed_sphere(1, subdivisions=2)
    V2 = np.concatenate([V, 0.8 * V + [0.5, 0.0, 0.0]])  # a second part, half inside the first
    F2 = np.concatenate([F, F + len(V)])
    result = warpcage.generate_cage(V2, F2, max_distance="0.01%", device=TEST_DEVICE)
    assert not result.met
    assert "the model has 2 parts: its vertices inside other parts" in result.status


@pytest.mark.parametrize("bound, fragment", [
    (0, "more than 0"), (-0.1, "more than 0"), ("0%", "more than 0"), ("-2%", "more than 0"),
    (math.nan, "finite"), (math.inf, "finite"), ("inf%", "finite"), ("two", "percentage"), (True, "finite"),
])
def test_bad_bounds_are_one_line_input_errors(bound, fragment):
    V, F = perturbed_sphere(1, subdivisions=2)
    with pytest.raises(InputError, match=fragment) as info:
        warpcage.generate_cage(V, F, max_distance=bound, device=TEST_DEVICE)
    assert "\n" not in str(info.value)


def test_a_bound_with_levels_or_an_initial_cage_is_refused():
    V, F = perturbed_sphere(1, subdivisions=2)
    with pytest.raises(InputError, match="not a list"):
        warpcage.generate_cage(V, F, vertices=[100, 40], max_distance="2%", device=TEST_DEVICE)
    with pytest.raises(InputError, match="initial cage"):
        warpcage.generate_cage(V, F, max_distance="2%", initial_cage=(1.2 * V, F), device=TEST_DEVICE)


# ---------------------------------------------------------------------------------------------
# the command line


def test_the_command_line_writes_the_cage_within_the_bound_and_reports_the_search(capsys, tmp_path, blob):
    cage, report_path = tmp_path / "cage.obj", tmp_path / "report.json"
    code, out, err = run_command(capsys, "generate", blob, "-o", str(cage), "--max-distance", "4%",
                                 "--device", TEST_DEVICE, "--report", str(report_path))
    assert code == cli.EXIT_VALID, err
    model = load_mesh(blob)
    assert audit_cage(*load_mesh(cage), *model)["valid"]
    assert surface_distance(model, load_mesh(cage)) <= 0.04 * (1 + 1e-5)
    report = json.loads(report_path.read_text())
    assert report["valid"] and report["distance_bound"]["met"] and report["distance_bound"]["tried"]
    assert report["input"]["sha256"] and "distance bound 4%: met" in out


@pytest.mark.parametrize("bound, fragment", [
    ("0", "more than 0"), ("0%", "more than 0"), ("nan", "finite"), ("inf%", "finite"), ("-1", "more than 0"),
    ("2 %x", "percentage"),
])
def test_bad_bounds_exit_2_with_one_line_and_write_nothing(capsys, tmp_path, blob, bound, fragment, monkeypatch):
    def no_loading(path):
        raise AssertionError("the model was read before the options were checked")

    monkeypatch.setattr(warpcage.mesh, "load_mesh", no_loading)
    before = folder_snapshot(tmp_path)
    code, _, err = run_command(capsys, "generate", blob, "-o", str(tmp_path / "cage.obj"), "--max-distance", bound,
                               "--device", TEST_DEVICE, "-q")
    assert code == cli.EXIT_USAGE, err
    assert fragment in error_line(err)
    assert folder_snapshot(tmp_path) == before


def test_an_unreachable_bound_exits_1_with_the_closest_distance_and_keeps_it_only_if_asked(capsys, tmp_path):
    V, F = perturbed_sphere(1, subdivisions=2)
    model = tmp_path / "model.ply"
    trimesh.Trimesh(V, F, process=False).export(model)
    cage, report_path = tmp_path / "cage.obj", tmp_path / "report.json"
    argv = [str(model), "-o", str(cage), "--max-distance", "0.01%", "--device", TEST_DEVICE, "-q",
            "--report", str(report_path)]
    code, _, err = run_command(capsys, "generate", *argv)
    assert code == cli.EXIT_INVALID and "closest valid cage is" in err and err.strip().endswith("nothing written")
    assert not cage.exists()
    report = json.loads(report_path.read_text())
    assert report["distance_bound"]["met"] is False and report["distance_bound"]["distance"] > 0.0001
    code, _, err = run_command(capsys, "generate", *argv, "--keep-invalid")
    assert code == cli.EXIT_INVALID and f"written to {cage}" in err
    assert audit_cage(*load_mesh(cage), V, F)["valid"]  # the closest cage is still a cage


def test_batch_refuses_a_bound(capsys, tmp_path, blob):
    code, _, err = run_command(capsys, "batch", blob, "-o", str(tmp_path / "out"), "--max-distance", "2%", "-q")
    assert code == cli.EXIT_USAGE and "for 'warpcage generate'" in err
    assert not os.path.exists(tmp_path / "out") or not os.listdir(tmp_path / "out")


def test_the_search_finds_a_passing_size_below_a_failing_stretch():
    # passes from 400 on, except on 430..620 (one feature of the model followed at some sizes only)
    law = lambda n: 0.03 if 430 <= n <= 620 else 0.4 * n ** -0.5  # noqa: E731
    tries = _search(law, 500, 0.02)
    passing = [t.size for t in tries if t.distance <= 0.02]
    assert min(passing) <= CLOSE_ENOUGH * 400 + 1
