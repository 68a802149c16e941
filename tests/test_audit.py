"""The independent audit: it finds what it exists for, and vcglib's coplanar false alarm is overruled."""

from __future__ import annotations

import numpy as np
import pytest

from warpcage.audit import _any_meets, _meets_exactly, _selected_self_intersections, audit_cage, numpy_winding_numbers

from synthetic import box, icosphere

pytest.importorskip("pymeshlab")

# Two faces of a CAD cage on the plane y = 0.0085, apart in it, with bounding boxes that just touch
# (in z): vcglib flags them both.
APART = np.array([[0.00862846057862051, 0.008503864519298078, 0.01961384899914278],
                  [0.007514507044106698, 0.008503864519298077, 0.020727803930640165],
                  [0.008999778889119597, 0.008503864519298078, 0.02035648562014121],
                  [0.005719924410868767, 0.008503864519298077, 0.022189415265074786],
                  [0.0053391833789646626, 0.008503864519298078, 0.026542576029896736],
                  [0.00974236149340868, 0.008503864519298078, 0.02072775550186634]])
PAIR = np.array([[0, 1, 2], [3, 4, 5]])


def test_vcglib_flags_coplanar_faces_that_lie_apart():
    assert _selected_self_intersections(APART, PAIR).all()  # the false alarm the audit overrules


def _meets(V):
    """The separating-axes verdict on faces 0-2 and 3-5 of ``V``, in float64 and exactly (they agree)."""
    fast, exact = _any_meets(V[:3], V[None, 3:]), _meets_exactly(V[:3], V[3:])
    assert fast == exact
    return fast


def test_coplanar_faces_apart_do_not_intersect():
    assert not _meets(APART)


def test_coplanar_faces_that_overlap_intersect():
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 0, 2], [0.5, 0, 0.5], [3, 0, 0.5], [0.5, 0, 3]], dtype=float)
    assert _meets(V)
    V[3:] += (3.0, 0.0, 3.0)  # now apart
    assert not _meets(V)
    V[3:] -= (2.0, 0.0, 2.0)  # corner (1.5, 0, 1.5): beyond the hypotenuse x + z = 2
    assert not _meets(V)
    V[3:] -= (0.5, 0.0, 0.5)  # touching at the point (1, 0, 1)
    assert _meets(V)


@pytest.mark.parametrize("lift, expected", [(0.0, True), (0.5, False)])
def test_crossing_faces(lift, expected):
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [0.5, 0.5, -1 + lift * 3], [0.5, 0.5, 1 + lift * 3],
                  [1.5, 1.5, lift * 3]], dtype=float)
    assert _meets(V) is expected


def test_audit_passes_a_clear_cage_and_fails_a_cutting_one():
    V, F = icosphere(2)
    clear = audit_cage(*box((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5)), V, F)
    assert clear["valid"] and clear["cage_faces_intersecting"] == 0
    cut = audit_cage(*box((-0.9, -0.9, -0.9), (0.9, 0.9, 0.9)), V, F)
    assert not cut["valid"] and cut["cage_faces_intersecting"] == 12 and cut["model_faces_hit"] > 0


def test_audit_overrules_the_false_alarm_in_a_whole_cage():
    """The two faces apart, each closed into a thin tetrahedron below its plane, around a small model."""
    def tetrahedron_under(tri):
        apex = tri.mean(axis=0) - (0.0, 0.001, 0.0)
        return np.concatenate([tri, apex[None]]), np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]])

    (VA, FA), (VB, FB) = tetrahedron_under(APART[:3]), tetrahedron_under(APART[3:])
    if np.dot(np.cross(VA[1] - VA[0], VA[2] - VA[0]), VA[3] - VA[0]) > 0:  # outward: the apex behind each face
        FA, FB = FA[:, ::-1], FB[:, ::-1]
    cage_V, cage_F = np.concatenate([VA, VB]), np.concatenate([FA, FB + 4])
    assert _selected_self_intersections(cage_V, cage_F).any()
    model_V = VA.mean(axis=0) + 1e-5 * np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1], [0, -1, 0]])
    model_V[:, 1] -= 0.0002
    result = audit_cage(cage_V, cage_F, model_V, np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]]))
    assert result["cage_faces_intersecting"] == 0 and result["model_faces_hit"] == 0


def test_numpy_winding_numbers_of_a_box():
    V, F = box((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    w = numpy_winding_numbers(np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]]), V, F)
    np.testing.assert_allclose(w, [1.0, 0.0], atol=1e-12)
