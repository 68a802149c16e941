"""Render the Blender add-on's result headless: Spot, its cage from Object > warpcage Cage, and the
model bent by moving the cage's top vertices (warpcage's mean value coordinates), side by side.

    python scripts/blender_screenshot.py [-o docs/images/blender_addon.png]

Needs bpy (``pip install bpy``, Python 3.11) and warpcage in the same environment. Renders with
Workbench where Blender can open a GPU context, else with Cycles on the CPU.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
import blender_env  # noqa: E402,F401  (Blender's user folders in a temporary place, bpy started first)
import bpy  # noqa: E402
import numpy as np  # noqa: E402


def _install_addon() -> None:
    import addon_utils

    spec = importlib.util.spec_from_file_location("build_blender_addon", ROOT / "scripts" / "build_blender_addon.py")
    build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build)
    zip_path = build.build(Path(blender_env.USER) / "warpcage_blender.zip")
    bpy.ops.preferences.addon_install(filepath=str(zip_path), overwrite=True)
    addon_utils.enable("warpcage_blender", default_set=True, handle_error=None)


def _spot(name: str, x: float):
    import warpcage
    from warpcage.data import bundled_model

    V, F = warpcage.load_mesh(bundled_model())
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(V.tolist(), [], F.tolist())
    mesh.polygons.foreach_set("use_smooth", [True] * len(F))
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = (x, 0, 0)
    obj.rotation_euler = (math.pi / 2, 0, math.radians(-30))
    return obj


def _cage_for(obj, bend: bool):
    for other in bpy.context.selected_objects:
        other.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.warpcage_cage(vertices=120, bind="WARPCAGE", coordinates="mvc", parent=True)
    cage = bpy.data.objects[f"{obj.name}.cage"]
    if bend:  # the cage's upper half (the head's side) pushed forward and up
        co = np.empty(len(cage.data.vertices) * 3, dtype=np.float32)
        cage.data.vertices.foreach_get("co", co)
        co = co.reshape(-1, 3)
        world = co @ np.array(cage.matrix_world)[:3, :3].T + np.array(cage.matrix_world)[:3, 3]
        top = world[:, 2] > np.percentile(world[:, 2], 60)
        co[top, 2] += 0.25
        co[top, 1] -= 0.25
        cage.data.vertices.foreach_set("co", co.ravel())
        cage.data.update()
        bpy.context.view_layer.update()
    return cage


def _wire_copy(cage):
    """A renderable copy of the cage: its edges as thin tubes (Cycles draws no wireframe display)."""
    copy = cage.copy()
    copy.data = cage.data.copy()
    bpy.context.scene.collection.objects.link(copy)
    copy.display_type = "TEXTURED"
    modifier = copy.modifiers.new("wire", "WIREFRAME")
    modifier.thickness = 0.008
    material = bpy.data.materials.new("cage")
    material.diffuse_color = (0.9, 0.35, 0.1, 1.0)
    material.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.9, 0.35, 0.1, 1.0)
    copy.data.materials.append(material)
    cage.hide_render = True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default=str(ROOT / "docs" / "images" / "blender_addon.png"))
    parser.add_argument("--samples", type=int, default=16)
    args = parser.parse_args()
    _install_addon()
    for block in list(bpy.data.objects):
        bpy.data.objects.remove(block)
    scene = bpy.context.scene
    rest, bent = _spot("rest", -0.9), _spot("bent", 0.9)
    for obj, bend in ((rest, False), (bent, True)):
        _wire_copy(_cage_for(obj, bend))
    camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    scene.collection.objects.link(camera)
    camera.location = (0, -7.5, 0.5)
    camera.rotation_euler = (math.radians(86), 0, 0)
    scene.camera = camera
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.rotation_euler = (math.radians(40), math.radians(20), math.radians(-30))
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("world")
    world.color = (1, 1, 1)
    scene.world = world
    scene.render.resolution_x, scene.render.resolution_y = 1000, 500
    scene.render.filepath = args.output
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = args.samples
    bpy.ops.render.render(write_still=True)
    print(args.output)


if __name__ == "__main__":
    main()
