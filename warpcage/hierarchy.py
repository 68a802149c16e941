"""Deformation through a hierarchy of nested cages: move the coarsest cage, and the model follows.

>>> levels = warpcage.generate_cage(V, F, vertices=[1500, 400, 120])        # NestedCages
>>> binding = bind_hierarchy(V, levels, method="mvc")
>>> moved_V = deform_hierarchy(binding, new_coarsest_V)

The model is bound to the finest level and the vertices of each level to the level outside it
(:func:`warpcage.bind`); a deformation moves each level by the one outside it, coarsest first, and
the model last by the finest level (:func:`warpcage.deform`): one launch per level, on the device,
with no copy to the host between levels. Every level lies inside the next (nested cages), so
mean value and Green coordinates both apply at every step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .deform import bind, deform, upload_cage
from .mesh import InputError


@dataclass
class HierarchyBinding:
    """A model bound through a hierarchy of cages.

    bindings : list of Binding
        ``bindings[0]``: the model in level 1 (the finest cage); ``bindings[k]``: the vertices of
        level ``k`` in level ``k + 1``; the last is bound to the coarsest cage.
    """

    bindings: list

    @property
    def method(self) -> str:
        return self.bindings[0].method

    @property
    def device(self) -> str:
        return self.bindings[0].device

    @property
    def num_levels(self) -> int:
        return len(self.bindings)

    @property
    def num_coarsest_vertices(self) -> int:
        """Vertices of the coarsest cage: what :func:`deform_hierarchy` moves."""
        return self.bindings[-1].num_cage_vertices

    @property
    def nbytes(self) -> int:
        """Device memory held by all the bindings, in bytes."""
        return sum(b.nbytes for b in self.bindings)


def bind_hierarchy(model_V, cages, method: str = "mvc", *, device: str | None = None,
                   chunk_size: int | None = None, outside: str = "raise",
                   precision: str = "float32") -> HierarchyBinding:
    """Bind a model to the finest cage of a hierarchy and each cage to the next coarser one.

    Parameters
    ----------
    model_V : (n, 3) array or wp.array
        The points to move (the model's vertices).
    cages : NestedCages, or list of (V, F)
        The levels, finest first (:func:`warpcage.generate_cage` with a list of sizes).
    method, device, chunk_size, outside, precision
        As :func:`warpcage.bind`, for every level.

    Returns
    -------
    HierarchyBinding

    Raises
    ------
    InputError
        No level, a hierarchy that is not valid, or what :func:`warpcage.bind` raises (a cage that is
        not closed, points outside a cage with ``outside="raise"``).
    """
    if hasattr(cages, "levels"):  # NestedCages
        if not cages.valid:
            raise InputError(f"the hierarchy is not valid ({cages.status}): bind a valid one")
        cages = cages.numpy()
    levels = [(np.asarray(V, dtype=np.float64), np.asarray(F)) for V, F in cages]
    if not levels:
        raise InputError("a hierarchy of cages needs at least one level")
    points = [model_V] + [V for V, _ in levels[:-1]]
    bindings = [bind(inner, V, F, method, device=device, chunk_size=chunk_size, outside=outside, precision=precision)
                for inner, (V, F) in zip(points, levels)]
    return HierarchyBinding(bindings)


def deform_hierarchy(binding: HierarchyBinding, coarsest_V, out: wp.array | None = None, dtype=None):
    """Move the bound model by new positions of the coarsest cage, through every level.

    Parameters
    ----------
    binding : HierarchyBinding
        From :func:`bind_hierarchy`.
    coarsest_V : (c, 3) array, or wp.array of wp.vec3 / wp.vec3d on the binding's device
        The coarsest cage's vertices, in the order they were bound.
    out, dtype
        As :func:`warpcage.deform`, for the model's positions.

    Returns
    -------
    (n, 3) numpy array for a numpy cage, else a wp.array on the binding's device.
    """
    on_host = not isinstance(coarsest_V, wp.array)
    current = upload_cage(binding.bindings[-1], coarsest_V, "the coarsest cage") if on_host else coarsest_V
    for level in reversed(binding.bindings[1:]):  # each level moved by the one outside it
        current = deform(level, current, dtype=wp.vec3d)
    moved = deform(binding.bindings[0], current, out=out, dtype=dtype)
    return moved.numpy() if on_host else moved
