"""Step 5: a valid cage shrunk onto the model as far as its size allows, a cage throughout.

Steps 2-4 leave every vertex at about the paper's distance from the model (its offset, or the
envelope's pull to that distance). That distance is the weights' meaning, but a cage of that size
can stand much nearer: the model's points furthest from the cage are those under its faces, which
the paper's distance lifts off with the vertices. Here every vertex moves in at once towards a
smaller aim, ``HUG_AIM`` times the paper's distance above the model for tight weights (loose
weights are pulled in to the paper's distance only, :func:`hug_share`, and stand further out), or the
user's clearance where that is larger:

1. the pull of :func:`warpcage.tighten.pull_together`, ``HUG_ROUNDS`` rounds: each vertex goes in
   along the cage's normal, by sphere tracing, to the furthest of ``HUG_STEPS`` positions at which
   its star meets neither the model nor the cage and makes no sliver, and no nearer the model than
   the clearance; the faces moved together are tested again, exactly, and moves that fail go back;
2. the faces over model points still far from the cage are split and their new vertex pulled in
   (:func:`warpcage.deepen.deepen_envelope`, with the hug's aim), a few per round, ``HUG_DEEPEN_ROUNDS``
   rounds at most;
3. one more round of the pull, for the vertices around the splits;
4. without a clearance, the edges over the furthest model points turned to the other diagonal of
   their two faces where that lies nearer them (:func:`warpcage.hug_flips.flip_nearer`);
5. with a clearance asked for, the vertices nearer the model than it, and the corners of the faces
   nearer than it to a model vertex, are pushed out along their normals (:func:`keep_clearance`):
   steps 2-3 leave a cage just clear of the model, nearer than any margin.

Every state is checked as it is made, but a move is checked where it ends, not on its way: the
pipeline verifies the result exactly, and takes the cage as it was before this step where the
hugged one fails (``report.tighten["hug"]["taken_back"]``).

On the shared models at 1000 faces this took the max model-to-cage distance from 1.6-2.3% of the
diagonal to 0.8-1.3%, and the mean to less than half (``docs/benchmarks/tightness``).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .deepen import deepen_envelope
from .device import DeviceCage, DeviceMesh, device_cage
from .geometry import vertex_normals
from .hug_flips import flip_nearer
from .offset import WEIGHT_PRESETS
from .queries import nearest_face_points, nearest_on
from .tighten import ENVELOPE_AIM, move_together, pull_together
from .topology import vertex_face_csr

FACE_SLACK = 1.1  # the splits keep the cage within this many times the faces asked for ...
MIN_SPLIT_GROWTH = 0.06  # ... or, where step 3 has grown it past that, add at most this share of its faces
HUG_AIM = 0.25  # vertices are pulled in to this part of the paper's distance above the model
HUG_ROUNDS = 2  # rounds of the pull before the splits (each moves the vertices its neighbours held back)
HUG_STEPS = 6  # positions tried on each vertex's way in
HUG_LAST_ROUNDS = 1  # rounds of the pull after the splits
HUG_DEEPEN_ROUNDS = 8  # rounds of splits at most (the envelope's deepening makes 3): a CAD part at 2500 faces
# went from 0.89% to 0.54% of the diagonal with 8, its far points under flat faces a few at a time
CLEARANCE_ROUNDS = 6  # rounds of pushing out the parts of the cage nearer the model than the clearance
CLEARANCE_MARGIN = 1.02  # ... each pushed out to this many times the clearance


def hug_share(weights) -> float:
    """The part of the paper's distance the hug aims at, for face-point ``weights``: ``HUG_AIM`` for
    the tight preset, the whole distance for the loose one (its cage is pulled in to the paper's
    distance, not below), and in between by the centroid's weight ``w3`` (0.25 tight, 0.95 loose)."""
    tight, loose = WEIGHT_PRESETS["tight"][2], WEIGHT_PRESETS["loose"][2]
    t = min(max((float(weights[2]) - tight) / (loose - tight), 0.0), 1.0)
    return HUG_AIM + (1.0 - HUG_AIM) * t


def hug_aim(paper_distance: float, clearance: float | None, weights=WEIGHT_PRESETS["tight"]) -> float:
    """How far above the model the hug puts the vertices: :func:`hug_share` of the paper's
    distance, or the clearance where that is larger."""
    return max(hug_share(weights) * float(paper_distance), float(clearance or 0.0))


def hug_cage(V, F, model: DeviceMesh, model_V: np.ndarray, paper_distance: float, clearance: float | None = None,
             max_faces: int | None = None, weights=WEIGHT_PRESETS["tight"], flips: bool = True):
    """Shrink the valid cage ``(V, F)`` onto the model (see the module's text).

    Parameters
    ----------
    V : (n, 3) float array, or ``wp.array`` of ``wp.vec3d`` on the model's device
    F : (m, 3) int array, or ``wp.array`` of ``wp.vec3i``
    model : DeviceMesh of the model; ``model_V`` its vertices on the host
    paper_distance : float, the paper's offset distance (the median of step 2's ``|v - v_a|``)
    clearance : float, optional
        The least distance a vertex keeps from the model (the collision margin asked for).
    max_faces : int, optional
        The splits stop short of this many faces (the asked size's ``FACE_SLACK``), or of
        ``MIN_SPLIT_GROWTH`` more than the cage has, whichever is more: a cage that step 3 grew
        past the budget still gets the splits over its furthest model points.
    weights : the run's face-point weights (:func:`hug_share`)
    flips : bool; step 4 of the module's text (made only where no clearance is asked for)

    Returns
    -------
    V : (n', 3) float64 array, or ``wp.array`` of ``wp.vec3d`` when ``V`` was one
    F : (m', 3) int64 array, or ``wp.array`` of ``wp.vec3i``
    record : dict: ``aim``, ``clearance``, ``moved`` (moves made), ``splits`` (the splits kept),
        ``flips`` (the edge flips made) and ``faces_before`` / ``faces_after``
    """
    aim = hug_aim(paper_distance, clearance, weights)
    touch = None if clearance is None else float(clearance)
    cage = device_cage(V, F, model.device)
    faces_before = len(cage.F)
    cage, moved = pull_together(cage, model, aim, np.arange(len(cage.V)), rounds=HUG_ROUNDS, steps=HUG_STEPS,
                                touch=touch)
    if max_faces is not None:
        max_faces = max(int(max_faces), int((1.0 + MIN_SPLIT_GROWTH) * faces_before))
    cV, cF, deepened = deepen_envelope(cage.V, cage.F, model, model_V, aim / ENVELOPE_AIM, touch=touch,
                                       max_faces=max_faces, rounds=HUG_DEEPEN_ROUNDS)
    if deepened["kept"]:
        cage, more = pull_together(device_cage(cV, cF, model.device), model, aim, np.arange(len(cV)),
                                   rounds=HUG_LAST_ROUNDS, steps=HUG_STEPS, touch=touch)
        moved += more
    flipped = 0
    if flips and clearance is None:  # the flips' tests are for meeting the model, not for keeping a margin from it
        cage, flipped = flip_nearer(cage, model, model_V)
    record = {"aim": aim, "clearance": clearance, "moved": int(moved), "splits": int(deepened["kept"]),
              "flips": int(flipped), "faces_before": int(faces_before), "faces_after": int(len(cage.F))}
    if clearance is not None:
        cage, record["pushed_out"] = keep_clearance(cage, model, model_V, float(clearance))
    if isinstance(V, wp.array):
        return cage.points, cage.tris, record
    return cage.V, cage.F, record


def keep_clearance(cage: DeviceCage, model: DeviceMesh, model_V: np.ndarray,
                   clearance: float) -> tuple[DeviceCage, int]:
    """Push the parts of a valid cage nearer the model than ``clearance`` out along the cage's
    vertex normals, ``CLEARANCE_ROUNDS`` rounds at most: the vertices nearer than it, and the corners
    of the cage face nearest each model vertex nearer than it, each by what it lacks (to
    ``CLEARANCE_MARGIN`` times the clearance). The moves are checked as the pull's are
    (:func:`warpcage.tighten.move_together`: no face meets the model or the cage or becomes a sliver;
    a move that would goes back half its way). Returns the cage and the moves made."""
    moves = 0
    model_V = np.asarray(model_V, dtype=np.float64)
    goal = CLEARANCE_MARGIN * clearance
    for _ in range(CLEARANCE_ROUNDS):
        lacking = np.zeros(len(cage.V))
        nearest = nearest_on(model, cage.V, with_sign=False, normals=False)[0]
        np.maximum.at(lacking, np.arange(len(cage.V)), goal - np.linalg.norm(cage.V - nearest, axis=1))
        face, on_cage = nearest_face_points(cage, model.points)
        short = goal - np.linalg.norm(model_V - on_cage, axis=1)
        near = short > goal - clearance
        np.maximum.at(lacking, cage.F[face[near]].reshape(-1), np.repeat(short[near], 3))
        vertices = np.flatnonzero(lacking > goal - clearance)
        if len(vertices) == 0:
            break
        normals = vertex_normals(cage.V, cage.F)[vertices]
        positions = cage.V[vertices] + lacking[vertices, None] * normals
        made, cage = move_together(cage, model, vertices, positions, vertex_face_csr(cage.F, len(cage.V)))
        moves += made
        if made == 0:
            break
    return cage, moves
