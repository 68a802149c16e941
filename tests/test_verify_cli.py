"""Tests of ``warpcage verify`` (valid and broken cages, unreadable files), ``--version`` and the
fields that stamp a report."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from commands import run_command
import warpcage
from warpcage import cli
from warpcage.data import bundled_model
from warpcage.mesh import load_mesh, save_mesh
from warpcage.pipeline import generate_cage
from conftest import TEST_DEVICE


def run(capsys, *argv: str) -> tuple[int, str, str]:
    return run_command(capsys, *argv)


def verify_json(capsys, model, cage) -> tuple[int, dict]:
    code, out, err = run(capsys, "verify", str(model), str(cage), "--json", "--device", TEST_DEVICE)
    assert "Traceback" not in err
    return code, json.loads(out)


@pytest.fixture(scope="module")
def spot_cage(tmp_path_factory) -> tuple[str, str]:
    """The bundled model and a valid 100-vertex cage of it, as files."""
    folder = tmp_path_factory.mktemp("verify")
    V, F = load_mesh(bundled_model())
    result = generate_cage(V, F, vertices=100, device=TEST_DEVICE)
    assert result.valid
    save_mesh(folder / "cage.ply", *result.numpy())
    return bundled_model(), str(folder / "cage.ply")


def test_valid_cage_exits_0(capsys, spot_cage):
    model, cage = spot_cage
    code, out, _ = run(capsys, "verify", model, cage, "--device", TEST_DEVICE)
    assert code == cli.EXIT_VALID and out.startswith("valid cage\n")
    code, report = verify_json(capsys, model, cage)
    assert code == cli.EXIT_VALID and report["valid"] is True and report["problems"] == []
    assert report["counts"]["boundary_edges"] == 0 and report["counts"]["outward"] is True
    assert 0 < report["distances"]["model_to_cage_max"] < 0.2


def _hull(model, path, remesh: bool):
    """The model's convex hull, scaled up about its centroid, made (and remeshed) by pymeshlab."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(*load_mesh(model)))
    ms.generate_convex_hull()
    ms.compute_matrix_from_scaling_or_normalization(axisx=1.1, axisy=1.1, axisz=1.1, scalecenter="barycenter")
    if remesh:
        ms.meshing_isotropic_explicit_remeshing(iterations=6, targetlen=pymeshlab.PercentageValue(4.0))
    hull = ms.current_mesh()
    save_mesh(path, hull.vertex_matrix(), hull.face_matrix())


def test_cage_from_another_tool(capsys, spot_cage, tmp_path):
    model, _ = spot_cage
    _hull(model, tmp_path / "hull.obj", remesh=True)
    code, report = verify_json(capsys, model, tmp_path / "hull.obj")
    assert code == cli.EXIT_VALID, report["problems"]


def test_raw_convex_hull_fails_on_its_slivers(capsys, spot_cage, tmp_path):
    """qhull's triangles of Spot's hull include needles of a fraction of a degree: not a cage to
    deform with, and said so."""
    model, _ = spot_cage
    _hull(model, tmp_path / "hull.obj", remesh=False)
    code, report = verify_json(capsys, model, tmp_path / "hull.obj")
    assert code == cli.EXIT_INVALID
    assert report["counts"]["sliver_faces"] > 0 and report["counts"]["cage_model_intersections"] == 0


def test_cage_with_a_face_removed(capsys, spot_cage, tmp_path):
    model, cage = spot_cage
    V, F = load_mesh(cage)
    save_mesh(tmp_path / "open.ply", V, F[1:])
    code, report = verify_json(capsys, model, tmp_path / "open.ply")
    assert code == cli.EXIT_INVALID and report["valid"] is False
    assert report["counts"]["boundary_edges"] == 3
    assert "3 open edges" in report["problems"]
    code, out, _ = run(capsys, "verify", model, str(tmp_path / "open.ply"), "--device", TEST_DEVICE)
    assert code == cli.EXIT_INVALID and out.startswith("NOT A VALID CAGE: 3 open edges")


def test_cage_shrunk_into_the_model(capsys, spot_cage, tmp_path):
    model, cage = spot_cage
    V, F = load_mesh(cage)
    centre = V.mean(axis=0)
    save_mesh(tmp_path / "small.ply", centre + 0.6 * (V - centre), F)
    code, report = verify_json(capsys, model, tmp_path / "small.ply")
    assert code == cli.EXIT_INVALID
    assert report["counts"]["cage_model_intersections"] > 0 and report["counts"]["model_vertices_outside"] > 0


def test_unreadable_files_exit_2(capsys, spot_cage, tmp_path):
    model, cage = spot_cage
    (tmp_path / "junk.obj").write_text("this is not a mesh\n")
    for args in ((model, str(tmp_path / "missing.ply")), (str(tmp_path / "junk.obj"), cage), (model, str(tmp_path))):
        code, out, err = run(capsys, "verify", *args, "--device", TEST_DEVICE)
        assert code == cli.EXIT_USAGE and out == ""
        assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("warpcage: error: ")


# ---------------------------------------------------------------------------------------------
# --version and the report's stamp


def test_version(capsys):
    code, out, _ = run(capsys, "--version")
    assert code == 0 and out.strip() == f"warpcage {warpcage.__version__}"


def test_generate_report_records_the_input(capsys, tmp_path):
    model = bundled_model()
    code, _, err = run(capsys, "generate", model, "-o", str(tmp_path / "c.ply"), "--vertices", "60",
                       "--device", TEST_DEVICE, "-q", "--report", str(tmp_path / "r.json"))
    assert code == cli.EXIT_VALID, err
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["input"]["sha256"] == hashlib.sha256(open(model, "rb").read()).hexdigest()
    assert report["warpcage_version"] == warpcage.__version__ and isinstance(report["schema_version"], int)
    assert report["created"].endswith("+00:00")
    assert np.isclose(report["options"]["weights"], 0.25).all()
