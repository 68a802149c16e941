"""warpcage in Blender: Object > warpcage Cage builds a verified cage around each selected mesh object
and binds the object to it, by Blender's Mesh Deform (harmonic coordinates) or by warpcage's mean value
or Green coordinates (a shape key that a handler keeps up to date, no drivers).

The add-on needs the ``warpcage`` package in Blender's Python (warpcage is not on PyPI:
``<blender python> -m pip install .`` in its clone, or a wheel built there). It installs as an
extension (``blender_manifest.toml``) or as a legacy add-on (``bl_info``);
``python scripts/build_blender_addon.py`` zips this folder for either.
"""

bl_info = {
    "name": "warpcage cages",
    "author": "warpcage developers",
    "version": (0, 3, 0),
    "blender": (4, 2, 0),
    "location": "View3D > Object > warpcage Cage",
    "description": "Verified cages around mesh objects, bound by Mesh Deform or by warpcage's coordinates",
    "category": "Rigging",
}


def register():
    from . import binding, operator

    operator.register()
    binding.register()


def unregister():
    from . import binding, operator

    binding.unregister()
    operator.unregister()
