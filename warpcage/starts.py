"""Initial cages (step 1), one function per start, and the order in which ``auto`` tries them.

- ``paper``: quadric edge collapse of the model itself (Toth and Kunkli). It needs a model that
  decimates to a closed manifold around it: one closed, manifold, non-flat component.
- ``envelope``: a closed shell around the model at a clearance set by the cage size
  (:mod:`warpcage.envelope`), decimated the same way. It works on any triangle set; its cost
  follows the shell's area, not the model's face count. It is tried twice: the second time at
  twice the clearance, which closes the small tunnels and gaps (raw scans, thin CAD plates) that
  a small cage cannot follow.
- ``hull``: the shrink-wrapped convex hull (:mod:`warpcage.shrinkwrap`), the last resort; it
  ignores the weights, and is made valid by construction rather than by steps 2-3.
"""

from __future__ import annotations

import time

import numpy as np

from .decimate import decimate, target_faces
from .envelope import envelope
from .flips import min_angles, remove_slivers
from .kernels.quality import MIN_ANGLE_DEGREES
from .mesh import InputError
from .queries import self_hits
from .topology import is_closed_manifold

STRATEGIES = ("auto", "paper", "envelope", "hull")
MAX_TANGLED = 0.05  # a decimated model with more of its faces crossing others is not a usable start
ENVELOPE_FIRST_FACES = 400_000  # above this many model faces decimating the model costs more than the envelope


def plan(strategy: str, closed: bool, flat: bool, components: int, faces: int) -> list[str]:
    """The starts to try, in order, for a model with these properties.

    ``auto`` tries the paper's start only where it can work (one closed, non-flat component) and
    where it is not the costlier one (large models go to the envelope first), then the envelope,
    then the hull. A named strategy is tried alone (the envelope at both clearances).
    """
    if strategy not in STRATEGIES:
        raise InputError(f"unknown strategy '{strategy}': use one of {', '.join(STRATEGIES)}")
    if strategy != "auto":
        return ["envelope", "envelope"] if strategy == "envelope" else [strategy]
    if not closed or flat or components > 1:
        return ["envelope", "envelope", "hull"]
    if faces > ENVELOPE_FIRST_FACES:
        return ["envelope", "paper", "envelope", "hull"]
    return ["paper", "envelope", "envelope", "hull"]


def paper_start(model_V, model_F, vertices, faces) -> tuple[np.ndarray, np.ndarray, dict]:
    """The model decimated to the target (or the model itself when it is not larger).

    Returns ``(V, F, record)``; ``record["usable"]`` is false when the result is not a closed
    manifold, or more than ``MAX_TANGLED`` of its faces cross other faces (then steps 2-3 cannot
    make a cage of it).
    """
    target = target_faces(model_F, vertices, faces)
    record = {"target_faces": target}
    if target >= len(model_F):  # decimation is optional in the method
        V, F = model_V, model_F
        record["source"] = "the model itself (target not below its size)"
    else:
        V, F = decimate(model_V, model_F, target)
        record["source"] = "quadric edge collapse of the model"
    record["usable"] = is_closed_manifold(F, len(V))
    if record["usable"]:  # a decimated model that crosses itself all over is no start (high-genus CAD)
        record["tangled_faces"] = int((self_hits(V, F, np.arange(len(F))) >= 0).sum())
        record["usable"] = record["tangled_faces"] <= MAX_TANGLED * len(F)
        if not record["usable"]:
            record["why_not"] = f"the decimated model crosses itself ({record['tangled_faces']} faces)"
    return V, F, record


def envelope_start(model, model_V, model_F, vertices, faces, widen: float = 1.0) -> tuple[np.ndarray, np.ndarray, dict]:
    """The envelope of the model (at ``widen`` times the usual clearance), decimated to the target.
    Returns ``(V, F, record)``."""
    size = vertices if vertices is not None else max(int(faces) // 2, 4)
    tic = time.perf_counter()
    V, F, shell = envelope(model, model_V, model_F, size, widen)
    shell["seconds"] = time.perf_counter() - tic
    record = {"source": "quadric edge collapse of the envelope", "envelope": shell,
              "clearance": shell["clearance"]}
    if not shell["closed"]:
        record["usable"] = False
        return V, F, record
    target = target_faces(F, vertices, faces)
    record["target_faces"] = target
    shell_V, shell_F = V, F
    V, F = decimate(shell_V, shell_F, target)
    slivers = _slivers(V, F)
    if slivers:  # thin CAD plates: decimate again for shape, keep the one with fewer slivers left
        shaped_V, shaped_F = decimate(shell_V, shell_F, target, shapely=True)
        if _slivers(shaped_V, shaped_F) < slivers and is_closed_manifold(shaped_F, len(shaped_V)):
            V, F = shaped_V, shaped_F
            record["decimated_for_shape"] = True
    record["usable"] = is_closed_manifold(F, len(V))
    return V, F, record


def _slivers(V: np.ndarray, F: np.ndarray) -> int:
    """Faces with an angle under twice the minimum a valid cage allows, once the sliver repair
    before step 3 (:func:`warpcage.flips.remove_slivers`) has done what it can."""
    V, F, _ = remove_slivers(V, F)
    return int((min_angles(V, F) < 2.0 * MIN_ANGLE_DEGREES).sum())
