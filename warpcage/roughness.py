"""How rough the model's surface is: the second piece of evidence ``auto`` plans its starts on.

The paper's start offsets the decimated model by a small distance, about what the cage's faces
bend; a raw scan's noise stands out of a decimated surface by its own amplitude, so on a noisy
model the offset cage is crossed in many places and step 3 often ends without a cage: a whole
attempt paid for nothing before the envelope, which does not mind noise. Noise shows in the
model's own creases: on a smooth surface, at any resolution, few edges fold inwards by much (the
concave creases of a face or a hand); on a noisy one, about half of all edges fold inwards, each
by the angle the noise tilts a face. :func:`folded_fraction` measures the share of edge length
folded inwards by more than ``FOLD_DEGREES``: numpy over the edges, milliseconds.

Measured on the shared models and the scanner samples of pymeshlab: at most 0.16 on clean models
(a 5800-face cow: 0.16, a bunny: 0.10, CAD parts: 0.01), at least 0.23 with Gaussian noise of 0.2%
of the diagonal added to any of them.
"""

from __future__ import annotations

import numpy as np

from .geometry import unit_normals
from .topology import paired_edges

FOLD_DEGREES = 10.0  # an edge folds when its faces' normals differ by more than this, inwards
MAX_EDGES = 8192  # the share is measured on this many edges at most, evenly spread over the vertices' order


def folded_fraction(V: np.ndarray, F: np.ndarray) -> float:
    """The share of the model's edge length on edges that fold inwards by more than ``FOLD_DEGREES``.

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array, outward; an edge counts where exactly two faces hold it, once each way

    Returns
    -------
    float in [0, 1]; 0 for a mesh without such edges
    """
    F = np.asarray(F, dtype=np.int64)
    if len(F) == 0:
        return 0.0
    f, g, a, b = paired_edges(F, len(V))
    if len(a) == 0:
        return 0.0
    if len(a) > MAX_EDGES:  # a share: a sample of edges tells it (to about 0.005 at 8192)
        sample = np.linspace(0, len(a) - 1, MAX_EDGES).astype(np.int64)
        f, g, a, b = f[sample], g[sample], a[sample], b[sample]
    normal_f, normal_g = unit_normals(V, F[f]), unit_normals(V, F[g])
    apart = np.einsum("ij,ij->i", normal_f, normal_g) < np.cos(np.radians(FOLD_DEGREES))
    third = F[g].sum(axis=1) - a - b  # the corner of g off the edge
    inwards = np.einsum("ij,ij->i", V[third] - V[a], normal_f) > 0.0  # above f's plane: a concave fold
    length = np.linalg.norm(V[b] - V[a], axis=1)
    total = length.sum()
    return float(length[apart & inwards].sum() / total) if total > 0 else 0.0

