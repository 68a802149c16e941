"""How thin the model is against the cage: the evidence ``auto`` plans its starts on.

The paper's start offsets the decimated model by about a third of the cage's edge length; where the
model is much thinner than the cage's edges (flat and sheet-like parts, thin CAD plates), the
decimated model loses those parts and step 3 cannot win them back, and a whole attempt is paid for
nothing. Rays cast inwards from a sample of faces measure the thickness there
(:func:`warpcage.kernels.thickness.inward_thickness`): a few thousand ray casts, milliseconds.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .device import DeviceMesh
from .geometry import bbox_diagonal, face_cross
from .kernels.thickness import inward_thickness
from .launch import launch_rows
from .transfers import download, upload_together

MAX_SAMPLES = 4096  # faces sampled, evenly spread over the face list


def thin_fraction(model: DeviceMesh, V: np.ndarray, F: np.ndarray, length: float) -> float:
    """The share of the model's area (estimated on a sample of faces) where it is thinner than ``length``.

    Parameters
    ----------
    model : DeviceMesh of ``(V, F)``; its float32 BVH answers the rays
    V : (n, 3) float array
    F : (m, 3) int array, outward
    length : float, in the model's units

    Returns
    -------
    float in [0, 1]
    """
    if len(F) == 0:
        return 0.0
    sample = np.unique(np.linspace(0, len(F) - 1, min(len(F), MAX_SAMPLES)).astype(np.int64))
    A, B, C = (V[F[sample, k]] for k in range(3))
    cross = face_cross(V, F[sample])
    twice_area = np.linalg.norm(cross, axis=1)
    keep = twice_area > 0
    if not keep.any():
        return 0.0
    centroids = ((A + B + C) / 3.0)[keep]
    normals = cross[keep] / twice_area[keep, None]
    device = model.device
    points, directions = upload_together([(centroids, wp.vec3), (normals, wp.vec3)], device)
    thickness = wp.empty(len(centroids), dtype=float, device=device)
    extent = bbox_diagonal(V)
    launch_rows(inward_thickness, len(centroids), [model.view, points, directions, extent], [thickness],
                rows=("points", "normals", "out_thickness"), device=device, min_rows=512)
    weights = twice_area[keep]
    return float(weights[download(thickness) < length].sum() / weights.sum())
