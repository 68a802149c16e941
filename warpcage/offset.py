"""Step 2: push every initial-cage vertex out along its normal (Toth and Kunkli, Eq. 4.2).

The distance of vertex ``v`` is ``|v - v_a|``, where ``v_a`` is the mean over its faces of the face
points ``w1 m_e1 + w2 m_e2 + w3 c + w4 v``; the weights set how loose the cage is.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .kernels.offset import offset_vertices
from .mesh import InputError
from .topology import vertex_face_csr
from .device import device_cage, moved_cage, vec3d_array, vec3i_array
from .queries import cage_self_hits
from .transfers import download, upload_together

UNTANGLE_ROUNDS = 8
MIN_OFFSET = 0.0  # of the mean edge length at the vertex; 0 is the paper's rule (0.05 made hook worse)

WEIGHT_PRESETS = {
    "tight": (0.25, 0.25, 0.25, 0.25),
    "loose": (0.02, 0.02, 0.95, 0.01),
}


def parse_weights(weights) -> tuple[float, float, float, float]:
    """Weights ``(w1, w2, w3, w4)`` from a preset name, a ``"a,b,c,d"`` string or four numbers.

    Raises
    ------
    InputError
        Unknown preset, not four numbers, negative or non-finite values, or a sum other than 1.
    """
    if isinstance(weights, str):
        if weights in WEIGHT_PRESETS:
            return WEIGHT_PRESETS[weights]
        try:
            weights = [float(x) for x in weights.split(",")]
        except ValueError:
            presets = ", ".join(WEIGHT_PRESETS)
            raise InputError(f"weights must be a preset ({presets}) or four numbers a,b,c,d; got '{weights}'") from None
    values = np.asarray(weights, dtype=np.float64).reshape(-1)
    if values.size != 4:
        raise InputError(f"weights need four numbers w1,w2,w3,w4; got {values.size}")
    if not np.all(np.isfinite(values)) or np.any(values < 0):
        raise InputError("weights must be finite and non-negative")
    if abs(values.sum() - 1.0) > 1e-6:
        raise InputError(f"weights must sum to 1; they sum to {values.sum():.6g}")
    return tuple(float(x) for x in values)


def offset_cage(V: np.ndarray, F: np.ndarray, weights=(0.25, 0.25, 0.25, 0.25),
                min_offset: float = MIN_OFFSET, device=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offset each vertex of the initial cage along its area-weighted unit normal.

    Parameters
    ----------
    V : (n, 3) float array
        Initial cage vertices.
    F : (m, 3) int array
        Initial cage faces, counter-clockwise seen from outside.
    weights : tuple of four floats
        ``(w1, w2, w3, w4)`` of the face points: edge midpoints, centroid, vertex.
    min_offset : float
        Smallest distance, as a fraction of the vertex's mean edge length (0 for the paper's rule
        exactly). Where the paper's distance vanishes (a flat, symmetric ring) the vertex would
        stay on the model.
    device : the Warp device to compute on, default the current one

    Returns
    -------
    V_out : (n, 3) float64 array, offset positions
    normals : (n, 3) float64 array, unit vertex normals
    distance : (n,) float64 array, ``|v - v_a|`` per vertex
    """
    w = parse_weights(weights)
    n = len(V)
    device = wp.get_device(device)
    offsets, incident = vertex_face_csr(np.asarray(F), n)
    offsets, incident = upload_together([(offsets, wp.int32), (incident, wp.int32)], device)
    normals = wp.empty(n, dtype=wp.vec3d, device=device)
    distance = wp.empty(n, dtype=wp.float64, device=device)
    out = wp.empty(n, dtype=wp.vec3d, device=device)
    wp.launch(
        offset_vertices,
        dim=n,
        inputs=[vec3d_array(V, device), vec3i_array(F, device), offsets, incident, wp.vec4d(*w),
                wp.float64(min_offset)],
        outputs=[normals, distance, out],
        device=device,
    )
    return download(out), download(normals), download(distance)


def untangle(V_initial: np.ndarray, V_offset: np.ndarray, F: np.ndarray, device=None) -> tuple[np.ndarray, int]:
    """Pull back the offsets of vertices whose faces intersect other cage faces.

    Normal offsets cross each other in concave creases. Halving the offset of every vertex of a
    self-intersecting face, round by round, removes those crossings while moving nothing else;
    after ``UNTANGLE_ROUNDS`` rounds the remaining ones go back to their initial positions.

    Parameters
    ----------
    V_initial : (n, 3) float array, initial cage before the offset
    V_offset : (n, 3) float array, after the offset
    F : (m, 3) int array
    device : the Warp device of the self-intersection queries, default the current one

    Returns
    -------
    V : (n, 3) float64 array
    pulled_back : int, number of vertices whose offset was reduced
    """
    scale = np.ones(len(V_initial))
    cage = None
    for _ in range(UNTANGLE_ROUNDS + 1):
        V = V_initial + scale[:, None] * (V_offset - V_initial)
        # only positions change from round to round: the BVH of the first is refitted
        cage = device_cage(V, F, device) if cage is None else moved_cage(cage, V)
        tangled = cage_self_hits(cage) >= 0
        if not tangled.any():
            break
        tangled_vertices = np.unique(F[tangled].reshape(-1))
        scale[tangled_vertices] *= 0.5
    else:
        scale[tangled_vertices] = 0.0
        V = V_initial + scale[:, None] * (V_offset - V_initial)
    return V, int((scale < 1.0).sum())


def shorten_offsets(V: np.ndarray, normals: np.ndarray, distance: np.ndarray, by: float) -> np.ndarray:
    """Offset positions ``(n, 3)`` with every distance ``(n,)`` shortened by ``by`` (not below 0).

    An initial cage that already stands ``by`` away from the model (the envelope start) keeps the
    paper's distance ``|v - v_a|`` from the model rather than from itself.
    """
    return V + normals * np.maximum(distance - by, 0.0)[:, None]
