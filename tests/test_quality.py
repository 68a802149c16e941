"""Triangle quality: slivers, degenerate faces and duplicate positions are found and counted."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from warpcage.geometry import smallest_angles
from warpcage.kernels.quality import MIN_ANGLE_DEGREES, is_sliver, triangle_quality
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


@wp.kernel
def _slivers(points: wp.array(dtype=wp.vec3d), tris: wp.array(dtype=wp.vec3i), out: wp.array(dtype=wp.int32)):
    t = tris[wp.tid()]
    out[wp.tid()] = wp.where(is_sliver(points[t[0]], points[t[1]], points[t[2]]), 1, 0)


def _isosceles_at(angle: float, order: tuple[int, int, int], scale: float, shift: float) -> np.ndarray:
    """An isosceles triangle of apex angle ``angle`` (degrees), rotated out of the axes, scaled and
    moved, its corners in ``order``."""
    t = np.radians(angle)
    V = np.array([[0.0, 0, 0], [1, 0, 0], [np.cos(t), np.sin(t), 0]])
    c, s = np.cos(0.7), np.sin(0.7)
    turn = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return (V @ turn.T * scale + shift)[list(order)]


@pytest.mark.parametrize("order", [(0, 1, 2), (1, 2, 0), (2, 0, 1), (0, 2, 1)])
@pytest.mark.parametrize("scale, shift", [(1.0, 0.0), (1e-3, 5.0), (250.0, -40.0)])
def test_host_and_device_agree_at_the_threshold(device, order, scale, shift):
    """A triangle just under ``MIN_ANGLE_DEGREES`` is a sliver, one just over is not, by each
    definition: ``geometry.smallest_angles`` (host), ``is_sliver`` (device, step 3 and tightening)
    and ``triangle_quality`` (device, verification)."""
    angles = MIN_ANGLE_DEGREES * np.array([1.0 - 1e-9, 1.0 + 1e-9, 1.0 - 1e-6, 1.0 + 1e-6])
    V = np.concatenate([_isosceles_at(a, order, scale, shift) for a in angles])
    F = np.arange(len(V)).reshape(-1, 3)
    expected = [1, 0, 1, 0]
    host = (smallest_angles(V, F) < MIN_ANGLE_DEGREES).astype(int)
    out = wp.empty(len(F), dtype=wp.int32, device=device)
    wp.launch(_slivers, dim=len(F), inputs=[wp.array(V, dtype=wp.vec3d, device=device),
                                           wp.array(F, dtype=wp.vec3i, device=device)], outputs=[out], device=device)
    assert host.tolist() == out.numpy().tolist() == expected
    verified = [cage_quality(V, F[k:k + 1], scale)["sliver_faces"] for k in range(len(F))]
    assert verified == expected


def test_host_and_device_smallest_angles_agree(device):
    rng = np.random.default_rng(3)
    V = rng.normal(size=(300, 3))
    F = rng.integers(0, len(V), size=(400, 3))
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])]
    out = [wp.empty(len(F), dtype=wp.float64, device=device) for _ in range(3)]
    wp.launch(triangle_quality, dim=len(F), inputs=[wp.array(V, dtype=wp.vec3d, device=device),
                                                   wp.array(F, dtype=wp.vec3i, device=device)],
              outputs=out, device=device)
    np.testing.assert_allclose(out[0].numpy(), smallest_angles(V, F), rtol=1e-9, atol=1e-9)
