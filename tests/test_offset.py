"""Step 2: face points, normals and offsets against a hand computation."""

from __future__ import annotations

import numpy as np
import pytest

from warpcage.mesh import InputError
from warpcage.offset import WEIGHT_PRESETS, offset_cage, parse_weights, untangle
from warpcage.queries import self_hits

from synthetic import box, icosphere, tetrahedron


def reference_offset(V, F, w):
    """The paper's Eq. 4.2 written out face by face, corner by corner."""
    face_points = [[] for _ in V]
    normal_sum = np.zeros_like(V)
    for face in F:
        for k in range(3):
            i, a, b = face[k], face[(k + 1) % 3], face[(k + 2) % 3]
            m1 = (V[i] + V[a]) / 2
            m2 = (V[i] + V[b]) / 2
            c = (V[i] + V[a] + V[b]) / 3
            face_points[i].append(w[0] * m1 + w[1] * m2 + w[2] * c + w[3] * V[i])
            normal_sum[i] += np.cross(V[a] - V[i], V[b] - V[i])
    out = np.empty_like(V)
    for i in range(len(V)):
        mean = np.mean(face_points[i], axis=0)
        n = normal_sum[i] / np.linalg.norm(normal_sum[i])
        out[i] = V[i] + np.linalg.norm(V[i] - mean) * n
    return out


@pytest.mark.every_device
@pytest.mark.parametrize("mesh", [tetrahedron, box, lambda: icosphere(1)])
@pytest.mark.parametrize("weights", [WEIGHT_PRESETS["tight"], WEIGHT_PRESETS["loose"], (0.1, 0.2, 0.3, 0.4)])
def test_offset_matches_hand_computation(mesh, weights):
    V, F = mesh()
    out, normals, distance = offset_cage(V, F, weights, min_offset=0.0)
    np.testing.assert_allclose(out, reference_offset(V, F, weights), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(out - V, axis=1), distance, atol=1e-12)


@pytest.mark.every_device
def test_tetrahedron_apex_by_hand():
    """Apex (0,0,1) of the unit corner tetrahedron, equal weights, worked out on paper.

    Its faces are (0,1,3), (0,3,2), (1,2,3) with the apex v=(0,0,1). Per face the face point is
    (m1 + m2 + c + v) / 4: (5/24, 0, 7/12), (0, 5/24, 7/12) and (5/24, 5/24, 7/12). Their mean is
    v_a = (5/36, 5/36, 7/12), so the distance is |v - v_a| = sqrt(2 (5/36)^2 + (5/12)^2).
    """
    V, F = tetrahedron()
    out, normals, distance = offset_cage(V, F, WEIGHT_PRESETS["tight"], min_offset=0.0)
    assert distance[3] == pytest.approx(np.sqrt(2 * (5 / 36) ** 2 + (5 / 12) ** 2), abs=1e-12)


@pytest.mark.every_device
def test_figure4_weights_push_further_than_equal_weights():
    """The paper's Figure 4: weights (2, 2, 15, 1)/20 move a vertex further than equal ones."""
    V, F = icosphere(2)
    _, _, equal = offset_cage(V, F, (0.25, 0.25, 0.25, 0.25))
    _, _, figure4 = offset_cage(V, F, (2 / 20, 2 / 20, 15 / 20, 1 / 20))
    assert np.all(figure4 > equal)


@pytest.mark.every_device
def test_flat_symmetric_ring_still_moves():
    """A vertex in the middle of a flat, symmetric ring has the paper's distance 0; the minimum
    offset (a fraction of its mean edge length) still lifts it off the model."""
    angles = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles), np.zeros(6)], 1)
    V = np.concatenate([[[0.0, 0.0, 0.0]], ring, [[0.0, 0.0, -1.0]]])
    F = np.array([[0, 1 + k, 1 + (k + 1) % 6] for k in range(6)] + [[7, 1 + (k + 1) % 6, 1 + k] for k in range(6)])
    _, _, paper = offset_cage(V, F, "tight", min_offset=0.0)
    out, _, distance = offset_cage(V, F, "tight", min_offset=0.05)
    assert paper[0] == pytest.approx(0.0, abs=1e-15)
    assert distance[0] == pytest.approx(0.05, abs=1e-12)  # mean edge length at the centre is 1
    assert out[0, 2] == pytest.approx(0.05, abs=1e-12)


@pytest.mark.every_device
def test_offset_moves_outward_on_convex_mesh():
    V, F = icosphere(2)
    out, _, _ = offset_cage(V, F, "tight")
    assert np.all(np.linalg.norm(out, axis=1) > np.linalg.norm(V, axis=1))


@pytest.mark.parametrize("text, expected", [
    ("tight", (0.25, 0.25, 0.25, 0.25)),
    ("loose", (0.02, 0.02, 0.95, 0.01)),
    ("0.1,0.2,0.3,0.4", (0.1, 0.2, 0.3, 0.4)),
])
def test_parse_weights(text, expected):
    assert parse_weights(text) == pytest.approx(expected)


@pytest.mark.parametrize("bad", ["wide", "0.5,0.5", "0.5,0.5,0.5,0.5", "-0.1,0.4,0.4,0.3", "nan,0,0,1", (1, 0, 0)])
def test_parse_weights_rejects(bad):
    with pytest.raises(InputError):
        parse_weights(bad)


@pytest.mark.every_device
def test_untangle_pulls_back_what_crosses():
    """A box whose offset pushes one corner through the opposite face: that corner is pulled back
    until nothing crosses, while the offset of a vertex far from it is kept."""
    V, F = box()
    centre = V.mean(axis=0)
    pushed = V + 0.1 * (V - centre)
    pushed[7] = [0.5, 0.5, -0.5]  # corner (1,1,1) pushed through the bottom face
    out, pulled = untangle(V, pushed, F)
    assert pulled >= 1
    assert not np.any(self_hits(out, F, np.arange(len(F))) >= 0)
    assert not np.allclose(out[7], pushed[7])
    assert np.count_nonzero(np.all(out == pushed, axis=1)) >= 1


@pytest.mark.every_device
def test_untangle_keeps_clean_offsets():
    V, F = icosphere(2)
    pushed = V * 1.1
    out, pulled = untangle(V, pushed, F)
    assert pulled == 0
    np.testing.assert_array_equal(out, pushed)
