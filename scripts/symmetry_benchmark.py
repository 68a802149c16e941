"""Symmetric cages measured against ordinary ones.

Usage::

    python scripts/symmetry_benchmark.py [--out docs/benchmarks/symmetry] [--cases NAME,...] [--device cpu]
                                         [--repeats N]

For each case of :data:`CASES` (shared models, symmetrized in code: clipped at their mid-plane and
mirrored, :func:`warpcage.symmetry.mirrored_halves`; nearly symmetric ones; models checked with
``auto`` as they are; synthetic ones made here), one ordinary cage and one symmetric cage of the
same size (``generate_cage(V, F)`` and ``generate_cage(V, F, symmetry=...)``, warm: after one
untimed run of a small cage), each timed as the least of ``--repeats`` runs (3, the two cages
taking turns). Written to
``--out/results.json`` and ``--out/results.md`` with the machine: whether the symmetric cage is
valid (and passes :func:`warpcage.audit.audit_cage` around the model and around its mirror
image), its symmetry error (:func:`warpcage.symmetry.check_symmetry`, of its diagonal), the
model's own mirror error, what the cage was made around, and its largest model-to-cage distance
and time against the ordinary cage's.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO_ROOT, load_model, machine_info  # noqa: E402

#: (name, how the model is made, symmetry asked, what the case shows)
CASES = [
    ("spot", "spot", "auto", "the bundled model as it is"),
    ("bunny_sym", "bunny:symmetrized", "auto", "bunny clipped at its x mid-plane and mirrored"),
    ("bunny_sym_noise", "bunny:symmetrized+noise", "auto", "the same, vertices moved by noise of 0.1% of the diagonal"),
    ("fandisk_sym", "fandisk:symmetrized", "x", "fandisk (CAD) clipped at its x mid-plane and mirrored"),
    ("igea_sym", "igea:symmetrized", "auto", "igea (268k faces) clipped at its x mid-plane and mirrored"),
    ("igea", "igea", "auto", "the igea scan as it is"),
    ("hand_smpl", "hand_smpl", "auto", "the hand as it is"),
    ("pair", "synthetic:pair", "auto", "a blob and its mirror image, apart"),
    ("blob_x", "synthetic:blob", "x", "an asymmetric blob with x asked"),
]


def bundled_spot():
    from warpcage.data import bundled_model
    from warpcage.mesh import clean_mesh, load_mesh

    return clean_mesh(*load_mesh(bundled_model()))[:2]


def blob(seed: int = 5, amplitude: float = 0.4):
    """A star-shaped asymmetric blob: an icosphere with a smooth random radial bump field."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3)
    V, F = np.asarray(sphere.vertices, dtype=np.float64), np.asarray(sphere.faces, dtype=np.int64)
    rng = np.random.default_rng(seed)
    directions = rng.normal(size=(6, 3))
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    bumps = np.exp(4.0 * (V @ directions.T - 1.0)) @ rng.uniform(-1, 1, size=6)
    return V * (1.0 + amplitude * bumps)[:, None], F


def make_model(how: str):
    """The model of a case: ``NAME``, ``NAME:symmetrized`` (clipped at its x mid-plane, mirrored),
    ``NAME:symmetrized+noise``, ``synthetic:pair``, ``synthetic:blob``."""
    from warpcage.geometry import bbox_diagonal
    from warpcage.symmetry import Plane, mirror_mesh, mirrored_halves

    name, _, variant = how.partition(":")
    if name == "synthetic":
        V, F = blob()
        if variant == "pair":
            mV, mF = mirror_mesh(V, F, Plane(np.eye(3)[0], 1.8, "x"))
            V, F = np.concatenate([V, mV]), np.concatenate([F, mF + len(V)])
        return V, F
    V, F = bundled_spot() if name == "spot" else load_model(name)
    if variant.startswith("symmetrized"):
        V, F = mirrored_halves(V, F, Plane.through_box_centre(V, "x"))
    if variant.endswith("+noise"):
        V = V + np.random.default_rng(0).normal(scale=1e-3 * bbox_diagonal(V), size=V.shape)
    return V, F


def timed(runs: list, repeats: int) -> list[tuple]:
    """``(result, least wall time)`` of each of ``runs`` over ``repeats`` rounds, the runs taking
    turns within a round (so that a load that comes and goes weighs on both alike; the runs are
    deterministic: the result is the same each time)."""
    best, results = [float("inf")] * len(runs), [None] * len(runs)
    for _ in range(repeats):
        for k, run in enumerate(runs):
            tic = time.perf_counter()
            results[k] = run()
            best[k] = min(best[k], time.perf_counter() - tic)
    return list(zip(results, best))


def measure(name: str, how: str, symmetry: str, note: str, device: str, repeats: int) -> dict:
    import warpcage
    from warpcage.audit import audit_cage
    from warpcage.symmetry import Plane, mirror_mesh

    V, F = make_model(how)
    (ordinary, ordinary_seconds), (result, seconds) = timed(
        [lambda: warpcage.generate_cage(V, F, device=device),
         lambda: warpcage.generate_cage(V, F, device=device, symmetry=symmetry)], repeats)
    record = result.report.symmetry
    row = {"case": name, "model": how, "note": note, "faces": len(F), "symmetry": symmetry,
           "model_error": record["model_error"], "plane": record["plane"], "symmetric_model": record["model_symmetric"],
           "valid": result.valid, "ordinary_valid": ordinary.valid, "made": "ordinary cage",
           "ordinary_distance": ordinary.report.distances["model_to_cage_max"],
           "distance": result.report.distances["model_to_cage_max"],
           "ordinary_seconds": ordinary_seconds, "seconds": seconds, "vertices": result.report.final_cage["vertices"],
           "ordinary_vertices": ordinary.report.final_cage["vertices"], "symmetry_error": None}
    cage_V, cage_F = result.numpy()
    row["audit"] = bool(audit_cage(cage_V, cage_F, V, F)["valid"])
    if result.symmetry is not None:
        plane = Plane(np.asarray(record["plane"]["normal"]), record["plane"]["offset"], record["plane"]["axis"])
        row["audit"] = row["audit"] and bool(audit_cage(cage_V, cage_F, *mirror_mesh(V, F, plane))["valid"])
        row.update(made=f"symmetric, around the {record['around']}", symmetry_error=result.symmetry.max_error,
                   symmetric=result.symmetry.symmetric)
    return row


def markdown(rows: list[dict], machine: dict, repeats: int) -> str:
    lines = [
        "# Symmetric cages against ordinary ones",
        "",
        f"- machine: {machine['cpu']}, {machine['usable_cores']} usable cores, {machine['ram_gib']} GiB; "
        f"{machine['os']}; Python {machine['python']}; Warp {machine['warp']} on its CPU device; "
        f"commit {str(machine['git_commit'])[:10]}; {machine['date']}",
        f"- load average before the runs: {os.getloadavg()[0]:.2f}; each time the least of {repeats} runs, "
        "the ordinary and the symmetric cage taking turns; compare the ratios",
        "- distances: the largest from a model vertex to the cage, in % of the model's bounding-box diagonal; "
        "model error: the 95th percentile of the distances from the model's mirrored surface samples to it "
        "(% of the diagonal; auto makes a symmetric cage at 1% or less); symmetry error: the largest distance "
        "from a mirrored cage vertex to a cage vertex (of the cage's diagonal; every mirrored face is a face)",
        "- valid: the pipeline's verification (around the model and its mirror image) and the independent audit",
        "",
        "| case | model | faces | asked | model error % | plane | made | valid / audit | symmetry error "
        "| max distance ordinary → symmetric % | ratio | seconds ordinary → symmetric | ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        plane = r["plane"]
        where = f"{plane['axis']} = {plane['offset']:.4g}" if plane["axis"] else \
            "n = (" + ", ".join(f"{c:.3f}" for c in plane["normal"]) + ")"
        error = "-" if r["symmetry_error"] is None else f"{r['symmetry_error']:.1e}"
        lines.append(
            f"| {r['case']} | {r['note']} | {r['faces']} | {r['symmetry']} | {100 * r['model_error']:.3g} | {where} "
            f"| {r['made']} | {'yes' if r['valid'] else 'NO'} / {'yes' if r['audit'] else 'NO'} | {error} "
            f"| {100 * r['ordinary_distance']:.2f} → {100 * r['distance']:.2f} "
            f"| {r['distance'] / r['ordinary_distance']:.2f} | {r['ordinary_seconds']:.2f} → {r['seconds']:.2f} "
            f"| {r['seconds'] / r['ordinary_seconds']:.2f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(REPO_ROOT / "docs" / "benchmarks" / "symmetry"))
    parser.add_argument("--cases", default=None, help="comma-separated case names (default: all)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each cage (in turns); the least time is kept")
    args = parser.parse_args(argv)
    import warp as wp

    import warpcage

    wp.config.log_level = wp.LOG_WARNING
    wanted = None if args.cases is None else set(args.cases.split(","))
    V, F = blob(1, 0.2)
    warpcage.generate_cage(V, F, vertices=100, device=args.device, symmetry="x")  # warm: kernels loaded
    rows = []
    for case in CASES:
        if wanted is None or case[0] in wanted:
            rows.append(measure(*case, device=args.device, repeats=args.repeats))
            print(json.dumps({k: v for k, v in rows[-1].items() if k != "plane"}), flush=True)
    machine = machine_info()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps({"machine": machine, "rows": rows}, indent=2) + "\n")
    (out / "results.md").write_text(markdown(rows, machine, args.repeats))
    print(markdown(rows, machine, args.repeats))
    return 0


if __name__ == "__main__":
    sys.exit(main())
