"""``generate_cage``: load -> decimate -> offset -> resolve -> tighten -> verify, and the report."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import warp as wp

from .decimate import decimate, target_faces
from .device import as_numpy_F, as_numpy_V, device_mesh, vec3d_array, vec3i_array
from .mesh import bbox_diagonal, clean_mesh, closed_cage, mesh_arrays
from .offset import offset_cage, untangle
from .options import check_options
from .report import Report
from .resolve import ResolveOptions, resolve_intersections
from .shrinkwrap import shrinkwrap_cage
from .tighten import tighten_outliers
from .verify import verify_cage

MAX_REPORTED_LOCATIONS = 200


@dataclass
class CageResult:
    """A cage and what was done to make it.

    V : (n, 3) cage vertices, float64 numpy, or ``wp.array(dtype=wp.vec3d)`` on the run's device
        when the model was given as ``wp.array``
    F : (m, 3) cage faces, int numpy, or ``wp.array(dtype=wp.vec3i)`` likewise
    valid : bool, every check of :mod:`warpcage.verify` passed
    report : Report
    """

    V: object
    F: object
    valid: bool
    report: Report

    def numpy(self) -> tuple[np.ndarray, np.ndarray]:
        """``(V, F)`` as numpy arrays, whatever they are held as."""
        return as_numpy_V(self.V), as_numpy_F(self.F).astype(np.int64)

    def __repr__(self) -> str:
        return f"CageResult({self.report.brief()})"


def generate_cage(
    V,
    F=None,
    *,
    vertices: int | None = None,
    faces: int | None = None,
    weights="tight",
    max_steps: int = 16,
    max_iterations: int = 200,
    max_growth: float = 8.0,
    time_limit: float | None = None,
    device: str | None = None,
    initial_cage=None,
    fallback: bool = True,
    tighten: bool = True,
    progress=None,
) -> CageResult:
    """Build a cage around the triangle mesh ``(V, F)``.

    Parameters
    ----------
    V : (n, 3) float array, ``wp.array`` of ``wp.vec3``/``wp.vec3d``, or a ``trimesh.Trimesh``
        Model vertices, or the whole model (then without ``F``).
    F : (m, 3) int array, or flat ``wp.array`` of ``wp.int32`` (length 3m)
        Model triangles.
    vertices, faces : int, optional
        Target size of the initial cage, in vertices or in faces (not both). Default 500 vertices.
    weights : "tight", "loose" or four numbers
        Face-point weights ``(w1, w2, w3, w4)`` of step 2; they set how far the cage sits.
    max_steps : int
        Push steps tried per local correction in step 3.
    max_iterations, max_growth, time_limit
        Budgets of step 3: iterations, cage faces as a multiple of the initial cage's, seconds.
    device : str, optional
        Warp device (``"cpu"``, ``"cuda:0"``); default CUDA when present.
    initial_cage : (V0, F0) or trimesh.Trimesh, optional
        A coarse closed mesh to start from instead of decimating the model.
    fallback : bool
        When the paper's method gives no valid cage, shrink-wrap the model's convex hull instead
        (needs pymeshlab); the report's ``strategy`` says which made the cage.
    tighten : bool
        After step 3, pull in the vertices that stand more than three times the cage's median
        clearance away from the model, to that clearance (each move checked). Off gives the
        paper's cage as step 3 left it.
    progress : callable(str), optional
        Told one line per stage and per iteration of step 3.

    Returns
    -------
    CageResult

    Raises
    ------
    InputError
        Bad arrays or options (the CLI turns it into exit code 2).
    """
    seconds = {}
    tic = time.perf_counter()
    o = check_options(vertices=vertices, faces=faces, weights=weights, max_steps=max_steps,
                      max_iterations=max_iterations, max_growth=max_growth, time_limit=time_limit, device=device,
                      initial_cage=initial_cage, fallback=fallback, tighten=tighten, progress=progress)
    vertices, faces, w, max_steps, max_iterations, max_growth, time_limit, device, initial_cage = (
        o.vertices, o.faces, o.weights, o.max_steps, o.max_iterations, o.max_growth, o.time_limit, o.device,
        o.initial_cage)
    V, F = mesh_arrays(V, F)  # a trimesh.Trimesh given as V holds both
    say = progress or (lambda message: None)
    device_input = isinstance(V, wp.array)
    if vertices is None and faces is None and initial_cage is None:
        vertices = 500
    options = {"vertices": vertices, "faces": faces, "weights": list(w), "max_steps": max_steps,
               "max_iterations": max_iterations, "max_growth": max_growth, "time_limit": time_limit,
               "fallback": fallback, "tighten": tighten}
    report = Report(options=options, device=device, warp_version=wp.config.version)

    model_V, model_F, cleanup = clean_mesh(as_numpy_V(V), as_numpy_F(F))
    diag = bbox_diagonal(model_V)
    report.input = {"vertices": len(model_V), "faces": len(model_F), "bbox_diagonal": diag,
                    **cleanup.as_dict()}
    seconds["load"] = time.perf_counter() - tic

    tic = time.perf_counter()
    if initial_cage is not None:
        cage_V, cage_F = closed_cage(as_numpy_V(initial_cage[0]), as_numpy_F(initial_cage[1]))
        report.initial_cage = {"source": "given", "target": None}
    else:
        target = target_faces(model_F, vertices, faces)
        report.initial_cage = {"target": vertices if vertices is not None else faces,
                               "target_kind": "vertices" if vertices is not None else "faces",
                               "target_faces": target}
        if target >= len(model_F):
            # decimation is optional in the method: a model already coarser than asked is its own start
            say(f"the model has {len(model_F)} faces, no more than the {target} asked: not decimating")
            cage_V, cage_F = model_V, model_F
            report.initial_cage["source"] = "the model itself (target not below its size)"
        else:
            say(f"decimating {len(model_F)} faces to about {target}")
            cage_V, cage_F = decimate(model_V, model_F, target)
            report.initial_cage["source"] = "quadric edge collapse"
    report.initial_cage.update(vertices=len(cage_V), faces=len(cage_F))
    seconds["decimate"] = time.perf_counter() - tic

    with wp.ScopedDevice(device):
        tic = time.perf_counter()
        model = device_mesh(model_V, model_F, winding=True)
        wp.synchronize_device(device)  # CUDA builds the BVH asynchronously: charge it to this stage
        seconds["bvh"] = time.perf_counter() - tic

        tic = time.perf_counter()
        offset_V, _, offset_distance = offset_cage(cage_V, cage_F, w)
        cage_V, pulled_back = untangle(cage_V, offset_V, cage_F)
        report.initial_cage["mean_offset"] = float(offset_distance.mean() / diag)
        report.initial_cage["offsets_pulled_back"] = pulled_back
        seconds["offset"] = time.perf_counter() - tic

        tic = time.perf_counter()
        say(f"resolving intersections of a {len(cage_V)}-vertex cage")
        cage_V, cage_F, resolved = resolve_intersections(
            cage_V, cage_F, model,
            ResolveOptions(max_steps=max_steps, max_iterations=max_iterations, max_growth=max_growth,
                           time_limit=None if time_limit is None else max(0.0, time_limit - sum(seconds.values()))),
            progress=say,
        )
        report.resolve = resolved.as_dict()
        seconds["resolve"] = time.perf_counter() - tic

        if tighten and resolved.stopped == "done":
            tic = time.perf_counter()
            cage_V, cage_F, report.tighten = tighten_outliers(cage_V, cage_F, model)
            if report.tighten["moved"]:
                say(f"pulled in {report.tighten['moved']} of {report.tighten['outliers']} outlying vertices")
            report.tighten["median_clearance"] /= diag
            seconds["tighten"] = time.perf_counter() - tic

        tic = time.perf_counter()
        say("verifying")
        check = verify_cage(cage_V, cage_F, model_V, model_F, model)
        seconds["verify"] = time.perf_counter() - tic
        report.attempts.append(_attempt("paper", check, cage_V, cage_F, resolved.stopped))
        report.strategy = "paper"

        if not check.valid and fallback:
            tic = time.perf_counter()
            size = vertices if vertices is not None else (faces // 2 if faces is not None else len(cage_V))
            say(f"no valid cage by the paper's method ({', '.join(check.problems())}); shrink-wrapping the convex hull")
            wrap_V, wrap_F, wrapped = shrinkwrap_cage(model_V, model_F, model, max(int(size), 4))
            seconds["fallback"] = time.perf_counter() - tic
            tic = time.perf_counter()
            wrap_check = verify_cage(wrap_V, wrap_F, model_V, model_F, model)
            seconds["verify_fallback"] = time.perf_counter() - tic
            report.attempts.append(_attempt(wrapped["strategy"], wrap_check, wrap_V, wrap_F, "done"))
            report.fallback = wrapped
            if wrap_check.valid:
                cage_V, cage_F, check = wrap_V, wrap_F, wrap_check
                report.strategy = wrapped["strategy"]
        out_V, out_F = (vec3d_array(cage_V), vec3i_array(cage_F)) if device_input else (cage_V, cage_F)

    report.valid = check.valid
    report.checks = check.counts
    report.checks["winding_method"] = check.details["winding_method"]
    report.distances = check.distances
    report.final_cage = {"vertices": len(cage_V), "faces": len(cage_F)}
    report.seconds = {k: round(v, 4) for k, v in seconds.items()}
    report.seconds["total"] = round(sum(seconds.values()), 4)
    if check.valid:
        report.status = "valid"
    else:
        report.status = f"step 3 stopped ({resolved.stopped}); verification found " + ", ".join(check.problems())
        if fallback:
            report.status += "; the shrink-wrap fallback failed too"
        report.remaining = _locations(cage_V, cage_F, model_V, check.details)
    return CageResult(out_V, out_F, check.valid, report)


def _attempt(strategy: str, check, V, F, stopped: str) -> dict:
    return {"strategy": strategy, "valid": check.valid, "vertices": len(V), "faces": len(F), "stopped": stopped,
            "problems": check.problems()}


def _locations(V, F, model_V, details) -> dict:
    """Where the problems are: face indices and centroids, vertex indices and positions (capped)."""
    out = {}
    for key in ("intersecting_faces", "self_intersecting_faces"):
        idx = details[key][:MAX_REPORTED_LOCATIONS]
        out[key] = {"count": len(details[key]), "faces": idx, "centroids": V[F[idx]].mean(axis=1)}
    idx = details["outside_vertices"][:MAX_REPORTED_LOCATIONS]
    out["model_vertices_outside"] = {"count": len(details["outside_vertices"]), "vertices": idx, "positions": model_V[idx]}
    return out
