"""A cheap preview of the paper's start: evidence ``auto`` plans its starts on.

The paper's start fails where the offset of the decimated model crosses the model in more places
than step 3 can repair (fine features lost by the decimation: a statue's wings and fingers, a
horse's legs at a small cage), and then a whole attempt (pymeshlab's decimation, step 2, step 3
until it stops making progress) is paid for nothing before the envelope. Its first cost, though,
can be had for a tenth: the model collapsed by fast-simplification to the target (no topology guard,
an order of magnitude faster than pymeshlab's collapse), offset by step 2 with the run's weights,
and the share of its faces that cross the model counted in one BVH pass. That share follows the one
of pymeshlab's decimation closely (on 17 closed models, within 0.02), and above
``warpcage.starts.PREVIEW_CROSSING`` the paper's start is tried after the envelope, not before.
"""

from __future__ import annotations

import numpy as np

from .decimate import PREREDUCE_SIZE, fast_collapse
from .device import DeviceMesh
from .geometry import unit_frame
from .offset import offset_cage
from .queries import faces_hitting


def offset_crossing_fraction(model: DeviceMesh, V: np.ndarray, F: np.ndarray, target_faces: int,
                             weights) -> float | None:
    """The share of the faces of the model's quick decimation, offset by step 2, that cross the model.

    Parameters
    ----------
    model : DeviceMesh of ``(V, F)``
    V : (n, 3) float array
    F : (m, 3) int array, one closed, manifold component
    target_faces : int, the paper's start's target
    weights : step 2's weights (a preset name or four numbers)

    Returns
    -------
    float in [0, 1], or None where fast-simplification is not installed or its collapse is not a
    closed manifold (no evidence either way)
    """
    if target_faces < len(F):
        centre, scale = unit_frame(V, PREREDUCE_SIZE)  # the frame the pre-reduction collapses in
        collapsed = fast_collapse((V - centre) / scale, F, int(target_faces))
        if collapsed is None:
            return None
        V, F = collapsed[0] * scale + centre, collapsed[1]
    offset_V, _, _ = offset_cage(V, F, weights, device=model.device)
    return float((faces_hitting(model, offset_V, F) >= 0).mean())
