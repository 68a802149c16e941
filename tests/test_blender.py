"""The Blender add-on (blender/warpcage_blender), in real Blender: the ``bpy`` module from PyPI,
headless. The add-on is built into its zip and installed and enabled as Blender does it. Skipped
where ``bpy`` is not importable (it needs Python 3.11 and its own numpy: .ci/run gives it its own
virtual environment and runs ``pytest -k blender`` there)."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")
import blender_env  # noqa: E402,F401  (Blender's user folders in a temporary place; see tests/conftest.py)
import bpy  # noqa: E402

import warpcage  # noqa: E402
from warpcage.audit import audit_cage  # noqa: E402
from warpcage.data import bundled_model  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PLACE = ((0.5, -1.0, 2.0), (0.3, 0.2, 1.1))  # the model's location and rotation (radians): not the identity


def _load_script(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def addon(tmp_path_factory):
    """The add-on, built into its zip, installed and enabled; disabled at the end."""
    import addon_utils

    zip_path = _load_script("build_blender_addon").build(tmp_path_factory.mktemp("addon") / "warpcage_blender.zip")
    assert bpy.ops.preferences.addon_install(filepath=str(zip_path), overwrite=True) == {"FINISHED"}
    module = addon_utils.enable("warpcage_blender", default_set=True, handle_error=None)
    assert module is not None and hasattr(bpy.types, "OBJECT_OT_warpcage_cage")
    yield module
    addon_utils.disable("warpcage_blender", default_set=True)


@pytest.fixture
def spot(addon):
    """A scene holding only Spot, placed off the origin, selected and active; its world vertices and faces."""
    for collection in (bpy.data.objects, bpy.data.meshes, bpy.data.curves):  # an empty scene, the add-on kept
        for block in list(collection):
            collection.remove(block)
    bpy.context.scene.frame_set(1)
    V, F = warpcage.load_mesh(bundled_model())
    mesh = bpy.data.meshes.new("spot")
    mesh.from_pydata(V.tolist(), [], F.tolist())
    mesh.update()
    obj = bpy.data.objects.new("spot", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.location, obj.rotation_euler = PLACE
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    bpy.context.view_layer.update()
    return obj, _world(obj, V), F


def _world(obj, points):
    M = np.array(obj.matrix_world, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ M[:3, :3].T + M[:3, 3]


def _vertices(mesh):
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def _evaluated_world(obj):
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    return _world(evaluated, _vertices(evaluated.data))


def _cage_arrays(cage):
    loops = np.empty(len(cage.data.loops), dtype=np.int32)
    cage.data.loops.foreach_get("vertex_index", loops)
    return _world(cage, _vertices(cage.data)), loops.reshape(-1, 3).astype(np.int64)


def _diagonal(V):
    return float(np.linalg.norm(V.max(0) - V.min(0)))


def test_blender_cage_is_closed_and_encloses_the_model(spot):
    obj, V, F = spot
    assert bpy.ops.object.warpcage_cage(vertices=100, bind="NONE", parent=True) == {"FINISHED"}
    cage = bpy.data.objects["spot.cage"]
    assert cage.display_type == "WIRE" and cage.parent == obj
    assert all(len(p.vertices) == 3 for p in cage.data.polygons)
    cage_V, cage_F = _cage_arrays(cage)
    audit = audit_cage(cage_V, cage_F, V, F)  # trimesh, pymeshlab and numpy, in world space
    assert audit["watertight"] and audit["winding_consistent"] and audit["outward"]
    assert audit["valid"], audit
    assert obj.modifiers.keys() == [] and obj.data.shape_keys is None  # bind="NONE" binds nothing


@pytest.mark.parametrize("method", ["mvc", "green"])
def test_blender_warpcage_binding_moves_the_model_as_warpcage_does(spot, method):
    obj, V, F = spot
    assert bpy.ops.object.warpcage_cage(vertices=100, bind="WARPCAGE", coordinates=method, parent=False) == {"FINISHED"}
    cage = bpy.data.objects["spot.cage"]
    assert cage.parent is None
    rest_V, cage_F = _cage_arrays(cage)
    assert np.abs(_evaluated_world(obj) - V).max() < 1e-5 * _diagonal(V)  # at rest the model is where it was

    k = int(np.argmax(rest_V[:, 2]))
    cage.data.vertices[k].co.z += 0.15
    cage.data.update()
    bpy.context.view_layer.update()
    moved_V = rest_V.copy()
    moved_V[k] = _world(cage, _vertices(cage.data)[k:k + 1])[0]
    expected = warpcage.deform(warpcage.bind(V, rest_V, cage_F, method=method), moved_V)
    evaluated = _evaluated_world(obj)
    assert np.abs(evaluated - V).max() > 1e-3 * _diagonal(V)  # it moved ...
    assert np.abs(evaluated - expected).max() < 1e-4 * _diagonal(V)  # ... as warpcage's deformation says

    bpy.context.scene.frame_set(5)  # a frame change keeps it there
    assert np.abs(_evaluated_world(obj) - expected).max() < 1e-4 * _diagonal(V)


def test_blender_mesh_deform_binds_and_follows_the_cage(spot):
    obj, V, _ = spot
    assert bpy.ops.object.warpcage_cage(vertices=100, bind="MESH_DEFORM", precision=4) == {"FINISHED"}
    cage = bpy.data.objects["spot.cage"]
    modifier = obj.modifiers["warpcage Mesh Deform"]
    assert modifier.type == "MESH_DEFORM" and modifier.object == cage and modifier.is_bound
    assert np.abs(_evaluated_world(obj) - V).max() < 1e-3 * _diagonal(V)

    rest_V, _ = _cage_arrays(cage)
    local = _vertices(cage.data)
    cage.data.vertices.foreach_set("co", (local + [0.1, 0, 0]).astype(np.float32).ravel())
    cage.data.update()
    bpy.context.view_layer.update()  # every cage vertex moved alike: harmonic coordinates follow a translation
    shift = _evaluated_world(obj) - V
    assert np.abs(shift - shift.mean(0)).max() < 0.01 * 0.1 and np.linalg.norm(shift.mean(0)) > 0.09

    cage.data.vertices.foreach_set("co", local.astype(np.float32).ravel())
    k = int(np.argmax(rest_V[:, 2]))
    cage.data.vertices[k].co.z += 0.15
    cage.data.update()
    bpy.context.view_layer.update()
    moved = np.linalg.norm(_evaluated_world(obj) - V, axis=1)
    step = np.linalg.norm(_world(cage, _vertices(cage.data)[k:k + 1])[0] - rest_V[k])
    assert 1e-3 * step < moved.max() <= step * 1.01  # moved, and no farther than the cage vertex
    nearest = np.argsort(np.linalg.norm(V - rest_V[k], axis=1))[:10]
    assert moved[nearest].mean() > moved.mean()  # most near the cage vertex that moved


def _try_operator(**kwargs) -> str:
    with pytest.raises(RuntimeError) as info:
        bpy.ops.object.warpcage_cage(**kwargs)
    return str(info.value)


def test_blender_bad_selections_are_one_line_errors_and_add_nothing(spot):
    obj, *_ = spot
    curve = bpy.data.objects.new("path", bpy.data.curves.new("path", "CURVE"))
    bpy.context.scene.collection.objects.link(curve)
    curve.select_set(True)
    before = set(bpy.data.objects.keys())
    message = _try_operator(vertices=100)
    assert "path is a curve object, not a mesh" in message and message.strip().count("\n") == 0
    assert set(bpy.data.objects.keys()) == before

    curve.select_set(False)
    empty = bpy.data.objects.new("nothing", bpy.data.meshes.new("nothing"))
    bpy.context.scene.collection.objects.link(empty)
    empty.select_set(True)
    message = _try_operator(vertices=100)
    assert "nothing has an empty mesh" in message
    assert set(bpy.data.objects.keys()) == before | {"nothing"}

    empty.select_set(False)
    obj.select_set(True)
    message = _try_operator(vertices=100, weights="heavy")
    assert "spot: weights" in message and set(bpy.data.objects.keys()) == before | {"nothing"}


def test_blender_operator_defaults_come_from_warpcage_options(addon):
    from warpcage.options import BY_NAME, DEFAULT_VERTICES

    properties = bpy.ops.object.warpcage_cage.get_rna_type().properties
    assert properties["vertices"].default == DEFAULT_VERTICES
    assert properties["weights"].default == BY_NAME["weights"].default
    assert [item.identifier for item in properties["strategy"].enum_items] == list(BY_NAME["strategy"].choices)
    assert properties["strategy"].default == BY_NAME["strategy"].default
    assert [item.identifier for item in properties["symmetry"].enum_items] == list(BY_NAME["symmetry"].choices)
    assert properties["symmetry"].default == BY_NAME["symmetry"].default


def _mirror_error(P: np.ndarray, axis: int) -> float:
    """The largest distance from a point of ``P`` mirrored across the plane ``axis = 0`` to the
    nearest point of ``P``, a fraction of their diagonal."""
    mirrored = P.copy()
    mirrored[:, axis] *= -1.0
    gaps = np.linalg.norm(mirrored[:, None, :] - P[None, :, :], axis=2).min(axis=1)
    return float(gaps.max() / _diagonal(P))


def test_blender_symmetric_cage_is_marked_for_x_mirror_editing(spot):
    """Spot is symmetric about its local x = 0 (placed rotated, off the origin): its cage is symmetric
    in the cage object's own space, mirror editing along X is on, and the cage encloses the model."""
    obj, V, F = spot
    assert bpy.ops.object.warpcage_cage(vertices=100, bind="NONE", symmetry="x") == {"FINISHED"}
    cage = bpy.data.objects["spot.cage"]
    assert cage.data.use_mirror_x and not cage.data.use_mirror_y and not cage.data.use_mirror_z
    local = _vertices(cage.data)
    assert _mirror_error(local, 0) < 1e-5  # float32 positions: a mirrored vertex within rounding of a vertex
    assert abs(local[:, 0].max() + local[:, 0].min()) < 1e-5 * _diagonal(local)  # the plane at the origin
    assert audit_cage(*_cage_arrays(cage), V, F)["valid"]


def test_blender_ordinary_cage_is_not_marked(spot):
    obj, V, F = spot
    assert bpy.ops.object.warpcage_cage(vertices=100, bind="NONE") == {"FINISHED"}
    assert not bpy.data.objects["spot.cage"].data.use_mirror_x


def test_blender_documented_example_runs(spot):
    import re

    page = (REPO / "docs" / "blender.md").read_text()
    block = re.search(r"<!-- blender example -->\s*```python\n(.*?)```", page, re.S)
    assert block, "the Blender page's example is missing"
    scope = {}
    exec(compile(block.group(1), "docs/blender.md", "exec"), scope)
    cage = scope["cage"]
    assert cage.parent == spot[0] and len(cage.data.vertices) > 100
    assert spot[0].data.shape_keys.key_blocks.keys() == ["Basis", "warpcage"]


def test_blender_saved_file_binds_again_when_opened(spot, tmp_path):
    obj, V, F = spot
    assert bpy.ops.object.warpcage_cage(vertices=100, bind="WARPCAGE", parent=False) == {"FINISHED"}
    rest_V, cage_F = _cage_arrays(bpy.data.objects["spot.cage"])
    path = str(tmp_path / "bound.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)  # the binding in memory is gone; the file keeps what rebinds it
    obj, cage = bpy.data.objects["spot"], bpy.data.objects["spot.cage"]
    k = int(np.argmin(rest_V[:, 0]))
    cage.data.vertices[k].co.x -= 0.1
    cage.data.update()
    bpy.context.view_layer.update()
    moved_V = rest_V.copy()
    moved_V[k, 0] -= 0.1  # the cage is not parented: its object space is the world
    expected = warpcage.deform(warpcage.bind(V, rest_V, cage_F), moved_V)
    assert np.abs(_evaluated_world(obj) - expected).max() < 1e-4 * _diagonal(V)
    assert np.abs(_evaluated_world(obj) - V).max() > 1e-3 * _diagonal(V)


def test_blender_zip_installs_as_an_extension_too(tmp_path):
    """The same zip, installed as Blender 4.2+ installs extensions (blender_manifest.toml), in a fresh Blender."""
    import subprocess
    import sys

    zip_path = _load_script("build_blender_addon").build(tmp_path / "warpcage_blender.zip")
    script = (
        "import bpy\n"
        f"r = bpy.ops.extensions.package_install_files(filepath={str(zip_path)!r}, repo='user_default', "
        "enable_on_install=True)\n"
        "print(r, 'bl_ext.user_default.warpcage_blender' in bpy.context.preferences.addons.keys(), "
        "hasattr(bpy.ops.object, 'warpcage_cage') and bpy.ops.object.warpcage_cage.poll())\n"
    )
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(tmp_path / "resources"),
           "BLENDER_USER_SCRIPTS": str(tmp_path / "scripts")}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=tmp_path,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "{'FINISHED'} True True", done.stdout


def test_blender_binding_goes_in_parts_with_progress(spot, monkeypatch):
    """A model bound in parts (a small CHUNK here) moves exactly as when bound at once; progress is told."""
    from warpcage_blender import binding

    obj, V, F = spot
    assert bpy.ops.object.warpcage_cage(vertices=100, bind="NONE", parent=False) == {"FINISHED"}
    cage = bpy.data.objects["spot.cage"]
    monkeypatch.setattr(binding, "CHUNK", 1000)
    steps = []
    bound = binding.bind_object(obj, cage, "mvc", progress=lambda done, total: steps.append((done, total)))
    assert len(bound.parts) == 3 and steps == [(1000, len(V)), (2000, len(V)), (len(V), len(V))]
    rest_V, cage_F = _cage_arrays(cage)
    moved_V = rest_V * [1.0, 1.2, 0.9]
    expected = warpcage.deform(warpcage.bind(V, rest_V, cage_F), moved_V)
    assert np.abs(bound.deform(moved_V) - expected).max() < 1e-12 * _diagonal(V)
