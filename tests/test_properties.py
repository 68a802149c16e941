"""Property tests of the whole pipeline on random closed meshes, targets, weights and transforms.

The invariant: whenever a result says valid, the independent audit (:func:`warpcage.audit.audit_cage`,
which shares no code with :mod:`warpcage.verify`) agrees; no input of this kind makes the pipeline
raise; and the command line leaves either a valid cage or no file at all.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import tempfile

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from synthetic import box, perturbed_sphere, torus
from warpcage import cli, generate_cage
from warpcage.audit import audit_cage
from warpcage.mesh import load_mesh, save_mesh
from conftest import TEST_DEVICE

pytest.importorskip("pymeshlab", reason="decimation and the audit need pymeshlab")

PROPERTY_SETTINGS = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# A rotation under which step 3 stalls on the 12 x 6 torus at 30 vertices, so that the fallback
# decides; its remeshed convex hull once came out non-manifold at scales 1e-2 and 1e4.
TORUS_ROTATION = np.array([
    [-0.7654408418250715, 0.5150443026794411, -0.3857845045405191],
    [0.130366070892672, 0.7111851317784567, 0.6908114040005895],
    [0.630162681556225, 0.4784820525523472, -0.6115144480379512],
])


def rotation_matrix(u) -> np.ndarray:
    """The rotation ``(3, 3)`` of three numbers ``u`` in [0, 1] (Shoemake's uniform quaternion).

    Parameters
    ----------
    u : three floats in [0, 1]
        Uniform in the unit cube gives rotations uniform over SO(3); every ``u`` gives a rotation.
    """
    u1, u2, u3 = (float(x) for x in u)
    a, b = np.sqrt(1.0 - u1), np.sqrt(u1)
    w, x = a * np.sin(2 * np.pi * u2), a * np.cos(2 * np.pi * u2)
    y, z = b * np.sin(2 * np.pi * u3), b * np.cos(2 * np.pi * u3)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def union_of_boxes(boxes) -> tuple[np.ndarray, np.ndarray]:
    """One mesh made of the given boxes, each a closed component; they may overlap.

    Parameters
    ----------
    boxes : list of (lo, size)
        Corner and edge lengths of each box.

    Returns
    -------
    V : (8k, 3) float array
    F : (12k, 3) int array
    """
    Vs, Fs = [], []
    for lo, size in boxes:
        V, F = box(lo, np.asarray(lo) + np.asarray(size))
        Fs.append(F + 8 * len(Vs))
        Vs.append(V)
    return np.concatenate(Vs), np.concatenate(Fs)


_unit = st.floats(-1.0, 1.0, allow_nan=False)
_vec3 = st.tuples(_unit, _unit, _unit)
rotations = st.tuples(*[st.floats(0.0, 1.0)] * 3).map(rotation_matrix)


@st.composite
def closed_meshes(draw, families=("sphere", "blob", "torus", "boxes")):
    """Small closed, outward meshes: perturbed spheres, stretched blobs, tori, unions of boxes."""
    family = draw(st.sampled_from(families))
    if family == "sphere":
        return perturbed_sphere(draw(st.integers(0, 2**16)), subdivisions=2, amplitude=draw(st.floats(0.0, 0.4)))
    if family == "blob":
        V, F = perturbed_sphere(draw(st.integers(0, 2**16)), subdivisions=2, amplitude=draw(st.floats(0.2, 0.6)))
        axes = draw(st.tuples(*[st.floats(0.3, 2.0)] * 3))
        return V * np.asarray(axes), F
    if family == "torus":
        return torus(1.0, draw(st.floats(0.2, 0.6)), draw(st.integers(8, 16)), draw(st.integers(5, 8)))
    size = st.tuples(*[st.floats(0.2, 1.2)] * 3)
    return union_of_boxes(draw(st.lists(st.tuples(_vec3, size), min_size=1, max_size=3)))


@st.composite
def transforms(draw):
    """``(R, s, t)``: a rotation, a scale between 1e-4 and 1e4, and a translation of a few model sizes."""
    R = draw(rotations)
    scale = 10.0 ** draw(st.floats(-4.0, 4.0))
    t = np.asarray(draw(st.tuples(*[st.floats(-5.0, 5.0)] * 3))) * scale
    return R, scale, t


weight_choices = st.one_of(
    st.sampled_from(["tight", "loose", (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0)]),
    st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4)
    .map(lambda w: tuple(float(x) for x in (np.asarray(w) + 1e-3) / np.sum(np.asarray(w) + 1e-3))),
)
targets = st.one_of(st.builds(dict, vertices=st.integers(30, 120)), st.builds(dict, faces=st.integers(56, 236)))


def apply(transform, V: np.ndarray) -> np.ndarray:
    """``V`` (n, 3) rotated, scaled and moved by ``transform = (R, s, t)``."""
    R, s, t = transform
    return (V @ R.T) * s + t


def check_result(result, V: np.ndarray, F: np.ndarray) -> None:
    """The report agrees with the result, and a cage called valid passes the independent audit."""
    assert result.valid == result.report.valid
    assert (result.report.status == "valid") == result.valid
    cage_V, cage_F = result.numpy()
    assert cage_V.dtype == np.float64 and cage_V.ndim == 2 and cage_V.shape[1] == 3
    assert cage_F.ndim == 2 and cage_F.shape[1] == 3
    assert result.report.final_cage == {"vertices": len(cage_V), "faces": len(cage_F)}
    if result.valid:
        audit = audit_cage(cage_V, cage_F, V, F)
        assert audit["valid"], audit


@PROPERTY_SETTINGS
@given(mesh=closed_meshes(), transform=transforms(), weights=weight_choices, target=targets)
def test_valid_cages_pass_the_independent_audit(mesh, transform, weights, target, device):
    V, F = mesh
    V = apply(transform, V)
    result = generate_cage(V, F, weights=weights, device=device, **target)
    event(f"valid: {result.valid}, made by: {result.report.strategy}")
    check_result(result, V, F)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mesh=closed_meshes(), transform=transforms(), target=st.integers(30, 120),
       ext=st.sampled_from([".obj", ".off", ".ply", ".stl"]))
def test_cli_leaves_a_valid_cage_or_no_file(mesh, transform, target, ext):
    V, F = mesh
    with tempfile.TemporaryDirectory() as folder:
        model = os.path.join(folder, "model.obj")
        cage = os.path.join(folder, "cage" + ext)
        report = os.path.join(folder, "report.json")
        save_mesh(model, apply(transform, V), F)
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = cli.main(["generate", model, "-o", cage, "--vertices", str(target), "--device", TEST_DEVICE, "-q",
                             "--report", report])
        assert "Traceback" not in err.getvalue()
        assert code in (cli.EXIT_VALID, cli.EXIT_INVALID), err.getvalue()
        written = json.loads(open(report).read())
        assert written["valid"] == (code == cli.EXIT_VALID)
        event(f"exit {code}")
        if code == cli.EXIT_VALID:
            assert sorted(os.listdir(folder)) == sorted(["model.obj", "cage" + ext, "report.json"])
            cage_V, cage_F = load_mesh(cage)
            assert len(cage_F) == written["final_cage"]["faces"]
            if ext in (".obj", ".off"):  # written exactly: the file is the verified cage
                audit = audit_cage(cage_V, cage_F, *load_mesh(model))
                assert audit["valid"], audit
        else:
            assert sorted(os.listdir(folder)) == ["model.obj", "report.json"]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mesh=closed_meshes(families=("sphere", "blob")), R=rotations, offset=_vec3, target=st.integers(30, 120))
def test_tiny_and_huge_models_get_valid_cages(mesh, R, offset, target, device):
    # Every tolerance is relative to the model's size (decimation runs on a unit-size copy), so a
    # model scaled by 1e-4 or 1e4 gets a valid cage of the same size as at scale 1.
    V, F = mesh
    counts = {}
    for scale in (1.0, 1e-4, 1e4):
        W = apply((R, scale, np.asarray(offset) * 10 * scale), V)
        result = generate_cage(W, F, vertices=target, device=device)
        assert result.valid, (scale, result.report.status)
        check_result(result, W, F)
        counts[scale] = (result.report.initial_cage["vertices"], result.report.strategy)
    assert counts[1e-4] == counts[1.0] == counts[1e4]


@pytest.mark.parametrize("scale_exponent", [-6, 10])
@pytest.mark.parametrize("mesh", [perturbed_sphere(2, subdivisions=2), torus(1.0, 0.35, 12, 6)], ids=["blob", "torus"])
def test_power_of_two_scaling_gives_the_scaled_cage(mesh, scale_exponent, device):
    # Scaling by a power of two is exact in floating point, and every tolerance is relative to the
    # model's size: the cage must be the unscaled one, scaled, bit for bit.
    V, F = mesh
    scale = 2.0 ** scale_exponent
    reference_V, reference_F = generate_cage(V, F, vertices=40, device=device).numpy()
    scaled = generate_cage(V * scale, F, vertices=40, device=device)
    assert scaled.valid
    scaled_V, scaled_F = scaled.numpy()
    np.testing.assert_array_equal(scaled_F, reference_F)
    np.testing.assert_array_equal(scaled_V, reference_V * scale)


@pytest.mark.parametrize("scale", [
    1.0,
    pytest.param(1e-2),
    pytest.param(1e4),
])
def test_rotated_torus_gets_a_valid_cage_at_every_scale(scale, device):
    V, F = torus(1.0, 0.35, 12, 6)
    W = (V @ TORUS_ROTATION.T) * scale
    result = generate_cage(W, F, vertices=30, device=device)
    assert result.valid, result.report.status
    check_result(result, W, F)


@pytest.mark.parametrize("case", ["paper", "envelope", "hull"])
def test_same_input_gives_byte_identical_cages(tmp_path, case, device):
    if case == "paper":
        V, F = perturbed_sphere(4, subdivisions=2, amplitude=0.4)
        options = {"vertices": 50, "weights": (0.1, 0.2, 0.3, 0.4)}
    else:  # the paper's method stalls here and a later start makes the cage
        V, F = torus(1.0, 0.35, 12, 6)
        V = V @ TORUS_ROTATION.T
        options = {"vertices": 30, "strategy": "auto" if case == "envelope" else "hull"}
    first = generate_cage(V, F, device=device, **options)
    second = generate_cage(V.copy(), F.copy(), device=device, **options)
    assert first.valid and second.valid
    assert first.report.strategy == second.report.strategy == case
    (V1, F1), (V2, F2) = first.numpy(), second.numpy()
    assert V1.dtype == V2.dtype and F1.dtype == F2.dtype
    assert V1.tobytes() == V2.tobytes()
    assert F1.tobytes() == F2.tobytes()
    save_mesh(tmp_path / "first.obj", V1, F1)
    save_mesh(tmp_path / "second.obj", V2, F2)
    assert (tmp_path / "first.obj").read_bytes() == (tmp_path / "second.obj").read_bytes()
