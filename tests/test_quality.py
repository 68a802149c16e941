"""Triangle quality: slivers, degenerate faces and duplicate positions are found and counted."""

from __future__ import annotations

import numpy as np
import pytest

from warpcage.kernels.quality import MIN_ANGLE_DEGREES
from warpcage.quality import cage_quality, duplicate_positions

from synthetic import box, icosphere

# kernel- and query-level tests: once per Warp device (tests/conftest.py)
pytestmark = pytest.mark.every_device


def test_equilateral_triangle():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]])
    q = cage_quality(V, np.array([[0, 1, 2]]), 1.0)
    assert q["min_angle"] == pytest.approx(60.0)
    assert q["max_edge_ratio"] == pytest.approx(1.0)
    assert q["min_altitude"] == pytest.approx(np.sqrt(3) / 2)
    assert q["sliver_faces"] == q["degenerate_faces"] == q["duplicate_vertices"] == 0


@pytest.mark.parametrize("angle", [0.5 * MIN_ANGLE_DEGREES, 2.0 * MIN_ANGLE_DEGREES])
def test_smallest_angle_decides_a_sliver(angle):
    t = np.radians(angle)
    V = np.array([[0.0, 0, 0], [1, 0, 0], [np.cos(t), np.sin(t), 0]])  # isosceles, apex angle t
    q = cage_quality(V, np.array([[0, 1, 2]]), 1.0)
    assert q["min_angle"] == pytest.approx(angle, rel=1e-6)
    assert q["sliver_faces"] == int(angle < MIN_ANGLE_DEGREES)


def test_collinear_face_is_degenerate_not_sliver():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, 0, 0]])
    q = cage_quality(V, np.array([[0, 1, 2]]), 1.0)
    assert q["degenerate_faces"] == 1 and q["sliver_faces"] == 0 and q["min_angle"] == 0.0


def test_duplicate_positions_across_grid_cells():
    rng = np.random.default_rng(0)
    V = rng.uniform(size=(500, 3))
    assert duplicate_positions(V, 1e-9) == 0
    # near-duplicates placed to straddle any rounding cell
    twins = V[:7] + 3e-10
    assert duplicate_positions(np.concatenate([V, twins]), 1e-9) == 7


def test_a_clean_sphere_passes():
    V, F = icosphere(2)
    q = cage_quality(V, F, 2.0)
    assert q["min_angle"] > 50 and q["sliver_faces"] == 0 and q["duplicate_vertices"] == 0
    V, F = box()
    assert cage_quality(V, F, 1.0)["min_angle"] == pytest.approx(45.0)
