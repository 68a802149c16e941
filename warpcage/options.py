"""Up-front checks of every option of :func:`warpcage.generate_cage`, before any work is done.

Each bad value raises :class:`warpcage.InputError` with a one-line message naming the option, so
that a mistake costs no decimation and no kernel launch, and the CLI can reject it before it even
reads the model.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from .device import resolve_device
from .mesh import InputError, mesh_arrays
from .offset import parse_weights
from .starts import STRATEGIES

#: Fewest vertices (or faces) of a closed triangle mesh: the tetrahedron.
MIN_CAGE_SIZE = 4


@dataclass(frozen=True)
class CageOptions:
    """The options of one run, checked and in plain Python types.

    ``device`` is the resolved Warp device alias (``"cpu"``, ``"cuda:0"``), ``weights`` the four
    face-point weights, ``initial_cage`` None or a ``(V0, F0)`` pair; the rest as in
    :func:`warpcage.generate_cage`.
    """

    vertices: int | None
    faces: int | None
    weights: tuple[float, float, float, float]
    strategy: str
    max_steps: int
    max_iterations: int
    max_growth: float
    time_limit: float | None
    device: str
    initial_cage: tuple | None
    offset: bool
    fallback: bool
    tighten: bool
    progress: object


def check_options(*, vertices=None, faces=None, weights="tight", strategy="auto", max_steps=16, max_iterations=200,
                  max_growth=8.0, time_limit=None, device=None, initial_cage=None, offset=True, fallback=True,
                  tighten=True, progress=None) -> CageOptions:
    """Check the options of :func:`warpcage.generate_cage` (same names and defaults).

    Returns
    -------
    CageOptions

    Raises
    ------
    InputError
        The first bad option: a size that is not a whole number or below 4, both sizes, bad weights,
        an unknown strategy, a budget that is not a positive number, an unknown device, an initial cage that is not a
        ``(V, F)`` pair or a mesh, a flag that is not a bool, a ``progress`` that is not callable.
    """
    if vertices is not None and faces is not None:
        raise InputError("give exactly one cage size, vertices or faces, not both")
    if progress is not None and not callable(progress):
        raise InputError(f"progress must be a function taking one str, or None; got {type(progress).__name__}")
    return CageOptions(
        vertices=None if vertices is None else _whole("vertices", vertices, MIN_CAGE_SIZE),
        faces=None if faces is None else _whole("faces", faces, MIN_CAGE_SIZE),
        weights=_weights(weights),
        strategy=_strategy(strategy),
        max_steps=_whole("max_steps", max_steps, 1),
        max_iterations=_whole("max_iterations", max_iterations, 1),
        max_growth=_number("max_growth", max_growth, at_least=1.0),
        time_limit=None if time_limit is None else _number("time_limit", time_limit, above=0.0),
        device=resolve_device(device),
        initial_cage=None if initial_cage is None else _pair(initial_cage),
        offset=_flag("offset", offset),
        fallback=_flag("fallback", fallback),
        tighten=_flag("tighten", tighten),
        progress=progress,
    )


def _strategy(value) -> str:
    if not isinstance(value, str) or value not in STRATEGIES:
        raise InputError(f"unknown strategy {_short(value)}: use one of {', '.join(STRATEGIES)}")
    return value


def _whole(name: str, value, minimum: int) -> int:
    """``value`` as an int: ints and numpy integers only (not bools, not floats such as 300.5)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InputError(f"{name} must be a whole number (int); got {_short(value)}")
    if value < minimum:
        raise InputError(f"{name} must be at least {minimum}; got {value}")
    return int(value)


def _number(name: str, value, *, at_least: float | None = None, above: float | None = None) -> float:
    """``value`` as a finite float, ``>= at_least`` or ``> above``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise InputError(f"{name} must be a finite number; got {_short(value)}")
    if at_least is not None and value < at_least:
        raise InputError(f"{name} must be at least {at_least:g}; got {value}")
    if above is not None and not value > above:
        raise InputError(f"{name} must be more than {above:g}; got {value}")
    return float(value)


def _flag(name: str, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} must be True or False; got {_short(value)}")
    return bool(value)


def _weights(weights) -> tuple[float, float, float, float]:
    try:
        return parse_weights(weights)
    except InputError:
        raise
    except (TypeError, ValueError):  # e.g. a list of words, or an object numpy cannot read
        raise InputError(f"weights must be 'tight', 'loose' or four numbers; got {_short(weights)}") from None


def _pair(initial_cage) -> tuple:
    """``(V0, F0)`` of an initial cage given as a pair or as a trimesh.Trimesh."""
    if hasattr(initial_cage, "vertices"):
        return mesh_arrays(initial_cage)
    if isinstance(initial_cage, (str, bytes)) or not hasattr(initial_cage, "__len__") or len(initial_cage) != 2:
        raise InputError("initial_cage must be a (V, F) pair of arrays or a trimesh.Trimesh")
    return tuple(initial_cage)


def _short(value) -> str:
    """A one-line, short ``repr`` of ``value`` for a message."""
    text = " ".join(repr(value).split())
    return text if len(text) <= 60 else text[:57] + "..."
