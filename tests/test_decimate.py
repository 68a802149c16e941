"""Step 1: target arithmetic and pymeshlab's quadric edge collapse."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from warpcage.decimate import (PREREDUCE_ABOVE, PREREDUCE_FACTOR, _fast_collapse, _fast_collapse_around_pinches,
                               decimate, euler_characteristic, prereduced, target_faces)
from warpcage.topology import is_closed_manifold
from warpcage.mesh import InputError

from synthetic import icosphere, torus


def test_euler_characteristic():
    assert euler_characteristic(icosphere(2)[1]) == 2
    assert euler_characteristic(torus()[1]) == 0


def test_target_faces_from_vertices_uses_genus():
    assert target_faces(icosphere(2)[1], vertices=100) == 196  # 2 (V - 2)
    assert target_faces(torus()[1], vertices=100) == 200  # 2 (V - 0)
    assert target_faces(icosphere(2)[1], faces=150) == 150


@pytest.mark.parametrize("kwargs", [{}, {"vertices": 10, "faces": 10}, {"vertices": 3}, {"faces": 2}])
def test_target_faces_rejects(kwargs):
    with pytest.raises(InputError):
        target_faces(icosphere(2)[1], **kwargs)


@pytest.mark.parametrize("mesh, target", [(lambda: icosphere(4), 300), (lambda: torus(n_major=64, n_minor=24), 400)])
def test_decimation_hits_target_and_keeps_topology(mesh, target):
    pytest.importorskip("pymeshlab", reason="decimation needs pymeshlab")
    V, F = mesh()
    dV, dF = decimate(V, F, target)
    assert abs(len(dF) - target) <= 0.02 * target
    out = trimesh.Trimesh(dV, dF, process=False)
    assert out.is_watertight and out.is_winding_consistent and out.volume > 0
    assert euler_characteristic(dF) == euler_characteristic(F)


def test_parameters_do_not_leak_between_calls():
    """Every parameter is passed on every call, so results do not depend on earlier calls."""
    pytest.importorskip("pymeshlab", reason="decimation needs pymeshlab")
    V, F = icosphere(4)
    first = decimate(V, F, 200)
    decimate(*torus(), 100)  # a different call in between
    again = decimate(V, F, 200)
    np.testing.assert_array_equal(first[1], again[1])
    np.testing.assert_allclose(first[0], again[0])


def test_no_decimation_when_target_is_not_below_size():
    V, F = icosphere(1)
    dV, dF = decimate(V, F, len(F))
    np.testing.assert_array_equal(dF, F)


def test_prereduction_keeps_a_closed_manifold_or_gives_the_input():
    """fast-simplification reduces a fine closed mesh to a few times the target, closed and manifold,
    the same on every call and at every scale; below its threshold it does nothing."""
    pytest.importorskip("fast_simplification")
    V, F = icosphere(5)  # 20480 faces
    target = 500
    assert len(F) > PREREDUCE_ABOVE * target
    PV, PF = prereduced(V, F, target)
    assert len(PF) == PREREDUCE_FACTOR * target and is_closed_manifold(PF, len(PV))
    again_V, again_F = prereduced(V, F, target)
    np.testing.assert_array_equal(again_F, PF)
    np.testing.assert_array_equal(again_V, PV)
    big_V, big_F = prereduced(1000.0 * V, F, target)  # its thresholds are absolute: it works on a copy of one size
    np.testing.assert_array_equal(big_F, PF)
    np.testing.assert_allclose(big_V, 1000.0 * PV, rtol=1e-9, atol=1e-9)
    small_V, small_F = prereduced(V, F, len(F) // PREREDUCE_ABOVE)
    assert small_V is V and small_F is F


def test_decimation_with_prereduction_keeps_topology():
    pytest.importorskip("pymeshlab", reason="decimation needs pymeshlab")
    V, F = torus(n_major=160, n_minor=64)
    dV, dF = decimate(V, F, 600, prereduce=True)
    assert abs(len(dF) - 600) <= 12
    assert is_closed_manifold(dF, len(dV)) and euler_characteristic(dF) == 0


def test_a_pinched_prereduction_goes_the_rest_of_the_way_guarded(monkeypatch):
    """Where every fast collapse pinches the shell (here: made to), pymeshlab's guarded collapse
    takes the mesh to the pre-reduction's size, closed and manifold, once for the decimations after."""
    pytest.importorskip("fast_simplification")
    pytest.importorskip("pymeshlab", reason="decimation needs pymeshlab")
    import warpcage.decimate as decimation

    monkeypatch.setattr(decimation, "_fast_collapse", lambda *args: None)
    V, F = torus(n_major=160, n_minor=64)  # 20480 faces, genus 1
    target = 500
    PV, PF = prereduced(V, F, target)
    assert len(PF) <= PREREDUCE_FACTOR * target + 8
    assert is_closed_manifold(PF, len(PV)) and euler_characteristic(PF) == 0


def _sphere_and_thin_ring():
    """A 20480-face sphere beside a 512-face ring of tube radius 0.002, in the frame the
    pre-reduction collapses in (diagonal 100): collapsed to 2000 faces by fast-simplification,
    the ring pinches and the sphere does not."""
    from warpcage.decimate import PREREDUCE_SIZE
    from warpcage.geometry import unit_frame

    S, SF = icosphere(5)
    T, TF = torus(0.3, 0.002, 64, 4)
    V = np.concatenate([S, T + [3.0, 0.0, 0.0]])
    centre, scale = unit_frame(V, PREREDUCE_SIZE)
    return (V - centre) / scale, np.concatenate([SF, TF + len(S)]).astype(np.int32)


def test_a_pinched_fast_collapse_is_redone_around_the_pinch():
    """Where fast-simplification pinches one part, the collapse redone with that part kept out
    of it is a closed manifold of about the goal's faces, outward, both parts still there."""
    fast_simplification = pytest.importorskip("fast_simplification")
    V, F = _sphere_and_thin_ring()
    assert _fast_collapse(fast_simplification, V, F, 2000) is None  # the premise: it pinches
    out_V, out_F, kept = _fast_collapse_around_pinches(fast_simplification, V, F, 2000)
    assert is_closed_manifold(out_F, len(out_V)) and 0 < kept <= len(torus(0.3, 0.002, 64, 4)[1])
    assert abs(len(out_F) - 2000) <= 0.05 * 2000
    from warpcage.geometry import signed_volume
    from warpcage.queries import connected_components

    labels = connected_components(out_F, len(out_V))
    assert signed_volume(out_V, out_F) > 0 and len(np.unique(labels[out_F[:, 0]])) == 2
    ring = out_V[:, 0] > out_V[:, 0].min() + 0.6 * np.ptp(out_V[:, 0])
    assert ring.sum() >= 128  # the ring kept (most of) its 256 vertices, the sphere was collapsed
    again = _fast_collapse_around_pinches(fast_simplification, V, F, 2000)
    np.testing.assert_array_equal(again[1], out_F)  # deterministic
    record = {}  # the pre-reduction's way, to 4 times its target of 500
    rV, rF = prereduced(V.astype(np.float64), F.astype(np.int64), 500, record=record, factor=4)
    assert is_closed_manifold(rF, len(rV)) and len(rF) == len(out_F) and record["kept_faces"] == kept
    pytest.importorskip("pymeshlab", reason="the halvings end with pymeshlab's guarded collapse")
    plain_V, plain_F = prereduced(V.astype(np.float64), F.astype(np.int64), 500, around_pinches=False, record=record)
    assert is_closed_manifold(plain_F, len(plain_V)) and record["kept_faces"] == 0


def test_a_collapse_that_pinches_everywhere_is_refused():
    """A thin torus pinches all round: keeping it out of the collapse would keep all of it, so
    the redone collapse gives up (the pre-reduction then halves step by step)."""
    fast_simplification = pytest.importorskip("fast_simplification")
    V, F = torus(1.0, 0.01, 128, 16)
    assert _fast_collapse_around_pinches(fast_simplification, V * 100, F.astype(np.int32), 60) is None
