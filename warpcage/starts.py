"""Initial cages (step 1), one function per start, and the order in which ``auto`` tries them
(:func:`plan`, with its thresholds and their evidence).

- ``paper``: quadric edge collapse of the model itself (Toth and Kunkli). It needs a model that
  decimates to a closed manifold around it: one closed, manifold, non-flat component.
- ``envelope``: a closed shell around the model at a clearance set by the cage size
  (:mod:`warpcage.envelope`), decimated the same way. It works on any triangle set; its cost
  follows the shell's area, not the model's face count. It is tried three times
  (``ENVELOPE_TRIES``): the shell decimated for fidelity; decimated for shape (thin CAD plates,
  whose offset otherwise leaves slivers); at twice the clearance, which closes the small tunnels
  and gaps (raw scans) that a small cage cannot follow.
- ``hull``: the shrink-wrapped convex hull (:mod:`warpcage.shrinkwrap`), the last resort; it
  ignores the weights, and is made valid by construction rather than by steps 2-3.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .decimate import decimate, euler_characteristic, prereduced, target_faces
from .device import DeviceMesh
from .envelope import cage_edge_length, envelope
from .geometry import smallest_angles
from .flips import remove_slivers
from .kernels.quality import MIN_ANGLE_DEGREES
from .mesh import InputError
from .preview import offset_crossing_fraction
from .queries import self_hits
from .roughness import folded_fraction
from .thickness import thin_fraction
from .topology import is_closed_manifold

STRATEGIES = ("auto", "paper", "envelope", "hull")
MAX_TANGLED = 0.05  # a decimated model with more of its faces crossing others is not a usable start (0e3ca01:
# the adis16480 board's decimation crossed itself all over, and its attempt cost 15 s for nothing)
# the paper's start pre-reduces a large model to this many times the target before pymeshlab: on the
# sweep's closed models, 36% less time and the same median max distance (at 4 times: 1.67% -> 1.74%)
PAPER_PREREDUCE = 8

# The plan of ``auto`` (:func:`plan`): its tests in this order, each with its threshold and the
# evidence for it. A measurement is made only where the tests before it let the paper's start go
# first; a test that holds puts the envelope first.
#
# 1. The model's faces: decimating the model costs more than the envelope, whose cost follows the
#    shell's area, not the model's faces. 400k with the first envelope (4d0d7d9), 100k once the
#    shell was made at the cage's scale (5ec93bc); no crossover is recorded (the models of
#    docs/benchmarks/large, 1M faces and more, start from the envelope).
ENVELOPE_FIRST_FACES = 100_000
# 2. Roughness, the share of edge length folded inwards (:func:`warpcage.roughness.folded_fraction`):
#    at most 0.16 on the clean shared models and pymeshlab's samples (a cow 0.16, a bunny 0.10, CAD
#    parts 0.01), at least 0.23 with Gaussian noise of 0.2% of the diagonal added (a6a9d7a).
ROUGH_FOLDS = 0.2
# 3. Thinness, the share of the area thinner than a part of the cage's edge length
#    (:func:`warpcage.thickness.thin_fraction`): the paper's offset is about a third of the cage's
#    edge length and loses parts thinner than a quarter of it (5ec93bc). The area was 5% when set
#    (5ec93bc) and is 1% since 10e9bc7; neither commit names the models behind it.
THIN_EDGE_FRACTION = 0.25
THIN_AREA = 0.01
# 4. The cage's target: the preview is made for targets of at least this many faces; below, the
#    paper's small cages cross the model on 7-30% of their faces (they lose most features) and step
#    3 still repairs them (spot, hand, three_holes at 100-150 vertices; b66e670).
PREVIEW_FACES = 500
# 5. The share of the faces of a quick preview of the paper's start that cross the model
#    (:func:`warpcage.preview.offset_crossing_fraction`): on 17 closed models, those whose paper's
#    start failed crossed on 7-29%, those that passed on 6% at most (two within 1%: the evidence is a
#    likelihood, and the envelope after it makes a valid cage either way; 16cb0b2, docs/performance.md).
PREVIEW_CROSSING = 0.06


@dataclass
class Plan:
    """The starts to try, in order, why that order, and what was measured for it (the report's
    ``plan``: ``starts``, ``reason``, ``measurements``)."""

    starts: list[str]
    reason: str
    measurements: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"starts": list(self.starts), "reason": self.reason,
                "measurements": {k: None if v is None else round(v, 4) for k, v in self.measurements.items()}}


@dataclass
class Evidence:
    """What :func:`plan` measures of one model, by name (``evidence("thin_fraction")``): the model
    (on the device and on the host, in the unit frame), its area, the cage's size asked for
    (``vertices`` or ``faces``) and step 2's weights. ``"target_faces"`` is the paper's start's
    target, counted from the model's Euler characteristic where the size is in vertices."""

    model: DeviceMesh
    V: np.ndarray
    F: np.ndarray
    area: float
    vertices: int | None
    faces: int | None
    weights: object

    def __call__(self, name: str) -> float | int | None:
        if name == "target_faces":
            return target_faces(self.F, self.vertices, self.faces)
        if name == "folded_fraction":
            return folded_fraction(self.V, self.F)
        if name == "thin_fraction":
            edge = cage_edge_length(self.area, cage_size(self.vertices, self.faces))
            return thin_fraction(self.model, self.V, self.F, THIN_EDGE_FRACTION * edge)
        if name == "preview_crossing":
            return offset_crossing_fraction(self.model, self.V, self.F, self("target_faces"), self.weights)
        raise KeyError(name)


def cage_size(vertices: int | None, faces: int | None) -> int:
    """The cage's size in vertices: the vertex target, else half the face target (at least 4)."""
    return vertices if vertices is not None else max(int(faces) // 2, 4)


def plan(strategy: str, closed: bool, flat: bool, components: int, faces: int, measure=None,
         given: bool = False) -> Plan:
    """The starts to try, in order, for a model with these properties, and why.

    ``auto`` tries the paper's start only where it can work (one closed, non-flat component) and
    where it is not the costlier or the likely failing one (the numbered tests above this function,
    in their order, each measured by ``measure(name)`` only where the ones before it passed), then
    the envelope in each of its tries, then the hull. ``measure`` is an :class:`Evidence`, or any
    callable from ``"folded_fraction"``, ``"thin_fraction"``, ``"target_faces"`` and
    ``"preview_crossing"`` to a number or None (None: nothing measured). A named
    strategy is tried alone (the envelope in each of its tries), and a cage given (``given``) is the
    only start.
    """
    if given:
        return Plan(["given"], "an initial cage was given")
    if strategy not in STRATEGIES:
        raise InputError(f"unknown strategy '{strategy}': use one of {', '.join(STRATEGIES)}")
    envelopes = ["envelope"] * len(ENVELOPE_TRIES)
    if strategy != "auto":
        return Plan(envelopes if strategy == "envelope" else [strategy], f"strategy '{strategy}' asked for")
    cannot = [why for why, holds in (("open", not closed), ("flat", flat), (f"{components} components", components > 1))
              if holds]
    if cannot:
        return Plan(envelopes + ["hull"], f"the paper's start cannot work: the model is {', '.join(cannot)}")
    measured = {}
    why = _envelope_first(faces, measure, measured)
    if why is not None:
        return Plan(envelopes[:1] + ["paper"] + envelopes[1:] + ["hull"], f"envelope first: {why}", measured)
    if measure is None:
        why = "nothing measured"
    elif "preview_crossing" not in measured:
        why = f"nothing against it (no preview below {PREVIEW_FACES} target faces)"
    else:
        why = "nothing against it"
    return Plan(["paper"] + envelopes + ["hull"], f"paper first: {why}", measured)


def _envelope_first(faces: int, measure, measured: dict) -> str | None:
    """Why the envelope goes before the paper's start (None: it does not), by the plan's tests in
    their order; what each measured goes into ``measured``."""
    if faces > ENVELOPE_FIRST_FACES:
        return f"{faces} model faces, more than {ENVELOPE_FIRST_FACES}"
    if measure is None:
        return None
    folds = measured["folded_fraction"] = measure("folded_fraction")
    if folds > ROUGH_FOLDS:
        return f"rough, {folds:.4f} of its edge length folds inwards (more than {ROUGH_FOLDS})"
    thin = measured["thin_fraction"] = measure("thin_fraction")
    if thin > THIN_AREA:
        return f"thin against the cage's edges on {thin:.4f} of its area (more than {THIN_AREA})"
    target = measured["target_faces"] = measure("target_faces")
    if target < PREVIEW_FACES:
        return None
    crossing = measured["preview_crossing"] = measure("preview_crossing")
    if crossing is not None and crossing > PREVIEW_CROSSING:
        return f"{crossing:.4f} of the preview's faces cross the model (more than {PREVIEW_CROSSING})"
    return None


def paper_start(model_V, model_F, vertices, faces, decimator: str = "pymeshlab") -> tuple[np.ndarray, np.ndarray, dict]:
    """The model decimated to the target (or the model itself when it is not larger); a model of
    more than ``PAPER_PREREDUCE`` times the target's faces is first pre-reduced to that many by
    fast-simplification (:func:`warpcage.decimate.prereduced`), then pymeshlab collapses the rest.

    Returns ``(V, F, record)``; ``record["usable"]`` is false when the result is not a closed
    manifold, or more than ``MAX_TANGLED`` of its faces cross other faces (then steps 2-3 cannot
    make a cage of it); ``record["decimator"]`` names the quadric edge collapse that made it
    (``decimator``, :func:`warpcage.decimate.decimate`).
    """
    target = target_faces(model_F, vertices, faces)
    record = {"target_faces": target}
    if target >= len(model_F):  # decimation is optional in the method
        V, F = model_V, model_F
        record["source"] = "the model itself (target not below its size)"
    else:
        V, F = decimate(model_V, model_F, target, prereduce=PAPER_PREREDUCE, decimator=decimator, record=record)
        record["source"] = "quadric edge collapse of the model"
    record["usable"] = is_closed_manifold(F, len(V))
    if record["usable"]:  # a decimated model that crosses itself all over is no start (high-genus CAD)
        record["tangled_faces"] = _tangled(V, F)
        record["usable"] = record["tangled_faces"] <= MAX_TANGLED * len(F)
        if not record["usable"]:
            record["why_not"] = f"the decimated model crosses itself ({record['tangled_faces']} faces)"
    return V, F, record


ENVELOPE_TRIES = ((1.0, None), (1.0, True), (2.0, None))  # (clearance factor, decimate for shape) per try


@dataclass
class Shell:
    """An envelope's shell as the start keeps it for the tries at its clearance: the shell ``(V, F)``
    and its ``record``, the face ``target`` its first try decimated to (None: not closed), its
    Euler characteristic ``chi``, and its pre-reduction ``reduced`` with that one's record ``pre``."""

    V: np.ndarray
    F: np.ndarray
    record: dict
    target: int | None
    chi: int | None
    reduced: tuple
    pre: dict


def envelope_start(model, model_V, model_F, vertices, faces, attempt: int = 0, shells: dict | None = None,
                   decimator: str = "pymeshlab", area: float | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """The envelope of the model, decimated to the target, as the ``attempt``-th try of
    ``ENVELOPE_TRIES`` has it: the usual shell, decimated for fidelity (or for shape, where that
    crosses itself less or leaves fewer slivers), its slivers repaired; the same shell decimated
    for shape; a shell at twice the clearance. ``shells`` (a dict kept by the caller for one run)
    keeps each shell and its pre-reduction for the tries after, which use the same clearance.
    ``decimator`` is the quadric edge collapse (:func:`warpcage.decimate.decimate`), named in
    ``record["decimator"]``; ``area`` the model's area where known. Returns ``(V, F, record)``."""
    widen, for_shape = ENVELOPE_TRIES[min(attempt, len(ENVELOPE_TRIES) - 1)]
    size = cage_size(vertices, faces)
    shells = {} if shells is None else shells
    if widen not in shells:
        tic = time.perf_counter()
        shell_V, shell_F, made = envelope(model, model_V, model_F, size, widen, area=area)
        made["seconds"] = time.perf_counter() - tic
        chi = euler_characteristic(shell_F, closed=True) if made["closed"] else None
        first = target_faces(shell_F, vertices, faces, chi=chi) if made["closed"] else None
        pre = {}
        reduced = prereduced(shell_V, shell_F, first, record=pre) if made["closed"] else (shell_V, shell_F)
        shells[widen] = Shell(shell_V, shell_F, made, first, chi, reduced, pre)
        record = {"envelope": made}
    else:  # made by an earlier try: no time spent on it now
        record = {"envelope": {**shells[widen].record, "seconds": 0.0, "made_by_an_earlier_try": True}}
    shell = shells[widen]
    record.update(source="quadric edge collapse of the envelope", clearance=shell.record["clearance"])
    if shell.target is None:  # not closed
        record["usable"] = False
        return shell.V, shell.F, record
    # a later try may ask for fewer faces (a resized start): the pre-reduction, to a multiple of the first target, holds
    target = min(shell.target, target_faces(shell.F, vertices, faces, chi=shell.chi))
    record["target_faces"] = target
    if for_shape is None:
        V, F, record["decimated_for_shape"] = _least_flawed(shell, target, decimator, record)
    else:
        V, F = decimate(*shell.reduced, target, shapely=True, decimator=decimator, record=record)
        record["decimated_for_shape"] = True
    record["usable"] = is_closed_manifold(F, len(V))
    return V, F, record


def _least_flawed(shell: Shell, target: int, decimator: str, record: dict) -> tuple[np.ndarray, np.ndarray, bool]:
    """The ``shell`` decimated for fidelity; for shape where that has fewer flaws (thin CAD plates
    and thin shells); from the pre-reduction
    by halvings where the one redone around its pinches leaves faces crossing others (pymeshlab's
    collapse of the kept faces in a narrow gap can fold the gap's two sides into each other), and
    then the later tries at this clearance start from that one too. Returns ``(V, F, for_shape)``;
    ``record["decimator"]`` names the collapse of the one returned (``decimator``, where it could;
    None where the shell was not above the target)."""
    reduced = shell.reduced
    made = {}
    flaws, V, F = _flaws(*decimate(*reduced, target, decimator=decimator, record=made))
    for_shape, used = False, made.get("decimator")
    if any(flaws):
        shaped_flaws, shaped_V, shaped_F = _flaws(*decimate(*reduced, target, shapely=True, decimator=decimator,
                                                            record=made))
        if shaped_flaws < flaws and is_closed_manifold(shaped_F, len(shaped_V)):
            flaws, V, F, for_shape, used = shaped_flaws, shaped_V, shaped_F, True, made.get("decimator")
    if flaws[0] and shell.pre.get("kept_faces"):
        plain = prereduced(shell.V, shell.F, target, around_pinches=False)
        plain_flaws, plain_V, plain_F = _flaws(*decimate(*plain, target, decimator=decimator, record=made))
        if plain_flaws < flaws and is_closed_manifold(plain_F, len(plain_V)):
            V, F, for_shape, used = plain_V, plain_F, False, made.get("decimator")
            shell.reduced = plain
    record["decimator"] = used
    return V, F, for_shape


def _flaws(V: np.ndarray, F: np.ndarray) -> tuple[tuple[int, int], np.ndarray, np.ndarray]:
    """What makes a decimated shell a poor start, worst first: faces crossing other faces (the two
    sides of a thin part folded into each other, which steps 2-3 rarely undo) and the slivers that
    the sliver repair (:func:`warpcage.flips.remove_slivers`) leaves; and the shell with that repair
    made (``(V, F)`` itself where it has no sliver), so that it is not made twice."""
    tangled = _tangled(V, F)
    if (smallest_angles(V, F) < 2.0 * MIN_ANGLE_DEGREES).any():
        V, F, _ = remove_slivers(V, F)
    return (tangled, _slivers(V, F)), V, F


def _tangled(V: np.ndarray, F: np.ndarray) -> int:
    """Faces that cross another face of the mesh."""
    return int((self_hits(V, F, np.arange(len(F))) >= 0).sum())


def _slivers(V: np.ndarray, F: np.ndarray) -> int:
    """Faces with an angle under twice the minimum a valid cage allows."""
    return int((smallest_angles(V, F) < 2.0 * MIN_ANGLE_DEGREES).sum())
