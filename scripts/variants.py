"""Harder variants of a mesh, made in code: the categories real inputs fall into.

Each function takes ``(V, F)`` and returns a new ``(V, F)``; ``VARIANTS`` names them. Used by the
sweep (``scripts/envelope_sweep.py``) to test the method beyond the shared models.
"""

from __future__ import annotations

import numpy as np


def _drop_unreferenced(V, F):
    used, F = np.unique(F, return_inverse=True)
    return V[used], F.reshape(-1, 3)


def holes(V, F, count=6, fraction=0.02, seed=0):
    """Open: ``count`` holes, each removing the faces nearest a random face (``fraction`` of all)."""
    rng = np.random.default_rng(seed)
    centroid = V[F].mean(axis=1)
    keep = np.ones(len(F), dtype=bool)
    for f in rng.choice(len(F), size=count, replace=False):
        d = np.linalg.norm(centroid - centroid[f], axis=1)
        keep[np.argsort(d)[: max(1, int(fraction * len(F)))]] = False
    return _drop_unreferenced(V, F[keep])


def half(V, F):
    """Open: the half of the model below the middle of its longest axis (a cut scan)."""
    axis = int(np.argmax(np.ptp(V, axis=0)))
    middle = 0.5 * (V[:, axis].min() + V[:, axis].max())
    return _drop_unreferenced(V, F[V[F][:, :, axis].mean(axis=1) < middle])


def overlapping_copy(V, F):
    """Multi-part and self-intersecting: the model plus a copy shifted by a third of its size."""
    shift = np.ptp(V, axis=0) * np.array([0.33, 0.12, 0.05])
    return np.concatenate([V, V + shift]), np.concatenate([F, F + len(V)])


def flattened(V, F):
    """Nearly flat: the model squashed to 2% of its size along its shortest axis."""
    axis = int(np.argmin(np.ptp(V, axis=0)))
    V = V.copy()
    V[:, axis] = V[:, axis].min() + 0.02 * (V[:, axis] - V[:, axis].min())
    return V, F


def noisy(V, F, amplitude=0.002, seed=0):
    """Raw scan: every vertex moved by Gaussian noise of ``amplitude`` of the diagonal."""
    rng = np.random.default_rng(seed)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    return V + rng.normal(scale=amplitude * diag, size=V.shape), F


VARIANTS = {"holes": holes, "half": half, "overlap": overlapping_copy, "flat": flattened, "noise": noisy}
