"""warpcage: automatic, verified cages for triangle meshes, on CPU or GPU with NVIDIA Warp.

>>> import warpcage
>>> V, F = warpcage.load_mesh("model.ply")
>>> result = warpcage.generate_cage(V, F, vertices=300)
>>> result.valid, result.report.final_cage

The names below are loaded on first use, so that ``import warpcage`` (and ``warpcage --version``)
costs no Warp start-up: ``warpcage.generate_cage`` imports the pipeline, Warp and the kernels the
first time it is looked up. Submodules (``warpcage.device``, ``warpcage.verify``, ...) load the
same way.
"""

from __future__ import annotations

import importlib
import sys
import types

__version__ = "0.3.0"

#: Public name -> the submodule that defines it.
_EXPORTS = {
    "generate_cage": "pipeline",
    "CageResult": "pipeline",
    "load_mesh": "mesh",
    "save_mesh": "mesh",
    "InputError": "mesh",
    "bind": "deform",
    "Binding": "deform",  # and ``deform``: see _Package
    "NestedCages": "nested",
    "BoundResult": "bound",
    "bind_hierarchy": "hierarchy",
    "deform_hierarchy": "hierarchy",
}

__all__ = ["generate_cage", "CageResult", "load_mesh", "save_mesh", "InputError", "bind", "deform", "Binding",
           "NestedCages", "BoundResult", "bind_hierarchy", "deform_hierarchy"]


def __getattr__(name: str):
    """Import a public name's submodule, or a submodule, when it is first looked up (pymeshlab's
    and Warp's libraries first, where it is safe to load them: ``warpcage.locks`` says why)."""
    if name in _EXPORTS or not (name.startswith("__") or name in ("data", "cli")):
        from .locks import native_libraries_first

        native_libraries_first()
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    elif not name.startswith("__"):
        try:
            value = importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":  # the submodule exists but needs something missing
                raise
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value  # looked up once
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


class _Package(types.ModuleType):
    """The package's module type: ``warpcage.deform`` is the function, as the submodule of the same
    name is imported (the import system then sets the package's attribute ``deform`` to the
    submodule; this keeps the function, as an eager ``from .deform import deform`` did)."""

    @property
    def deform(self):
        return importlib.import_module(".deform", __name__).deform

    @deform.setter
    def deform(self, value) -> None:
        pass  # the submodule stays reachable as sys.modules["warpcage.deform"]


sys.modules[__name__].__class__ = _Package
