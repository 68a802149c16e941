"""Step 1's parallel quadric edge collapse on the Warp device (``decimator="warp"``)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import warpcage
from warpcage.decimate import AUTO_WARP_FACES, decimate, decimator_for, euler_characteristic
from warpcage.device import device_mesh
from warpcage.mesh import InputError
from warpcage.queries import nearest_on
from warpcage.topology import is_closed_manifold
from warpcage.warp_decimate import CollapseRecord, warp_decimate

from conftest import TEST_DEVICE
from synthetic import box, icosphere, perturbed_sphere, torus

# the warp decimation's largest distance from the model may exceed pymeshlab's by this factor at most
# (measured: 0.7 to 1.4 times on the shared models and the synthetic ones)
HAUSDORFF_FACTOR = 2.0


def _one_sided(A: tuple, B: tuple) -> float:
    """The largest distance from the vertices and face centroids of mesh ``A`` to the surface of ``B``."""
    points = np.concatenate([A[0], A[0][A[1]].mean(axis=1)])
    nearest, _, _ = nearest_on(device_mesh(*B, device=TEST_DEVICE), points, False, normals=False)
    return float(np.linalg.norm(nearest - points, axis=1).max())


def hausdorff(A: tuple, B: tuple) -> float:
    """The symmetric Hausdorff distance of two meshes ``(V, F)``, sampled at vertices and centroids."""
    return max(_one_sided(A, B), _one_sided(B, A))


def _diagonal(V: np.ndarray) -> float:
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


@pytest.mark.parametrize("mesh, target", [(lambda: icosphere(4), 300), (lambda: torus(n_major=64, n_minor=24), 400),
                                          (lambda: perturbed_sphere(3, subdivisions=4), 500)],
                         ids=["sphere", "torus", "bumpy-sphere"])
def test_a_closed_manifold_stays_one_at_the_target(mesh, target):
    V, F = mesh()
    record = CollapseRecord()
    dV, dF = warp_decimate(V, F, target, device=TEST_DEVICE, record=record)
    assert abs(len(dF) - target) <= 0.02 * target and not record.stuck
    assert is_closed_manifold(dF, len(dV)) and len(np.unique(dF)) == len(dV)
    assert euler_characteristic(dF) == euler_characteristic(F)  # the torus keeps its hole
    out = trimesh.Trimesh(dV, dF, process=False)
    assert out.is_watertight and out.is_winding_consistent and out.volume > 0
    assert record.rounds >= 1 and record.collapses == (len(F) - len(dF)) // 2


def test_the_same_input_gives_the_same_output():
    V, F = perturbed_sphere(7, subdivisions=4)
    first = warp_decimate(V, F, 400, device=TEST_DEVICE)
    again = warp_decimate(V, F, 400, device=TEST_DEVICE)
    np.testing.assert_array_equal(first[1], again[1])
    np.testing.assert_array_equal(first[0], again[0])


def test_the_same_output_however_the_cpu_launches_are_split(monkeypatch):
    """The costs' launch is cut into chunks of rows on the CPU's cores (:mod:`warpcage.launch`);
    one thread or four give the same mesh, bit for bit."""
    V, F = perturbed_sphere(4, subdivisions=4)
    monkeypatch.setattr("warpcage.warp_decimate.COSTLY_ROWS", 64)  # chunks even for this small mesh
    monkeypatch.setenv("WARPCAGE_CPU_THREADS", "1")
    alone = warp_decimate(V, F, 300, device=TEST_DEVICE)
    monkeypatch.setenv("WARPCAGE_CPU_THREADS", "4")
    split = warp_decimate(V, F, 300, device=TEST_DEVICE)
    np.testing.assert_array_equal(alone[1], split[1])
    np.testing.assert_array_equal(alone[0], split[0])


def test_a_scaled_copy_decimates_to_the_scaled_result():
    """It works in the unit frame: no tolerance depends on the model's size (a power of two scales
    without rounding, so the copy's collapses are the same ones)."""
    V, F = torus(n_major=48, n_minor=16)
    small = warp_decimate(V, F, 300, device=TEST_DEVICE)
    big = warp_decimate(1024.0 * V, F, 300, device=TEST_DEVICE)
    np.testing.assert_array_equal(big[1], small[1])
    np.testing.assert_allclose(big[0], 1024.0 * small[0], rtol=1e-12, atol=1e-9)


def test_nothing_to_do_and_the_smallest_closed_mesh():
    V, F = icosphere(1)
    dV, dF = warp_decimate(V, F, len(F), device=TEST_DEVICE)
    np.testing.assert_array_equal(dF, F)
    V, F = box()  # 12 faces; a closed mesh of 4 faces is a tetrahedron, below which no collapse is valid
    dV, dF = warp_decimate(V, F, 4, device=TEST_DEVICE)
    assert len(dF) >= 4 and is_closed_manifold(dF, len(dV))


def test_an_open_mesh_is_refused_and_decimate_gives_it_to_pymeshlab():
    pytest.importorskip("pymeshlab", reason="the fallback is pymeshlab's")
    V, F = icosphere(3)
    with pytest.raises(InputError, match="closed"):
        warp_decimate(V, F[1:], 200, device=TEST_DEVICE)
    record = {}
    decimate(V, F[1:], 200, decimator="warp", record=record)
    assert record["decimator"] == "pymeshlab"
    record = {}
    dV, dF = decimate(V, F, 200, decimator="warp", record=record)
    assert record["decimator"] == "warp" and record["rounds"] >= 1 and abs(len(dF) - 200) <= 4


@pytest.mark.parametrize("mesh, target", [(lambda: perturbed_sphere(5, subdivisions=4), 300),
                                          (lambda: torus(n_major=96, n_minor=32), 500)], ids=["bumpy-sphere", "torus"])
def test_as_close_to_the_model_as_pymeshlab_on_synthetic_models(mesh, target):
    pytest.importorskip("pymeshlab", reason="the comparison is with pymeshlab")
    V, F = mesh()
    ours = hausdorff((V, F), warp_decimate(V, F, target, device=TEST_DEVICE))
    theirs = hausdorff((V, F), decimate(V, F, target))
    assert ours <= HAUSDORFF_FACTOR * theirs, (ours / _diagonal(V), theirs / _diagonal(V))


@pytest.mark.parametrize("name, target", [("bunny", 1000), ("spot", 600), ("fandisk", 800)])
def test_as_close_to_the_model_as_pymeshlab_on_shared_models(models_dir, manifest, name, target):
    pytest.importorskip("pymeshlab", reason="the comparison is with pymeshlab")
    if name not in manifest:
        pytest.skip(f"{name} is not among the shared models")
    mesh = trimesh.load(models_dir / manifest[name]["file"], process=False)
    V, F = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    dV, dF = warp_decimate(V, F, target, device=TEST_DEVICE)
    assert abs(len(dF) - target) <= 0.02 * target and is_closed_manifold(dF, len(dV))
    ours, theirs = hausdorff((V, F), (dV, dF)), hausdorff((V, F), decimate(V, F, target))
    assert ours <= HAUSDORFF_FACTOR * theirs, (ours / _diagonal(V), theirs / _diagonal(V))


def test_generate_cage_with_the_warp_decimator_makes_a_valid_cage():
    pytest.importorskip("pymeshlab", reason="the audit uses pymeshlab")
    from warpcage.audit import audit_cage

    V, F = perturbed_sphere(2, subdivisions=4)
    result = warpcage.generate_cage(V, F, vertices=150, device=TEST_DEVICE, decimator="warp")
    assert result.valid and result.report.strategy == "paper"
    assert result.report.initial_cage["decimator"] == "warp"
    assert result.report.options["decimator"] == "warp"
    assert audit_cage(*result.numpy(), V, F)["valid"]


def test_the_envelope_start_with_the_warp_decimator():
    V, F = torus(n_major=64, n_minor=24)
    result = warpcage.generate_cage(V, F, vertices=120, device=TEST_DEVICE, decimator="warp", strategy="envelope")
    assert result.valid and result.report.initial_cage["decimator"] in ("warp", "warp+pymeshlab")


@pytest.mark.parametrize("value", ["fast", "", None, 3])
def test_a_bad_decimator_is_one_line_error(value):
    with pytest.raises(InputError, match="decimator") as error:
        warpcage.generate_cage(*icosphere(2), vertices=50, device=TEST_DEVICE, decimator=value)
    assert "\n" not in str(error.value) and "pymeshlab, warp" in str(error.value)


def test_auto_is_the_warp_decimator_for_large_collapses_on_cuda_and_pymeshlab_on_the_cpu():
    assert decimator_for("auto", "cuda:0", AUTO_WARP_FACES) == "warp"
    assert decimator_for("auto", "cuda:0", AUTO_WARP_FACES - 1) == "pymeshlab"
    assert decimator_for("auto", "cpu", 10 * AUTO_WARP_FACES) == "pymeshlab"
    assert decimator_for("pymeshlab", "cuda:1", 10 * AUTO_WARP_FACES) == "pymeshlab"
    assert decimator_for("warp", "cpu", 10) == "warp"


def test_generate_cage_names_the_decimator_auto_chose():
    pytest.importorskip("pymeshlab", reason="decimation needs pymeshlab")
    result = warpcage.generate_cage(*icosphere(3), vertices=60, device=TEST_DEVICE)
    assert result.report.options["decimator"] == "auto"
    assert result.report.initial_cage["decimator"] == "pymeshlab"  # a small collapse, on any device
