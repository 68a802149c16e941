"""warpcage: automatic, verified cages for triangle meshes, on CPU or GPU with NVIDIA Warp.

>>> import warpcage
>>> V, F = warpcage.load_mesh("model.ply")
>>> result = warpcage.generate_cage(V, F, vertices=300)
>>> result.valid, result.report.final_cage
"""

from .deform import Binding, bind, deform
from .mesh import InputError, load_mesh, save_mesh
from .pipeline import CageResult, generate_cage

__all__ = ["generate_cage", "CageResult", "load_mesh", "save_mesh", "InputError", "bind", "deform", "Binding"]
__version__ = "0.2.0"
