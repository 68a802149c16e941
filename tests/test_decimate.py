"""Step 1: target arithmetic and pymeshlab's quadric edge collapse."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from warpcage.decimate import decimate, euler_characteristic, target_faces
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
