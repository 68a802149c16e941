"""The operator ``object.warpcage_cage``: a verified cage around each selected mesh object.

For every selected object: its evaluated mesh in world space goes to :func:`warpcage.generate_cage`
(cage size, face-point weights, start strategy and symmetry with warpcage's own defaults and
choices, :data:`warpcage.options.OPTIONS`); the cage becomes a new wireframe object, parented to
the model or not; a symmetric cage is made in the object's own space (its plane through the
object's local axes) and marked for mirror editing (its origin on the plane; ``use_mirror_x``,
``_y`` or ``_z`` for an axis plane, else its local X axis along the plane's normal and
``use_mirror_x``); then, as asked, the model is bound to it by a Mesh Deform modifier (Blender's
binding) or by warpcage's coordinates (:mod:`.binding`). Every selected object is checked and every cage made
before anything is added to the scene: a bad object or a failed cage is one ``ERROR`` report and
the scene is left as it was.
"""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from . import binding
from .meshes import evaluated_triangles, mirror_frame, new_cage_object, to_local, to_world, world_matrix

BIND_MODES = (
    ("NONE", "None", "Only add the cage"),
    ("MESH_DEFORM", "Mesh Deform", "Add a Mesh Deform modifier bound to the cage (Blender's harmonic coordinates)"),
    ("WARPCAGE", "warpcage", "Bind by warpcage's mean value or Green coordinates; a handler moves the model"),
)
COORDINATES = (
    ("mvc", "Mean value", "Mean value coordinates: affine maps of the cage are reproduced"),
    ("green", "Green", "Green coordinates: conformal, details keep their shape"),
)


def _options():
    """warpcage's option table, or None when warpcage is not installed in Blender's Python."""
    try:
        from warpcage.options import BY_NAME, DEFAULT_VERTICES, MIN_CAGE_SIZE
    except ImportError:
        return None
    return BY_NAME, DEFAULT_VERTICES, MIN_CAGE_SIZE


def _defaults() -> dict:
    """The operator's defaults and choices, from warpcage's option table."""
    options = _options()
    if options is None:  # execute() then says that warpcage is missing; these values are never used
        return {"vertices": 4, "at_least": 4, "weights": "", "strategies": ("auto",), "strategy": "auto",
                "symmetries": ("none",), "symmetry": "none"}
    by_name, vertices, at_least = options
    return {"vertices": vertices, "at_least": at_least, "weights": by_name["weights"].default,
            "strategies": tuple(by_name["strategy"].choices), "strategy": by_name["strategy"].default,
            "symmetries": tuple(by_name["symmetry"].choices), "symmetry": by_name["symmetry"].default}


_DEFAULTS = _defaults()
# held: Blender keeps no reference to an EnumProperty's items
_STRATEGIES = [(name, name, f"start of the cage: {name}") for name in _DEFAULTS["strategies"]]
_SYMMETRY_HELP = {"none": "an ordinary cage", "auto": "symmetric about the plane of best symmetry, where the model is"}
_SYMMETRIES = [(name, name, _SYMMETRY_HELP.get(name, f"symmetric about the object's local {name.upper()} plane"))
               for name in _DEFAULTS["symmetries"]]


class WARPCAGE_OT_cage(bpy.types.Operator):
    """Build a verified cage around each selected mesh object, and bind the object to it"""

    bl_idname = "object.warpcage_cage"
    bl_label = "warpcage Cage"
    bl_options = {"REGISTER", "UNDO"}

    vertices: IntProperty(name="Cage vertices", description="Target vertex count of the initial cage",
                          default=_DEFAULTS["vertices"], min=_DEFAULTS["at_least"])
    weights: StringProperty(name="Weights", default=_DEFAULTS["weights"],
                            description="Face-point weights: 'tight', 'loose' or four numbers a,b,c,d summing to 1")
    strategy: EnumProperty(name="Strategy", items=_STRATEGIES, default=_DEFAULTS["strategy"],
                           description="Start of the cage (auto tries paper, then envelope, then hull)")
    symmetry: EnumProperty(name="Symmetry", items=_SYMMETRIES, default=_DEFAULTS["symmetry"],
                           description="A mirror-symmetric cage, marked for mirror editing (auto: where the "
                                       "model is symmetric)")
    parent: BoolProperty(name="Parent to model", default=True, description="Parent the cage to its model")
    bind: EnumProperty(name="Bind", items=BIND_MODES, default="WARPCAGE", description="How the model follows the cage")
    coordinates: EnumProperty(name="Coordinates", items=COORDINATES, default="mvc",
                              description="warpcage's coordinates (Bind: warpcage)")
    precision: IntProperty(name="Mesh Deform precision", default=5, min=2, max=10,
                           description="The Mesh Deform modifier's binding precision (Bind: Mesh Deform)")

    @classmethod
    def poll(cls, context):
        return context.mode == "OBJECT"

    def execute(self, context):
        if _options() is None:
            self.report({"ERROR"}, "warpcage is not installed in Blender's Python: <blender python> -m pip install "
                                   "warpcage")
            return {"CANCELLED"}
        models = list(context.selected_objects)
        problem = _check_selection(models)
        if problem:
            self.report({"ERROR"}, problem)
            return {"CANCELLED"}
        try:
            cages = self._generate(context, models)
        except CageFailed as failure:
            self.report({"ERROR"}, str(failure))
            return {"CANCELLED"}
        made = []
        for model, (V, F, summary, mirror) in zip(models, cages):
            cage = new_cage_object(context, f"{model.name}.cage", V, F, model, self.parent, mirror)
            message = self._bind(context, model, cage)
            if message:  # the cage stays, unbound, so that it can be bound by hand
                self.report({"WARNING"}, message)
            made.append(f"{model.name}: {summary}")
        self.report({"INFO"}, "; ".join(made))
        return {"FINISHED"}

    def _generate(self, context, models) -> list:
        """Every model's cage ``(V, F, summary, mirror)`` (``mirror``: None, or a symmetric cage's
        frame and mirror axis), or :class:`CageFailed` before anything is made."""
        import warpcage

        wm = context.window_manager
        steps = [0]

        def progress(message: str) -> None:
            steps[0] += 1
            wm.progress_update(min(steps[0], 999))

        depsgraph = context.evaluated_depsgraph_get()
        cages = []
        wm.progress_begin(0, 1000)
        try:
            for model in models:
                V, F = evaluated_triangles(model, depsgraph)
                if len(F) == 0:
                    raise CageFailed(f"{model.name} has no faces: nothing to put a cage around")
                matrix = world_matrix(model)
                if self.symmetry != "none":  # about the object's own axes: made in its space
                    V = to_local(V, matrix)
                try:
                    result = warpcage.generate_cage(V, F, vertices=self.vertices, weights=self.weights,
                                                    strategy=self.strategy, symmetry=self.symmetry,
                                                    progress=progress)
                except warpcage.InputError as exc:
                    raise CageFailed(f"{model.name}: {str(exc).splitlines()[0]}") from None
                if not result.valid:
                    raise CageFailed(f"no valid cage around {model.name}: {result.report.status}; nothing added")
                cage_V, cage_F = result.numpy()
                world, mirror, said = self._placed(result, cage_V, matrix)
                cages.append((world, cage_F, f"cage of {len(cage_V)} vertices, {len(cage_F)} faces{said}", mirror))
        finally:
            wm.progress_end()
        return cages

    def _placed(self, result, cage_V, matrix) -> tuple:
        """A cage's world vertices, its mirror frame and axis (None for an ordinary cage) and what
        to say of its symmetry."""
        if self.symmetry == "none":
            return cage_V, None, ""
        world = to_world(cage_V, matrix)
        if result.symmetry is None:
            return world, None, ", not symmetric (the model is not: an ordinary cage)"
        frame, axis = mirror_frame(result.report.symmetry["plane"], cage_V)
        return world, (matrix @ frame, axis), f", symmetric (mirror editing along its local {axis.upper()})"

    def _bind(self, context, model, cage) -> str | None:
        """Bind ``model`` to ``cage`` as asked; a message when binding failed."""
        if self.bind == "MESH_DEFORM":
            return bind_mesh_deform(context, model, cage, self.precision)
        if self.bind == "WARPCAGE":
            import warpcage

            wm = context.window_manager
            kind = "Green" if self.coordinates == "green" else "mean value"

            def progress(done: int, total: int) -> None:
                wm.progress_update(int(100 * done / total))
                _status(context, f"warpcage: binding {model.name} by {kind} coordinates: {done} of {total} vertices")

            wm.progress_begin(0, 100)
            _status(context, f"warpcage: binding {model.name} by {kind} coordinates...")
            try:
                binding.bind_object(model, cage, self.coordinates, progress=progress)
            except (warpcage.InputError, ValueError) as exc:
                return f"{model.name} not bound: {str(exc).splitlines()[0]}"
            finally:
                wm.progress_end()
                _status(context, None)
        return None


def _status(context, text: str | None) -> None:
    """The status bar's text (None: Blender's own again), also printed to the console while binding:
    Green coordinates take tens of seconds on a model of 50k faces. Nothing where there is no window."""
    if text is not None:
        print(text, flush=True)
    workspace = getattr(context, "workspace", None)
    if workspace is not None:
        try:
            workspace.status_text_set(text)
        except (AttributeError, RuntimeError, TypeError):  # headless: no status bar
            pass


class CageFailed(Exception):
    """A one-line reason why no cage was added."""


def _check_selection(objects) -> str | None:
    if not objects:
        return "select one or more mesh objects"
    for obj in objects:
        if obj.type != "MESH":
            return f"{obj.name} is a {obj.type.lower()} object, not a mesh: select mesh objects only"
        if len(obj.data.vertices) == 0:
            return f"{obj.name} has an empty mesh: nothing to put a cage around"
    return None


def bind_mesh_deform(context, model, cage, precision: int = 5) -> str | None:
    """Add a Mesh Deform modifier on ``model`` with ``cage`` and bind it (Blender's own binding);
    a message when it did not bind."""
    modifier = model.modifiers.new("warpcage Mesh Deform", "MESH_DEFORM")
    modifier.object = cage
    modifier.precision = precision
    with context.temp_override(object=model, active_object=model, selected_objects=[model]):
        bpy.ops.object.meshdeform_bind(modifier=modifier.name)
    if not modifier.is_bound:
        return f"Mesh Deform did not bind {model.name} to {cage.name}"
    return None


def _menu(self, context):
    self.layout.operator(WARPCAGE_OT_cage.bl_idname)


def register():
    bpy.utils.register_class(WARPCAGE_OT_cage)
    bpy.types.VIEW3D_MT_object.append(_menu)


def unregister():
    bpy.types.VIEW3D_MT_object.remove(_menu)
    bpy.utils.unregister_class(WARPCAGE_OT_cage)
