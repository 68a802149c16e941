"""Blender meshes as numpy arrays and back: an object's evaluated triangles in world space, its
vertices in world space, and a new cage object made from ``(V, F)``."""

from __future__ import annotations

import bpy
import numpy as np


def world_matrix(obj) -> np.ndarray:
    """``obj.matrix_world`` as a (4, 4) float64 array (column vectors: ``p' = M @ p``)."""
    return np.array(obj.matrix_world, dtype=np.float64)


def to_world(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Points (n, 3) moved by a (4, 4) matrix."""
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def to_local(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Points (n, 3) moved by the inverse of a (4, 4) matrix."""
    return to_world(points, np.linalg.inv(matrix))


def mesh_vertices(mesh) -> np.ndarray:
    """A mesh's vertex positions (n, 3) float64, in its object's space."""
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def evaluated_triangles(obj, depsgraph) -> tuple[np.ndarray, np.ndarray]:
    """The object's evaluated mesh (modifiers and shape keys applied) in world space.

    Returns
    -------
    V : (n, 3) float64 array
    F : (m, 3) int64 array, Blender's own triangulation of the polygons (loop triangles)
    """
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        mesh.calc_loop_triangles()
        V = to_world(mesh_vertices(mesh), np.array(evaluated.matrix_world, dtype=np.float64))
        tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", tris)
    finally:
        evaluated.to_mesh_clear()
    return V, tris.reshape(-1, 3).astype(np.int64)


def evaluated_vertices(obj, depsgraph) -> np.ndarray:
    """The evaluated positions of an object's vertices in world space (n, 3) (a cage moved by
    edits, shape keys, hooks or armatures)."""
    evaluated = obj.evaluated_get(depsgraph)
    return to_world(mesh_vertices(evaluated.data), np.array(evaluated.matrix_world, dtype=np.float64))


def mirror_frame(plane: dict, V: np.ndarray) -> tuple[np.ndarray, str]:
    """The (4, 4) frame and mirror axis of a cage ``V`` symmetric about ``plane`` (``normal``,
    ``offset`` and ``axis`` as the report's ``symmetry["plane"]`` has them, in the space of ``V``):
    the origin the point of the plane nearest the centroid of ``V``; for an axis plane the axes of
    that space and that axis, else X along the normal and X."""
    n = np.asarray(plane["normal"], dtype=np.float64)
    centre = V.mean(axis=0)
    frame = np.eye(4)
    frame[:3, 3] = centre - (centre @ n - plane["offset"]) * n
    if plane["axis"] is not None:
        frame[:3, 3]["xyz".index(plane["axis"])] = plane["offset"]
        return frame, plane["axis"]
    y = np.cross(n, np.eye(3)[int(np.argmin(np.abs(n)))])
    y /= np.linalg.norm(y)
    frame[:3, :3] = np.stack([n, y, np.cross(n, y)], axis=1)
    return frame, "x"


def new_cage_object(context, name: str, V: np.ndarray, F: np.ndarray, model, parent: bool, mirror=None):
    """A new mesh object ``name`` with vertices ``V`` (world space) and triangles ``F``, shown as a
    wireframe in front of the model, in the model's first collection; parented to ``model`` (keeping
    its place in the world) when ``parent``. ``mirror``, a symmetric cage's ``(frame, axis)`` (a
    (4, 4) world matrix whose ``axis`` is normal to the plane), makes ``frame`` the object's world
    matrix and turns mirror editing on along ``axis`` (``mesh.use_mirror_x`` for "x")."""
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(V))
    local = V if mirror is None else to_local(V, mirror[0])
    mesh.vertices.foreach_set("co", np.ascontiguousarray(local, dtype=np.float32).ravel())
    mesh.loops.add(3 * len(F))
    mesh.loops.foreach_set("vertex_index", np.ascontiguousarray(F, dtype=np.int32).ravel())
    mesh.polygons.add(len(F))
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * len(F), 3, dtype=np.int32))
    mesh.update(calc_edges=True)
    cage = bpy.data.objects.new(name, mesh)
    collection = model.users_collection[0] if model.users_collection else context.scene.collection
    collection.objects.link(cage)
    cage.display_type = "WIRE"
    cage.show_in_front = True
    if parent:
        cage.parent = model
        cage.matrix_parent_inverse = model.matrix_world.inverted()
    if mirror is not None:
        from mathutils import Matrix

        frame, axis = mirror
        cage.matrix_world = Matrix(frame.tolist())
        setattr(mesh, f"use_mirror_{axis}", True)
    return cage
