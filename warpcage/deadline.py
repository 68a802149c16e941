"""The run's time limit inside an attempt: where it is found spent, and the verdict on a cage left
unverified because of it.

:func:`warpcage.generate_cage` checks the limit at the boundaries of its stages (after the start, before
step 2, before step 4, before the envelope's pull, before its deepening, before the second sliver
repair, before verification).
Step 3 checks it at every iteration, the hull's shrinking at every round; the start itself (the
decimation, the envelope's grid) and the verification run to their end once begun. An attempt
that finds the limit spent stops there: its cage is not verified, so it is not valid. The hull,
whose shrinking is given what is left of the limit, is verified however long that took.
"""

from __future__ import annotations

import numpy as np

from .resolve import Stop, StopKind
from .verify import Verification

UNVERIFIED_RANK = 2**31  # an unverified cage counts as having this many problems: any verified one ranks before it


def spent(limit: float | None, elapsed: float) -> bool:
    """Whether ``elapsed`` seconds have used up ``limit`` (None: no limit)."""
    return limit is not None and elapsed >= limit


def time_stop(limit: float, before: str) -> Stop:
    """The stop of an attempt that found the limit spent before the stage ``before``."""
    return Stop(StopKind.TIME, f"time limit of {limit:g} s reached before {before}")


def out_of_time_status(limit, stopped: str, strategy: str, last: bool) -> str:
    """The run's status where the time limit left its only attempt unverified, as one sentence:
    ``time limit reached: the 0.2 s ran out before step 2 of the paper start, so no cage was verified
    and no other start was tried``."""
    seconds = f"the {limit:g} s" if limit is not None else "the time"
    prefix = f"time limit of {limit:g} s reached " if limit is not None else "time limit reached "
    where = f"{stopped.removeprefix(prefix)} of" if stopped.startswith(prefix) else "in"
    others = "" if last else " and no other start was tried"
    return f"time limit reached: {seconds} ran out {where} the {strategy} start, so no cage was verified{others}"


def unverified(V: np.ndarray, F: np.ndarray, model_V: np.ndarray) -> Verification:
    """The verdict on a cage the time limit left unchecked: not valid, nothing counted."""
    counts = {"not_verified": UNVERIFIED_RANK, "model_vertices_outside": -1}
    none = np.zeros(0, dtype=np.int64)
    details = {"intersecting_faces": none, "self_intersecting_faces": none, "outside_vertices": none,
               "winding_method": "not counted: time limit reached"}
    distances = {key: None for key in ("model_to_cage_max", "model_to_cage_mean", "cage_to_model_max",
                                       "cage_to_model_mean", "min_clearance", "cage_volume_ratio")}
    return Verification(False, counts, distances, {}, details)
