"""A model object bound to a cage object by warpcage's coordinates, moved by a handler.

:func:`bind_object` binds the model's vertices (its base mesh, in world space) to the cage's
vertices at rest with :func:`warpcage.bind`, and gives the model a shape key :data:`KEY` at value 1.
After every depsgraph update and frame change, :func:`update` reads the cage's evaluated vertices
(edited, keyed, hooked or posed), and where they moved, writes :func:`warpcage.deform`'s positions,
back in the model's space, into the shape key: the base mesh stays the rest pose, and no driver is
involved.

Binding goes :data:`CHUNK` vertices at a time, for the progress shown. The bindings live in memory;
the model keeps the cage's name and the coordinates in custom properties, and the cage its rest
vertices, so that a saved file is bound again on first use after it is opened.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np
from bpy.app.handlers import persistent

from .meshes import evaluated_vertices, mesh_vertices, to_local, to_world, world_matrix

KEY = "warpcage"  # the shape key that holds the deformed positions
CAGE_PROP = "warpcage_cage"  # on the model: the cage object's name
METHOD_PROP = "warpcage_coordinates"  # on the model: "mvc" or "green"
REST_PROP = "warpcage_rest"  # on the cage: its rest vertices in world space, flattened


@dataclass
class Bound:
    """One model bound to one cage, in parts of at most :data:`CHUNK` vertices (one
    :class:`warpcage.Binding` each), so that binding can report its progress."""

    parts: list  # warpcage.Binding, in the order of the model's vertices
    cage_F: np.ndarray  # (m, 3) the cage's triangles as bound
    last: np.ndarray | None = None  # the cage's world vertices at the last update

    @property
    def num_cage_vertices(self) -> int:
        return self.parts[0].num_cage_vertices

    @property
    def nbytes(self) -> int:
        """Memory held by the weights, in bytes."""
        return sum(part.nbytes for part in self.parts)

    def deform(self, cage_V: np.ndarray) -> np.ndarray:
        """The model's vertices (n, 3) moved by the cage's vertices ``cage_V`` (c, 3), world space."""
        import warpcage

        return np.concatenate([warpcage.deform(part, cage_V) for part in self.parts])


CHUNK = 16384  # model vertices bound per call of warpcage.bind: the steps of the progress shown
_BOUND: dict[str, Bound] = {}  # model object name -> its binding
_updating = False


def cage_triangles(cage) -> np.ndarray:
    """A cage object's faces (m, 3); each polygon must be a triangle."""
    mesh = cage.data
    counts = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", counts)
    if len(counts) == 0 or (counts != 3).any():
        raise ValueError(f"the cage {cage.name} must be made of triangles")
    loops = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", loops)
    return loops.reshape(-1, 3).astype(np.int64)


def bind_object(model, cage, method: str = "mvc", device: str | None = None, progress=None) -> Bound:
    """Bind ``model``'s vertices to ``cage`` by ``method`` (``"mvc"`` or ``"green"``) and add the
    shape key that carries the deformation.

    ``progress(done, total)``, if given, is called after each part of :data:`CHUNK` vertices.

    Returns
    -------
    Bound

    Raises
    ------
    warpcage.InputError
        An open cage, model vertices outside the cage, ...
    """
    rest_cage = to_world(mesh_vertices(cage.data), world_matrix(cage))
    bound = _bind(model, rest_cage, cage_triangles(cage), method, device, progress)
    cage[REST_PROP] = rest_cage.ravel().tolist()
    model[CAGE_PROP] = cage.name
    model[METHOD_PROP] = method
    if model.data.shape_keys is None:
        model.shape_key_add(name="Basis", from_mix=False)
    key = model.data.shape_keys.key_blocks.get(KEY) or model.shape_key_add(name=KEY, from_mix=False)
    key.value = 1.0
    return bound


def _bind(model, rest_cage: np.ndarray, cage_F: np.ndarray, method: str, device, progress=None) -> Bound:
    import warpcage

    keys = model.data.shape_keys
    basis = keys.reference_key.data if keys is not None else model.data.vertices
    co = np.empty(len(basis) * 3, dtype=np.float32)
    basis.foreach_get("co", co)
    rest_model = to_world(co.reshape(-1, 3).astype(np.float64), world_matrix(model))
    parts, outside = [], 0
    for start in range(0, len(rest_model), CHUNK):
        part = warpcage.bind(rest_model[start:start + CHUNK], rest_cage, cage_F, method=method, device=device,
                             outside="allow")
        parts.append(part)
        outside += len(part.outside)
        if progress is not None:
            progress(min(start + CHUNK, len(rest_model)), len(rest_model))
    if outside:
        raise warpcage.InputError(f"{outside} of {len(rest_model)} vertices of {model.name} lie outside the cage "
                                  "(generalized winding number below 1/2)")
    bound = _BOUND[model.name] = Bound(parts, cage_F, rest_cage)
    return bound


def unbind_object(model) -> None:
    """Forget ``model``'s binding and remove its custom properties (the shape key stays)."""
    _BOUND.pop(model.name, None)
    for prop in (CAGE_PROP, METHOD_PROP):
        if prop in model:
            del model[prop]


def _bound(model, cage) -> Bound | None:
    """The binding of ``model``, bound again from the saved rest cage after a file was opened."""
    bound = _BOUND.get(model.name)
    if bound is None and REST_PROP in cage:
        rest = np.asarray(cage[REST_PROP], dtype=np.float64).reshape(-1, 3)
        try:
            _bind(model, rest, cage_triangles(cage), model.get(METHOD_PROP, "mvc"), None)
        except Exception:  # a cage edited out of shape: leave the model as it is
            return None
        bound = _BOUND[model.name]
    return bound


def update(scene, depsgraph=None) -> int:
    """Move every bound model of ``scene`` whose cage moved; returns how many moved."""
    global _updating
    if _updating:
        return 0
    _updating = True
    moved = 0
    try:
        depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
        for model in scene.objects:
            cage = scene.objects.get(model.get(CAGE_PROP, "")) if CAGE_PROP in model else None
            bound = _bound(model, cage) if cage is not None else None
            if bound is None or model.data.shape_keys is None or KEY not in model.data.shape_keys.key_blocks:
                continue
            P = evaluated_vertices(cage, depsgraph)
            if bound.last is not None and P.shape == bound.last.shape and np.array_equal(P, bound.last):
                continue
            if P.shape != (bound.num_cage_vertices, 3):
                continue  # the cage's vertices were added or removed: no longer the bound cage
            world = bound.deform(P)
            local = to_local(world, world_matrix(model)).astype(np.float32)
            model.data.shape_keys.key_blocks[KEY].data.foreach_set("co", local.ravel())
            model.data.update()
            bound.last = P
            moved += 1
    finally:
        _updating = False
    return moved


@persistent
def _on_update(scene, depsgraph=None):
    update(scene, depsgraph)


@persistent
def _on_load(*_):
    _BOUND.clear()


_HANDLERS = ((bpy.app.handlers.depsgraph_update_post, _on_update), (bpy.app.handlers.frame_change_post, _on_update),
             (bpy.app.handlers.load_post, _on_load))


def register():
    for handlers, fn in _HANDLERS:
        if fn not in handlers:
            handlers.append(fn)


def unregister():
    for handlers, fn in _HANDLERS:
        if fn in handlers:
            handlers.remove(fn)
    _BOUND.clear()
