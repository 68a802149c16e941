"""Symmetric cages: ``generate_cage(V, F, symmetry="x" | "y" | "z" | "auto")``.

The plane: for an axis, the plane through the model's bounding-box centre perpendicular to it;
for ``auto``, the plane of best symmetry (:func:`warpcage.symmetry.find_plane`), used only where
the model is symmetric within :data:`warpcage.options.SYMMETRY_TOLERANCE` (else the ordinary cage
is made, and the report says why).

The cage: for a model symmetric to rounding (:data:`warpcage.options.SYMMETRY_EXACT`), the
one-cage pipeline runs on the model, its cage is cut at the plane, one half kept and mirrored
(:func:`warpcage.symmetry.mirrored_halves`), and the result verified against the model and
against its mirror image: the solid of the kept half and its mirror encloses the model's half on
that side and its mirror, so the model is enclosed. Where neither half passes, and for any other
model (nearly symmetric, or an axis asked for a model that is not symmetric about it), the
pipeline runs on the model together with its mirror image and that cage is halved the same way.
A cage that still fails is returned as not valid, its report saying why; a cage is never
returned as symmetric unless :func:`warpcage.symmetry.check_symmetry` says it is.
"""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np
import warp as wp

from .device import as_numpy_F, as_numpy_V, device_mesh, use_device, vec3d_array, vec3i_array
from .geometry import bbox_diagonal
from .mesh import clean_mesh, mesh_arrays
from .options import CAGE_SYMMETRY_TOLERANCE, SYMMETRY_EXACT, SYMMETRY_TOLERANCE, check_options
from .symmetry import (FLAT_FRACTIONS, Plane, check_symmetry, find_plane, mirror_error, mirror_mesh, mirrored_halves,
                       surface_samples)
from .verify import model_facts, verify_cage


class _Model:
    """A mesh to verify against: its arrays, its BVH, and its facts (computed on first use)."""

    def __init__(self, V: np.ndarray, F: np.ndarray, closed: bool):
        self.V, self.F, self.closed = V, F, closed
        self.mesh = device_mesh(V, F, winding=True)
        self.mesh.signed = closed  # an open model has no inside: only its distance counts
        self._facts = None

    def verify(self, V: np.ndarray, F: np.ndarray):
        """:func:`warpcage.verify.verify_cage` of the cage ``(V, F)`` around this mesh."""
        if self._facts is None:
            self._facts = model_facts(self.V, self.F, closed=self.closed)
        return verify_cage(V, F, self.V, self.F, self.mesh, self._facts)

    def verify_mirrored(self, V: np.ndarray, F: np.ndarray, plane: Plane):
        """The verification of the cage ``(V, F)`` around this mesh's mirror image: that of the
        cage's mirror image around this mesh (the mirror is an isometry), with no second BVH."""
        return self.verify(*mirror_mesh(V, F, plane))


def symmetric_cage(generate, V, F, options: dict):
    """A cage symmetric about a plane (see the module's docstring).

    Parameters
    ----------
    generate : callable
        The one-cage pipeline, :func:`warpcage.generate_cage` (which calls this function for a
        ``symmetry`` other than ``"none"``, and passes itself: this module does not import the pipeline).
    V, F : arrays
        The model, as :func:`warpcage.generate_cage` takes it.
    options : dict
        Every keyword argument of :func:`warpcage.generate_cage`; ``time_limit`` covers every run.

    Returns
    -------
    CageResult
        With ``symmetry`` (:class:`warpcage.symmetry.SymmetryCheck`, None for an ordinary cage) and
        the report's ``symmetry`` section.
    """
    o = check_options(**options)
    tic = time.perf_counter()
    say = o.progress or (lambda message: None)
    V, F = mesh_arrays(V, F)
    device_input = isinstance(V, wp.array)
    model_V, model_F, cleanup = clean_mesh(as_numpy_V(V), as_numpy_F(F))
    plain = {**options, "symmetry": "none"}
    cleaned = time.perf_counter() - tic
    with use_device(o.device):
        tic = time.perf_counter()  # Warp's kernels are loaded: the pipeline's seconds leave that out too

        def clock() -> float:
            return cleaned + time.perf_counter() - tic

        model = _Model(model_V, model_F, cleanup.closed)
        plane, record = _plane(model, o.symmetry)
        say(f"symmetry: plane {plane}, the model's mirror error {100 * record['model_error']:.3g}% of the diagonal")
        if o.symmetry == "auto" and not record["model_symmetric"]:
            say(f"symmetry: the model is not symmetric within {100 * SYMMETRY_TOLERANCE:g}% of the diagonal: "
                "an ordinary cage")
            return _ordinary(generate(V, F, **plain), record, clock)
        result = _build(generate, model, plane, record, plain, o.time_limit, clock, say)
    if device_input and isinstance(result.V, np.ndarray):  # as the pipeline hands back a model given on the device
        result.V, result.F = vec3d_array(result.V, o.device), vec3i_array(result.F, o.device)
    return result


def _plane(model: _Model, asked: str) -> tuple[Plane, dict]:
    """The plane asked for (or found, for ``auto``) and the report's record of it."""
    diag = bbox_diagonal(model.V)
    record: dict = {"asked": asked, "tolerance": SYMMETRY_TOLERANCE}
    if asked == "auto":
        plane, error, record["candidates"] = find_plane(model.mesh, model.V, model.F, SYMMETRY_EXACT)
    else:
        plane = Plane.through_box_centre(model.V, asked)
        error = mirror_error(model.mesh, surface_samples(model.V, model.F), plane, diag)
    record.update(plane=plane.as_dict(), model_error=error, model_symmetric=bool(error <= SYMMETRY_TOLERANCE))
    return plane, record


def _build(generate, model: _Model, plane: Plane, record: dict, options: dict, limit, clock, say):
    """The symmetric cage: the model's cage halved and mirrored, else the cage of the model and its
    mirror image halved and mirrored; the first that passes every check, else the last tried."""
    sources = (["model"] if record["model_error"] <= SYMMETRY_EXACT else []) + ["model and its mirror image"]
    tried, best, first = [], None, None
    for source in sources:
        left = None if limit is None else limit - clock()
        if left is not None and left <= 0 and first is not None:
            tried.append({"around": source, "problems": ["time limit spent: not tried"]})
            break
        if source == "model":
            run_V, run_F = model.V, model.F
        else:
            mirror_V, mirror_F = mirror_mesh(model.V, model.F, plane)
            run_V, run_F = np.concatenate([model.V, mirror_V]), np.concatenate([model.F, mirror_F + len(model.V)])
        say(f"symmetry: a cage around the {source}")
        ordinary = generate(run_V, run_F, **{**options, "time_limit": None if left is None else max(left, 1e-3)})
        first = ordinary if first is None else first
        if not ordinary.valid:
            tried.append({"around": source, "problems": [f"no valid cage: {ordinary.report.status}"]})
            continue
        cage_V, cage_F = ordinary.numpy()
        for flat, side in itertools.product(FLAT_FRACTIONS, (1, -1)):
            attempt = _halved(cage_V, cage_F, plane, side, model, flat)
            attempt.update(around=source, side=side, flat=flat, ordinary=ordinary)
            tried.append({k: attempt[k] for k in ("around", "side", "flat", "problems")})
            best = attempt if best is None or attempt["valid"] or not best["valid"] else best
            say(f"symmetry: the {'+' if side > 0 else '-'} half of the cage around the {source}: "
                + ("valid" if attempt["valid"] else ", ".join(attempt["problems"])))
            if attempt["valid"]:
                return _symmetric(attempt, record, tried, model, clock())
    if best is None:  # no run gave a cage to halve: its report says why
        return _ordinary(first, {**record, "tried": tried}, clock, failed=True)
    return _symmetric(best, record, tried, model, clock())


def _halved(cage_V, cage_F, plane: Plane, side: int, model: _Model, flat: float) -> dict:
    """One half of a cage with its mirror image, verified against the model and its mirror, and
    checked for symmetry."""
    V, F = mirrored_halves(cage_V, cage_F, plane, side, model=model.mesh, flat=flat)
    if len(F) < 4:
        return {"V": V, "F": F, "valid": False, "problems": ["nothing of the cage on this side"], "check": None,
                "mirror_check": None, "symmetry": check_symmetry(V, F, plane, CAGE_SYMMETRY_TOLERANCE)}
    check = model.verify(V, F)
    symmetry = check_symmetry(V, F, plane, CAGE_SYMMETRY_TOLERANCE)
    if symmetry.max_error == 0.0 and symmetry.unmatched_faces == 0:  # its mirror image is itself, exactly:
        mirror_check = check  # its check around the model's mirror image is its check around the model
    else:
        mirror_check = model.verify_mirrored(V, F, plane)
    problems = check.problems() + [f"around the mirror image: {p}" for p in mirror_check.problems()]
    if not symmetry.symmetric:
        problems.append(f"not symmetric (vertex error {symmetry.max_error:.3g}, {symmetry.unmatched_faces} "
                        "mirrored faces missing)")
    valid = check.valid and mirror_check.valid and symmetry.symmetric
    return {"V": V, "F": F, "valid": valid, "problems": problems, "check": check, "mirror_check": mirror_check,
            "symmetry": symmetry}


def _symmetric(attempt: dict, record: dict, tried: list, model: _Model, seconds: float):
    """The result for a halved and mirrored cage: the report of the run that made the cage, with the
    cage, its checks and the symmetry section replaced; valid only when every check passed."""
    ordinary = attempt["ordinary"]
    report = dataclasses.replace(ordinary.report)
    report.options = {**report.options, "symmetry": record["asked"]}
    check = attempt["check"]
    report.input = dict(report.input) if attempt["around"] == "model" else {
        **report.input, "vertices": len(model.V), "faces": len(model.F), "bbox_diagonal": bbox_diagonal(model.V)}
    report.final_cage = {"vertices": len(attempt["V"]), "faces": len(attempt["F"])}
    if check is not None:
        report.checks = {**check.counts, "winding_method": check.details["winding_method"]}
        report.quality, report.distances = check.quality, check.distances
    report.valid = bool(attempt["valid"])
    report.status = "valid" if report.valid else f"no valid symmetric cage: {'; '.join(_said(tried))}"
    report.symmetry = {**record, "around": attempt["around"], "side": attempt["side"], "flat": attempt["flat"],
                       "tried": tried,
                       "cage": attempt["symmetry"].as_dict(), "symmetric": report.valid,
                       "mirror_checks": {} if attempt["mirror_check"] is None else attempt["mirror_check"].counts,
                       "seconds": round(seconds - report.seconds.get("total", 0.0), 4)}
    report.seconds = _with_symmetry(report.seconds, report.symmetry["seconds"], seconds)
    V, F = attempt["V"], attempt["F"]
    return dataclasses.replace(ordinary, V=V, F=F, valid=report.valid, report=report, symmetry=attempt["symmetry"])


def _ordinary(result, record: dict, clock, failed: bool = False):
    """An ordinary cage (``auto`` found no symmetry), or a failed run, with the symmetry section."""
    seconds = clock()
    report = result.report
    report.options = {**report.options, "symmetry": record["asked"]}
    report.symmetry = {**record, "symmetric": False, "seconds": round(seconds - report.seconds.get("total", 0.0), 4)}
    if failed:
        report.valid = False
        report.status = f"no valid symmetric cage: {'; '.join(_said(record['tried']))}"
    report.seconds = _with_symmetry(report.seconds, report.symmetry["seconds"], seconds)
    return dataclasses.replace(result, valid=report.valid, report=report, symmetry=None)


def _with_symmetry(stages: dict, symmetry: float, total: float) -> dict:
    """The report's seconds with the symmetry's own (the plane, the halves, their checks) and the total."""
    return {**{k: v for k, v in stages.items() if k != "total"}, "symmetry": symmetry, "total": round(total, 4)}


def _said(tried: list) -> list[str]:
    """One phrase per attempt, for the status."""
    out = []
    for t in tried:
        half = "" if "side" not in t else f"the {'+' if t['side'] > 0 else '-'} half of "
        out.append(f"{half}the cage around the {t['around']}: {', '.join(t['problems']) or 'valid'}")
    return out
