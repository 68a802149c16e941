"""USD in and out (warpcage/usd.py, the hooks in mesh.py) and USD animations from ``warpcage deform``
(warpcage/animate.py). Skipped where usd-core (``pxr``) is not installed."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

pxr = pytest.importorskip("pxr", reason="usd-core is not installed (pip install usd-core)")
from pxr import Gf, Usd, UsdGeom, Vt  # noqa: E402

import warpcage  # noqa: E402
from warpcage import usd  # noqa: E402
from warpcage.data import bundled_model  # noqa: E402
from commands import run_command  # noqa: E402
from conftest import TEST_DEVICE  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _cube(size=1.0):
    box = trimesh.creation.box(extents=(size, size, size))
    return np.asarray(box.vertices, dtype=np.float64), np.asarray(box.faces, dtype=np.int64)


def _define(stage, path, points, counts, indices, left=False):
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(points, dtype=np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray(list(counts)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(list(indices)))
    if left:
        mesh.CreateOrientationAttr(UsdGeom.Tokens.leftHanded)
    return mesh


# a cube as six quads, outward for right-handed (counter-clockwise seen from outside)
CUBE_POINTS = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
CUBE_QUADS = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]


def _quad_cube(stage, path, left=False):
    quads = [q[::-1] for q in CUBE_QUADS] if left else CUBE_QUADS
    return _define(stage, path, CUBE_POINTS, [4] * 6, [i for q in quads for i in q], left=left)


@pytest.mark.parametrize("ext", usd.WRITE_FORMATS)
def test_a_written_mesh_reads_back(tmp_path, ext):
    V, F = _cube(2.0)
    path = tmp_path / f"cage{ext}"
    warpcage.save_mesh(path, V, F)
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(usd.MESH_PATH))
    assert list(mesh.GetFaceVertexCountsAttr().Get()) == [3] * len(F)
    assert np.array_equal(np.array(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3), F)
    extent = np.array(mesh.GetExtentAttr().Get())
    assert np.allclose(extent, [V.min(0), V.max(0)])
    assert not stage.HasAuthoredMetadata("upAxis")  # nothing known of the arrays' units
    V2, F2 = warpcage.load_mesh(path)
    assert np.array_equal(F2, F) and np.abs(V2 - V).max() < 1e-6
    if ext == ".usda":
        assert path.read_bytes().startswith(b"#usda")
    else:
        assert path.read_bytes().startswith(b"PXR-USDC")


def test_polygons_are_triangulated_and_transforms_applied(tmp_path):
    stage = Usd.Stage.CreateNew(str(tmp_path / "scene.usda"))
    xform = UsdGeom.Xform.Define(stage, "/world")
    xform.AddTranslateOp().Set(Gf.Vec3d(10, 0, 0))
    xform.AddScaleOp().Set(Gf.Vec3f(2, 2, 2))
    _quad_cube(stage, "/world/a")
    mirrored = UsdGeom.Xform.Define(stage, "/mirrored")
    mirrored.AddScaleOp().Set(Gf.Vec3f(-1, 1, 1))
    _quad_cube(stage, "/mirrored/b")
    left = _quad_cube(stage, "/c", left=True)
    UsdGeom.Xformable(left).AddRotateZOp().Set(90.0)
    stage.GetRootLayer().Save()

    V, F = warpcage.load_mesh(tmp_path / "scene.usda")
    assert len(V) == 24 and len(F) == 36  # three cubes of six quads, two triangles each
    cube = np.array(CUBE_POINTS, dtype=np.float64)
    rz = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], dtype=np.float64)  # 90 degrees about z, column vectors
    expected = np.concatenate([cube * 2 + [10, 0, 0], cube * [-1, 1, 1], cube @ rz.T])
    assert np.abs(V - expected).max() < 1e-6
    for k in range(3):  # each cube closed and outward, the mirrored and the left-handed ones included
        part = trimesh.Trimesh(V, F[12 * k:12 * (k + 1)], process=False)
        part.remove_unreferenced_vertices()
        assert part.is_watertight and part.is_winding_consistent
        assert part.volume == pytest.approx((8.0, 1.0, 1.0)[k])


def test_fans_of_polygons():
    F = usd.fan_triangles(np.array([3, 5, 2, 4]), np.arange(14))
    assert F.tolist() == [[0, 1, 2], [3, 4, 5], [3, 5, 6], [3, 6, 7], [10, 11, 12], [10, 12, 13]]


def _z_up_model(path):
    V, F = warpcage.load_mesh(bundled_model())
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    _define(stage, "/spot", V, [3] * len(F), F.reshape(-1).tolist())
    stage.GetRootLayer().Save()
    return V, F


def test_generate_reads_usd_and_writes_its_units(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    V, _ = _z_up_model(tmp_path / "spot.usda")
    code, _, err = run_command(capsys, "generate", "spot.usda", "-o", "cage.usdc", "--vertices", "100", "-q")
    assert code == 0, err
    stage = Usd.Stage.Open("cage.usdc")
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    cage_V, cage_F = warpcage.load_mesh("cage.usdc")
    audit = warpcage.audit.audit_cage(cage_V, cage_F, V, warpcage.load_mesh(bundled_model())[1])
    assert audit["valid"], audit


def test_a_stage_without_a_mesh_is_refused_and_nothing_written(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    stage = Usd.Stage.CreateNew("empty.usda")
    UsdGeom.Xform.Define(stage, "/world")
    UsdGeom.Sphere.Define(stage, "/world/ball")  # a gprim, but not a mesh
    stage.GetRootLayer().Save()
    code, out, err = run_command(capsys, "generate", "empty.usda", "-o", "cage.usda", "-q")
    assert code == 2 and out == ""
    assert err.strip().count("\n") == 0 and "holds no UsdGeom.Mesh" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.usda"]


def test_an_unreadable_usd_file_is_one_line(tmp_path):
    path = tmp_path / "bad.usda"
    path.write_text("#usda 1.0\ndef Mesh \"m\" {\n  point3f[] points = [(0, 0\n")
    with pytest.raises(warpcage.InputError, match="not a readable USD file") as info:
        warpcage.load_mesh(path)
    assert "\n" not in str(info.value)


def test_without_usd_core_the_error_says_how_to_install_it(tmp_path, monkeypatch):
    V, F = _cube()
    warpcage.save_mesh(tmp_path / "cube.usda", V, F)
    monkeypatch.setitem(sys.modules, "pxr", None)  # import pxr now raises ImportError
    with pytest.raises(warpcage.InputError, match=re.escape(usd.INSTALL_HINT)):
        warpcage.load_mesh(tmp_path / "cube.usda")
    with pytest.raises(warpcage.InputError, match=re.escape(usd.INSTALL_HINT)):
        warpcage.save_mesh(tmp_path / "out.usdc", V, F)
    assert not (tmp_path / "out.usdc").exists()
    assert not usd.available()


@pytest.fixture(scope="module")
def spot_cage(tmp_path_factory):
    """Spot, a valid cage of about 100 vertices, and two poses of the cage, as files."""
    folder = tmp_path_factory.mktemp("anim")
    V, F = warpcage.load_mesh(bundled_model())
    result = warpcage.generate_cage(V, F, vertices=100, device=TEST_DEVICE)
    assert result.valid
    cage_V, cage_F = result.numpy()
    warpcage.save_mesh(folder / "cage.ply", cage_V, cage_F)
    poses = [cage_V + [0.1, 0, 0], cage_V * [1, 1.3, 1]]
    for k, P in enumerate(poses):
        warpcage.save_mesh(folder / f"pose{k}.ply", P, cage_F)
    return folder, V, F, cage_V, cage_F, poses


def _frames(path, prim="/spot"):
    stage = Usd.Stage.Open(str(path))
    assert [p.GetPath().pathString for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)] == [prim]
    points = UsdGeom.Mesh(stage.GetPrimAtPath(prim)).GetPointsAttr()
    times = points.GetTimeSamples()
    return stage, times, [np.array(points.Get(t), dtype=np.float64) for t in times]


def test_deform_through_poses_writes_a_time_sampled_animation(spot_cage, capsys, monkeypatch):
    folder, V, F, cage_V, cage_F, poses = spot_cage
    monkeypatch.chdir(folder)
    code, out, err = run_command(capsys, "deform", bundled_model(), "cage.ply", "pose0.ply", "pose1.ply",
                                 "-o", "anim.usda", "--fps", "12", "--device", TEST_DEVICE)
    assert code == 0, err
    assert "through 2 cage poses" in out
    stage, times, frames = _frames("anim.usda")
    assert times == [1.0, 2.0] and stage.GetTimeCodesPerSecond() == 12
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1.0, 2.0)
    binding = warpcage.bind(V, cage_V, cage_F, device=TEST_DEVICE)
    diagonal = np.linalg.norm(V.max(0) - V.min(0))
    for P, frame in zip(poses, frames):
        assert np.abs(frame - warpcage.deform(binding, P)).max() < 1e-6 * diagonal
    assert np.abs(frames[0] - (V + [0.1, 0, 0])).max() < 1e-5 * diagonal  # MVC reproduce a translation

    # the animation is a cage pose sequence of its own: time samples read back at their time codes
    warpcage.save_mesh("cage.usda", cage_V, cage_F)
    stage = Usd.Stage.CreateNew(str(folder / "poses.usda"))
    mesh = _define(stage, "/cage", cage_V, [3] * len(cage_F), cage_F.reshape(-1).tolist())
    for t, P in zip((10.0, 20.0), poses):
        mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(P.astype(np.float32)), t)
    stage.GetRootLayer().Save()
    code, _, err = run_command(capsys, "deform", bundled_model(), "cage.usda", "poses.usda", "-o", "anim2.usdc")
    assert code == 0, err
    _, times, again = _frames("anim2.usdc")
    assert times == [10.0, 20.0]
    assert all(np.abs(a - b).max() < 1e-5 * diagonal for a, b in zip(again, frames))


def test_a_moved_usd_model_keeps_its_prim_name(spot_cage, capsys, monkeypatch):
    """The deformed model is named as the input's mesh prim (a file's stem where the input is no USD)."""
    folder, V, F, cage_V, cage_F, poses = spot_cage
    monkeypatch.chdir(folder)
    stage = Usd.Stage.CreateNew(str(folder / "model.usda"))
    UsdGeom.Xform.Define(stage, "/World")
    _define(stage, "/World/Cow", V, [3] * len(F), F.reshape(-1).tolist())
    stage.GetRootLayer().Save()
    code, out, err = run_command(capsys, "deform", "model.usda", "cage.ply", "pose0.ply", "-o", "moved.usda")
    assert code == 0, err
    assert "through 1 cage pose " in out
    _, times, frames = _frames("moved.usda", prim="/Cow")
    assert times == [1.0] and np.abs(frames[0] - (V + [0.1, 0, 0])).max() < 1e-5 * np.linalg.norm(np.ptp(V, axis=0))
    assert usd.mesh_name(folder / "my model.ply") == "my_model"


def test_deform_makes_its_missing_output_folders(spot_cage, capsys, monkeypatch):
    """Not USD itself: ``warpcage deform -o DIR/moved.ply --binding DIR2/b.npz`` makes both folders."""
    folder, V, *_ = spot_cage
    monkeypatch.chdir(folder)
    code, out, err = run_command(capsys, "deform", bundled_model(), "cage.ply", "pose0.ply", "-o", "new/moved.ply",
                                 "--binding", "bindings/spot.npz")
    assert code == 0, err
    assert (folder / "new" / "moved.ply").exists() and (folder / "bindings" / "spot.npz").exists()
    code, _, err = run_command(capsys, "deform", bundled_model(), "cage.ply", bundled_model(), "-o", "none/moved.ply")
    assert code == 2 and not (folder / "none").exists(), err


def test_several_poses_need_a_usd_output_and_matching_cages(spot_cage, capsys, monkeypatch):
    folder, *_ = spot_cage
    monkeypatch.chdir(folder)
    code, _, err = run_command(capsys, "deform", bundled_model(), "cage.ply", "pose0.ply", "pose1.ply", "-o", "a.ply")
    assert code == 2 and "an animation is written as USD" in err
    code, _, err = run_command(capsys, "deform", bundled_model(), "cage.ply", "pose0.ply", bundled_model(),
                               "-o", "a.usda")
    assert code == 2 and "pose 2 has 2930 vertices" in err
    assert not (folder / "a.ply").exists() and not (folder / "a.usda").exists()


def test_the_documented_usd_example_runs(tmp_path, monkeypatch):
    text = (REPO / "docs" / "usd.md").read_text()
    block = re.search(r"<!-- usd example -->\s*```python\n(.*?)```", text, re.S)
    assert block, "the USD page's example is missing"
    monkeypatch.chdir(tmp_path)
    exec(compile(block.group(1), "docs/usd.md", "exec"), {})
    assert (tmp_path / "cage.usda").exists()


def test_usd_imports_no_other_module_and_pxr_only_when_used():
    import ast

    tree = ast.parse((REPO / "warpcage" / "usd.py").read_text())
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    names = {a.name for n in top for a in n.names} | {n.module for n in top if isinstance(n, ast.ImportFrom)}
    assert not any(name and (name.startswith("pxr") or name.startswith("warpcage")) for name in names), names
    inner = [n for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and (n.level or n.module == "warpcage")]
    assert inner == []
