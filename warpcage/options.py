"""The options of :func:`warpcage.generate_cage`, declared once, and their up-front checks.

:data:`OPTIONS` is the one declaration: each option's name, default, check, help text and, where
the command line has it, its flag and choices. Built from it: the defaults of ``generate_cage``'s
signature (:data:`DEFAULTS`), :func:`check_options`, the defaults of
:class:`warpcage.resolve.ResolveOptions`, the arguments of ``warpcage generate`` and ``warpcage
batch`` (:mod:`warpcage.cli`) and the report's ``options`` (:meth:`CageOptions.report`).

Each bad value raises :class:`warpcage.InputError` with a one-line message naming the option, so
that a mistake costs no decimation and no kernel launch, and the CLI can reject it before it even
reads the model. The module imports nothing but the standard library when it loads (the command
line builds its parser from it before it knows whether it will need Warp).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass
from types import MappingProxyType

#: Fewest vertices (or faces) of a closed triangle mesh: the tetrahedron.
MIN_CAGE_SIZE = 4
#: The size of the initial cage when neither ``vertices`` nor ``faces`` is given (nor a cage).
DEFAULT_VERTICES = 500


class Choices:
    """The allowed values of an option, read from the module that owns them on first use.

    ``loader()`` returns the values (a tuple); it is called only when a value is checked or the
    choices are listed, so that declaring an option imports nothing.
    """

    def __init__(self, loader: Callable[[], tuple]):
        self._loader = loader
        self._values: tuple | None = None

    def values(self) -> tuple:
        if self._values is None:
            self._values = tuple(self._loader())
        return self._values

    def __contains__(self, value) -> bool:
        return value in self.values()

    def __iter__(self):
        return iter(self.values())

    def __len__(self) -> int:
        return len(self.values())

    def __repr__(self) -> str:
        return f"Choices({', '.join(map(repr, self.values()))})"


def _strategies() -> tuple:
    from .starts import STRATEGIES

    return STRATEGIES


def _decimators() -> tuple:
    from .decimate import DECIMATOR_NAMES

    return DECIMATOR_NAMES


@dataclass(frozen=True)
class Option:
    """One option of :func:`warpcage.generate_cage`.

    name : the keyword argument
    default : its default (what the signature says)
    check : ``check(name, value) -> value``: the value checked and in plain Python types; raises
        :class:`warpcage.InputError`
    help : one line for the command line (argparse's ``%(default)s`` and ``%(choices)s`` work)
    flag : the command-line flag, e.g. ``"--max-steps"`` (``"--no-tighten"`` for a flag that turns a
        default-true option off); None: the API only
    text : ``int`` or ``float``: the command line reads the text as that type and checks it as it
        parses; None: the text is passed on as it is and checked by :func:`check_options`
    choices : the allowed values, or None
    metavar : the command line's name for the value (needed with ``choices``: argparse would list
        them, and load their module, as it builds the parser)
    group : options of one group are mutually exclusive on the command line
    report : recorded in the report's ``options``
    """

    name: str
    default: object
    check: Callable[[str, object], object]
    help: str = ""
    flag: str | None = None
    text: type | None = None
    choices: Choices | None = None
    metavar: str | None = None
    group: str | None = None
    report: bool = True


def _error(message: str):
    from .mesh import InputError

    return InputError(message)


def _short(value) -> str:
    """A one-line, short ``repr`` of ``value`` for a message."""
    text = " ".join(repr(value).split())
    return text if len(text) <= 60 else text[:57] + "..."


def _whole(minimum: int, optional: bool = False):
    """A check: ints and numpy integers only (not bools, not floats such as 300.5), at least ``minimum``."""

    def check(name: str, value):
        if optional and value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise _error(f"{name} must be a whole number (int); got {_short(value)}")
        if value < minimum:
            raise _error(f"{name} must be at least {minimum}; got {value}")
        return int(value)

    return check


def _number(*, at_least: float | None = None, above: float | None = None, optional: bool = False):
    """A check: a finite real number, ``>= at_least`` or ``> above``, as a float."""

    def check(name: str, value):
        if optional and value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
            raise _error(f"{name} must be a finite number; got {_short(value)}")
        if at_least is not None and value < at_least:
            raise _error(f"{name} must be at least {at_least:g}; got {value}")
        if above is not None and not value > above:
            raise _error(f"{name} must be more than {above:g}; got {value}")
        return float(value)

    return check


def sizes_text(text: str):
    """The command line's ``--vertices``/``--faces`` text: ``"500"`` -> 500, ``"1500,400,120"`` -> a list
    (a hierarchy of cages, finest first); raises ValueError for anything else."""
    parts = [part.strip() for part in text.split(",")]
    if len(parts) == 1:
        return int(parts[0])
    return [int(part) for part in parts]


def _sizes(minimum: int):
    """A check: a size (:func:`_whole`), or a list of sizes, one per level of a hierarchy of cages,
    finest first: strictly decreasing."""
    whole = _whole(minimum, optional=True)

    def check(name: str, value):
        if not isinstance(value, (list, tuple)):
            return whole(name, value)
        if len(value) == 0:
            raise _error(f"{name} must be a size or a list of sizes, one per level; got an empty list")
        sizes = [whole(name, size) for size in value]
        for level, (inner, outer) in enumerate(zip(sizes, sizes[1:]), start=2):
            if outer >= inner:
                raise _error(f"{name} must decrease strictly from level to level, the finest first: level {level} "
                             f"asks {outer}, level {level - 1} {inner}")
        return sizes

    return check


@dataclass(frozen=True)
class Distance:
    """A length the user asked for: ``value`` in model units, or, with ``percent``, in percent of
    the model's bounding-box diagonal (``"2%"``)."""

    value: float
    percent: bool

    def fraction(self, diagonal: float) -> float:
        """The length as a fraction of a model's bounding-box ``diagonal`` (model units)."""
        return self.value / 100.0 if self.percent else self.value / diagonal

    def __str__(self) -> str:
        return f"{self.value:g}%" if self.percent else f"{self.value:g}"


def _distance(name: str, value) -> Distance | None:
    """A check: None, a positive finite number (model units), or a text such as ``"2%"`` (of the
    bounding-box diagonal) or ``"0.05"``."""
    if value is None or isinstance(value, Distance):
        return value
    percent = isinstance(value, str) and value.strip().endswith("%")
    number = value
    if isinstance(value, str):
        try:
            number = float(value.strip().removesuffix("%"))
        except ValueError:
            raise _error(f"{name} must be a number in model units or a percentage of the bounding-box "
                         f"diagonal such as 2%; got {_short(value)}") from None
    if isinstance(number, bool) or not isinstance(number, numbers.Real) or not math.isfinite(number):
        raise _error(f"{name} must be a finite number; got {_short(value)}")
    if not number > 0:
        raise _error(f"{name} must be more than 0; got {_short(value)}")
    return Distance(float(number), percent)


#: The values of ``symmetry``: none, the plane of best symmetry, or the plane perpendicular to an axis.
SYMMETRY_CHOICES = ("none", "auto", "x", "y", "z")
#: ``symmetry="auto"`` makes a symmetric cage only where the model is this close to its mirror image:
#: the 95th percentile of the distances from its mirrored surface samples to it, a share of the
#: bounding-box diagonal (:func:`warpcage.symmetry.mirror_error`).
SYMMETRY_TOLERANCE = 0.01
#: A model this close to its mirror image (same measure) is symmetric to rounding: its own cage is
#: halved and mirrored first; a model further from it gets the cage of it and its mirror image.
SYMMETRY_EXACT = 1e-6
#: A symmetric cage's mirrored vertices lie within this share of its diagonal of its vertices
#: (:func:`warpcage.symmetry.check_symmetry`; by construction they lie within rounding).
CAGE_SYMMETRY_TOLERANCE = 1e-5

#: The largest clearance, as a share of the model's bounding-box diagonal.
MAX_CLEARANCE = 0.2


def _clearance(name: str, value) -> Distance | None:
    """A check: None, or a length as ``max_distance`` takes it, at most ``MAX_CLEARANCE`` of the
    diagonal where it is a percentage (a length in model units is measured against the model when it
    is loaded: :meth:`Distance.fraction`)."""
    length = _distance(name, value)
    if length is not None and length.percent and length.value > 100.0 * MAX_CLEARANCE:
        raise _error(f"{name} must be at most {100.0 * MAX_CLEARANCE:g}% of the bounding-box diagonal; got {length}")
    return length


def _symmetry(name: str, value) -> str:
    if not isinstance(value, str) or value not in SYMMETRY_CHOICES:
        raise _error(f"unknown symmetry {_short(value)}: use one of {', '.join(SYMMETRY_CHOICES)}")
    return value


def _flag(name: str, value) -> bool:
    import numpy as np

    if not isinstance(value, (bool, np.bool_)):
        raise _error(f"{name} must be True or False; got {_short(value)}")
    return bool(value)


def _strategy(name: str, value) -> str:
    if not isinstance(value, str) or value not in STRATEGY_CHOICES:
        raise _error(f"unknown strategy {_short(value)}: use one of {', '.join(STRATEGY_CHOICES)}")
    return value


def _decimator(name: str, value) -> str:
    if not isinstance(value, str) or value not in DECIMATOR_CHOICES:
        raise _error(f"unknown decimator {_short(value)}: use one of {', '.join(DECIMATOR_CHOICES)}")
    return value


def _weights(name: str, weights) -> tuple[float, float, float, float]:
    from .mesh import InputError
    from .offset import parse_weights

    try:
        return parse_weights(weights)
    except InputError:
        raise
    except (TypeError, ValueError):  # e.g. a list of words, or an object numpy cannot read
        raise _error(f"weights must be 'tight', 'loose' or four numbers; got {_short(weights)}") from None


def _device(name: str, value) -> str:
    from .device import resolve_device

    return resolve_device(value)


def _pair(name: str, initial_cage) -> tuple | None:
    """``(V0, F0)`` of an initial cage given as a pair or as a trimesh.Trimesh."""
    if initial_cage is None:
        return None
    if hasattr(initial_cage, "vertices"):
        from .mesh import mesh_arrays

        return mesh_arrays(initial_cage)
    if isinstance(initial_cage, (str, bytes)) or not hasattr(initial_cage, "__len__") or len(initial_cage) != 2:
        raise _error("initial_cage must be a (V, F) pair of arrays or a trimesh.Trimesh")
    return tuple(initial_cage)


def _progress(name: str, value):
    if value is not None and not callable(value):
        raise _error(f"progress must be a function taking one str, or None; got {type(value).__name__}")
    return value


STRATEGY_CHOICES = Choices(_strategies)
DECIMATOR_CHOICES = Choices(_decimators)

#: The options of :func:`warpcage.generate_cage`, in the order of its signature.
OPTIONS: tuple[Option, ...] = (
    Option("vertices", None, _sizes(MIN_CAGE_SIZE), flag="--vertices", text=sizes_text, metavar="N",
           group="size",
           help=f"target vertex count of the initial cage (default {DEFAULT_VERTICES}, at least {MIN_CAGE_SIZE}); "
                "a list such as 1500,400,120 makes a hierarchy of nested cages, finest first"),
    Option("faces", None, _sizes(MIN_CAGE_SIZE), flag="--faces", text=sizes_text, metavar="N",
           group="size", help=f"target face count of the initial cage (at least {MIN_CAGE_SIZE}), or a list of them"),
    Option("weights", "tight", _weights, flag="--weights", metavar="W",
           help="face-point weights: 'tight' (1/4 each), 'loose' (0.02,0.02,0.95,0.01) or a,b,c,d summing to 1"),
    Option("strategy", "auto", _strategy, flag="--strategy", choices=STRATEGY_CHOICES, metavar="START",
           help="start of the cage, one of %(choices)s: the decimated model (paper), the decimated envelope of the "
                "model, or the shrink-wrapped convex hull; auto (default) tries paper where it can work, then "
                "envelope, then hull"),
    Option("max_steps", 16, _whole(1), flag="--max-steps", text=int, metavar="K",
           help="push steps tried per local correction (default %(default)s)"),
    Option("max_iterations", 200, _whole(1), flag="--max-iterations", text=int, metavar="K",
           help="iterations of intersection removal (default %(default)s)"),
    Option("max_growth", 8.0, _number(at_least=1.0), flag="--max-growth", text=float, metavar="X",
           help="stop intersection removal when the cage has this many times the initial cage's faces "
                "(default %(default)s)"),
    Option("time_limit", None, _number(above=0.0, optional=True), flag="--time-limit", text=float,
           metavar="SECONDS",
           help="stop intersection removal after this long (default: no limit); with a limit the cage depends on "
                "the machine's speed and load, so runs may differ"),
    Option("device", None, _device, flag="--device", metavar="DEVICE", report=False,
           help="Warp device: cpu, cuda, cuda:0, ... (default: CUDA when present, else cpu)"),
    Option("initial_cage", None, _pair, report=False),
    Option("offset", True, _flag),
    Option("fallback", True, _flag),
    Option("tighten", True, _flag, flag="--no-tighten",
           help="keep the cage as step 3 left it (default: pull in vertices standing far out)"),
    Option("progress", None, _progress, report=False),
    Option("max_distance", None, _distance, flag="--max-distance", metavar="X", report=False,
           help="the coarsest cage (fewest faces, to within 10%%) whose largest distance from the model is at most "
                "X: a number in model units, or a percentage of the bounding-box diagonal such as 2%%; a size given "
                "too is the search's first guess"),
    Option("clearance", None, _clearance, flag="--clearance", metavar="X",
           help="the least distance the cage keeps from the model (a collision margin): a number in model units, or "
                "a percentage of the bounding-box diagonal such as 0.5%%; default: none, the cage is shrunk onto the "
                "model as far as its size allows"),
    Option("symmetry", "none", _symmetry, flag="--symmetry", choices=Choices(lambda: SYMMETRY_CHOICES),
           metavar="PLANE",
           help="a cage mirror-symmetric about a plane, one of %(choices)s: x, y or z, the plane through the "
                "bounding-box centre perpendicular to that axis; auto, the plane of best symmetry where the model "
                "is symmetric (else an ordinary cage, and the report says so); default none"),
    Option("decimator", "auto", _decimator, flag="--decimator", choices=DECIMATOR_CHOICES, metavar="NAME",
           help="the quadric edge collapse of step 1, one of %(choices)s: pymeshlab's, or the parallel one on the Warp "
                "device; default auto, the Warp one on a CUDA device and pymeshlab's on the CPU"),
)

#: Each option by name.
BY_NAME = MappingProxyType({option.name: option for option in OPTIONS})
#: Each option's default by name: the defaults of ``generate_cage``'s signature.
DEFAULTS = MappingProxyType({option.name: option.default for option in OPTIONS})


@dataclass(frozen=True)
class CageOptions:
    """The options of one run, checked and in plain Python types.

    ``device`` is the resolved Warp device alias (``"cpu"``, ``"cuda:0"``), ``weights`` the four
    face-point weights, ``initial_cage`` None or a ``(V0, F0)`` pair; the rest as in
    :func:`warpcage.generate_cage`.
    """

    vertices: int | list[int] | None  # a list: the levels of a hierarchy (warpcage.nested)
    faces: int | list[int] | None
    weights: tuple[float, float, float, float]
    strategy: str
    max_steps: int
    max_iterations: int
    max_growth: float
    time_limit: float | None
    device: str | None
    initial_cage: tuple | None
    offset: bool
    fallback: bool
    tighten: bool
    progress: object
    max_distance: Distance | None
    clearance: Distance | None
    symmetry: str
    decimator: str

    @property
    def target_vertices(self) -> int | None:
        """The vertex target of the start: ``vertices``, or :data:`DEFAULT_VERTICES` when no size
        and no initial cage is given (None when a face count is)."""
        if self.vertices is None and self.faces is None and self.initial_cage is None:
            return DEFAULT_VERTICES
        return self.vertices

    def report(self) -> dict:
        """The report's ``options``: every option the report records, with the size resolved."""
        out = {option.name: getattr(self, option.name) for option in OPTIONS if option.report}
        out["vertices"] = self.target_vertices
        out["weights"] = list(self.weights)
        out["clearance"] = None if self.clearance is None else str(self.clearance)
        return out


def check_options(**options) -> CageOptions:
    """Check the options of :func:`warpcage.generate_cage` (same names and defaults, :data:`OPTIONS`).

    An option left out takes its default; ``device`` is resolved (:func:`warpcage.device.resolve_device`).

    Returns
    -------
    CageOptions

    Raises
    ------
    InputError
        The first bad option: both sizes, a size that is not a whole number or below 4, bad weights,
        an unknown strategy or decimator, a budget that is not a positive number, an unknown device, sizes of a
        hierarchy that do not decrease, a ``max_distance`` that is not a positive finite length (or
        comes with a list of sizes), an initial cage that is not a ``(V, F)`` pair or a mesh, a flag
        that is not a bool, a ``progress`` that is not callable.
    TypeError
        A name that is not an option.
    """
    return _checked(options)


def resolved_options(options: dict) -> dict:
    """The report's ``options`` (:meth:`CageOptions.report`) that keyword arguments ``options`` of
    :func:`warpcage.generate_cage` resolve to, in plain JSON types; any ``device`` is left out,
    unresolved. What ``warpcage batch --resume`` compares: ``--vertices 500`` is the default.

    Raises
    ------
    InputError
        A bad option, as :func:`check_options` says it.
    """
    from .report import plain

    return plain(_checked({**options, "device": None}, device=False).report())


def _checked(options: dict, device: bool = True) -> CageOptions:
    unknown = sorted(set(options) - set(BY_NAME))
    if unknown:
        raise TypeError(f"generate_cage has no option {', '.join(unknown)}")
    values = {**DEFAULTS, **options}
    if values["vertices"] is not None and values["faces"] is not None:
        raise _error("give exactly one cage size, vertices or faces, not both")
    if values["max_distance"] is not None and any(isinstance(values[k], (list, tuple)) for k in ("vertices", "faces")):
        raise _error("max_distance takes one size, its search's first guess, not a list of levels")
    if values["symmetry"] != "none" and (values["max_distance"] is not None or any(
            isinstance(values[k], (list, tuple)) for k in ("vertices", "faces"))):
        raise _error("symmetry makes one cage of one size: not a hierarchy (a list of sizes) nor a max_distance search")
    return CageOptions(**{option.name: option.check(option.name, values[option.name])
                          if device or option.name != "device" else values[option.name] for option in OPTIONS})
