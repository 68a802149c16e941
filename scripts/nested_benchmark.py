"""Nested cages and the distance bound, measured.

Usage::

    python scripts/nested_benchmark.py [--out docs/benchmarks/nested] [--cases NAME,...] [--bounds NAME,...]
                                       [--timeout S] [--no-peer] [--scan-ratio R] [--keep-other] [--render]

Two parts, written to ``--out/results.json`` and ``--out/results.md`` with the machine:

Hierarchies (:data:`CASES`: shared models and variants of them made in code, three levels each,
sizes in faces). For each case, warpcage's hierarchy (``generate_cage(V, F, faces=[...])``, warm:
after one untimed run of the same call) and Nested Cages (Sacht et al. 2015, pip package
``nested-cages``, called as ``scripts/benchmark.py`` calls it, with every level's size in one call,
in a subprocess of this script under ``--timeout``, so that a crash or hang is recorded) are
checked level by level in the same way: :func:`warpcage.audit.audit_cage` of the level against the
level inside it (and against the model), the distance from the inner level's vertices to the
level's surface (max and mean) and from the model's vertices, relative to the model's
bounding-box diagonal, and the volume over the inner level's. Beside them, one warpcage run of each
level's size on the model: how tight a single cage of that size stands around its model.

The distance search (:data:`BOUNDS`): ``generate_cage(V, F, max_distance=...)``, its sizes tried,
its time and the faces of its cage, against a brute-force scan of vertex targets (a geometric
ladder of ratio ``--scan-ratio`` from 8 to the model's size or 4000), each measured as the search
measures it (vertices and face centroids of the model to the cage): the fewest faces of a valid
scanned cage within the bound.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO_ROOT, load_model, machine_info  # noqa: E402
from variants import VARIANTS  # noqa: E402

#: (name, model, variant or None, faces per level, finest first)
CASES = [
    ("spot", "spot", None, [1000, 300, 100]),
    ("bunny", "bunny", None, [1000, 300, 100]),
    ("fandisk", "fandisk", None, [1000, 300, 100]),
    ("hand_smpl", "hand_smpl", None, [1500, 500, 150]),
    ("spot_noise", "spot", "noise", [1000, 300, 100]),
    ("bunny_holes", "bunny", "holes", [1000, 300, 100]),
]
#: (name, model, bound)
BOUNDS = [("spot", "spot", "2%"), ("bunny", "bunny", "2%"), ("fandisk", "fandisk", "1.5%")]
SCAN_MAX = 4000


def model_arrays(model: str, variant: str | None):
    V, F = load_model(model)
    if variant is not None:
        V, F = VARIANTS[variant](V, F)
    return np.asarray(V, np.float64), np.asarray(F, np.int64)


def diagonal(V) -> float:
    return float(np.linalg.norm(np.ptp(V, axis=0)))


def to_surface(points, V, F) -> np.ndarray:
    """Distances from ``points`` to the surface ``(V, F)`` (Warp's BVH on the CPU)."""
    import warp as wp

    from warpcage.device import device_mesh
    from warpcage.queries import nearest_on

    with wp.ScopedDevice("cpu"):
        nearest = nearest_on(device_mesh(V, F), points, with_sign=False, normals=False)[0]
    return np.linalg.norm(nearest - points, axis=1)


def volume(V, F) -> float:
    from warpcage.geometry import signed_volume

    return signed_volume(np.asarray(V, np.float64), np.asarray(F, np.int64))


def check_levels(levels, model) -> list[dict]:
    """Every level against the level inside it and against the model, the same for every method."""
    from warpcage.audit import audit_cage
    from warpcage.mesh import is_closed

    diag, out, inner = diagonal(model[0]), [], model
    model_volume = volume(*model) if is_closed(model[1]) else 0.0  # an open model has no volume
    for V, F in levels:
        V, F = np.asarray(V, np.float64), np.asarray(F, np.int64)
        to_inner = to_surface(inner[0], V, F) / diag
        to_model = to_surface(model[0], V, F) / diag
        inner_volume = volume(*inner) if inner is not model else model_volume
        out.append({
            "vertices": len(V), "faces": len(F),
            "valid_around_inner": audit_cage(V, F, *inner)["valid"],
            "valid_around_model": audit_cage(V, F, *model)["valid"],
            "to_inner_max": float(to_inner.max()), "to_inner_mean": float(to_inner.mean()),
            "to_model_max": float(to_model.max()), "to_model_mean": float(to_model.mean()),
            "inner_volume_ratio": volume(V, F) / inner_volume if inner_volume > 0 else None,
            "model_volume_ratio": volume(V, F) / model_volume if model_volume > 0 else None,
        })
        inner = (V, F)
    return out


def warpcage_hierarchy(V, F, faces) -> dict:
    import warpcage

    warpcage.generate_cage(V, F, faces=faces, device="cpu")  # untimed: kernels loaded, caches warm
    tic = time.perf_counter()
    result = warpcage.generate_cage(V, F, faces=faces, device="cpu")
    seconds = time.perf_counter() - tic
    return {"valid": result.valid, "seconds": seconds, "level_seconds": result.seconds,
            "strategies": [level.report.strategy for level in result.levels], "levels": result.numpy()}


def single_runs(V, F, faces) -> list[dict]:
    import warpcage

    out = []
    for size in faces:
        tic = time.perf_counter()
        result = warpcage.generate_cage(V, F, faces=size, device="cpu")
        seconds = time.perf_counter() - tic
        cage_V, cage_F = result.numpy()
        d = to_surface(V, cage_V, cage_F) / diagonal(V)
        out.append({"faces_asked": size, "valid": result.valid, "faces": len(cage_F), "seconds": seconds,
                    "strategy": result.report.strategy, "to_model_max": float(d.max()),
                    "to_model_mean": float(d.mean()), "volume_ratio": result.report.distances["cage_volume_ratio"]})
    return out


def nested_cages_peer(V, F, faces, timeout: float) -> dict:
    """Nested Cages in a subprocess (``--peer-worker``): its levels, its time, or how it failed."""
    with tempfile.TemporaryDirectory() as folder:
        model = Path(folder) / "model.npz"
        out = Path(folder) / "cages.npz"
        np.savez(model, V=V, F=F)
        command = [sys.executable, __file__, "--peer-worker", str(model), str(out), ",".join(map(str, faces))]
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            return {"status": f"timeout after {timeout:g} s"}
        if done.returncode != 0 or not out.exists():
            tail = (done.stderr.strip().splitlines() or [""])[-1][:300]
            return {"status": f"failed (exit {done.returncode}): {tail}"}
        data = np.load(out)
        levels = [(data[f"V{k}"], data[f"F{k}"]) for k in range(len(faces))]
        return {"status": "ok", "seconds": float(data["seconds"]), "levels": levels}


def peer_worker(model: str, out: str, faces: str) -> int:
    import nested_cages

    data = np.load(model)
    tic = time.perf_counter()
    levels = nested_cages.nested_cages(np.asfortranarray(data["V"], dtype=np.float64),
                                       np.asfortranarray(data["F"], dtype=np.int32),
                                       num_faces=[int(f) for f in faces.split(",")])
    seconds = time.perf_counter() - tic
    arrays = {"seconds": seconds}
    for k, (V, F) in enumerate(levels):
        arrays[f"V{k}"], arrays[f"F{k}"] = np.asarray(V), np.asarray(F)
    np.savez(out, **arrays)
    return 0


def hierarchy_case(name, model, variant, faces, timeout, peer: bool) -> dict:
    V, F = model_arrays(model, variant)
    record = {"case": name, "model": model, "variant": variant, "model_faces": len(F), "faces": faces}
    ours = warpcage_hierarchy(V, F, faces)
    record["warpcage"] = {k: v for k, v in ours.items() if k != "levels"}
    record["warpcage"]["levels"] = check_levels(ours["levels"], (V, F))
    record["single"] = single_runs(V, F, faces)
    if peer:
        theirs = nested_cages_peer(V, F, faces, timeout)
        record["nested_cages"] = {k: v for k, v in theirs.items() if k != "levels"}
        if "levels" in theirs:
            record["nested_cages"]["levels"] = check_levels(theirs["levels"], (V, F))
    return record


def scan_distance(V, F, size) -> dict:
    import warpcage
    from warpcage.bound import surface_points

    tic = time.perf_counter()
    result = warpcage.generate_cage(V, F, vertices=size, device="cpu")
    seconds = time.perf_counter() - tic
    cage_V, cage_F = result.numpy()
    distance = None
    if result.valid:
        points = surface_points(V, F)
        distance = float(to_surface(points, cage_V, cage_F).max() / diagonal(V))
    return {"size": size, "valid": result.valid, "faces": len(cage_F), "distance": distance, "seconds": seconds}


def bound_case(name, model, bound, ratio) -> dict:
    import warpcage
    from warpcage.options import Distance

    V, F = model_arrays(model, None)
    warpcage.generate_cage(V, F, vertices=100, device="cpu")  # warm
    tic = time.perf_counter()
    result = warpcage.generate_cage(V, F, max_distance=bound, device="cpu")
    seconds = time.perf_counter() - tic
    record = {"case": name, "model": model, "model_faces": len(F), "bound": bound, "seconds": seconds,
              "met": result.met, "distance": result.distance, "faces": result.report.final_cage["faces"],
              "tried": [{"size": t.size, "faces": t.faces, "valid": t.valid, "distance": t.distance,
                         "seconds": t.seconds, "setup_seconds": t.setup_seconds} for t in result.tries]}
    fraction = Distance(float(bound.rstrip("%")), True).fraction(1.0)
    sizes, size = [], 8.0
    while size <= min(len(V), SCAN_MAX):
        sizes.append(int(round(size)))
        size *= ratio
    scan = [scan_distance(V, F, s) for s in sorted(set(sizes))]
    passing = [s for s in scan if s["valid"] and s["distance"] <= fraction]
    best = min(passing, key=lambda s: s["faces"]) if passing else None
    record["scan"] = {"ratio": ratio, "runs": scan, "seconds": sum(s["seconds"] for s in scan),
                      "fewest_faces": best["faces"] if best else None, "at_size": best["size"] if best else None,
                      "passing_sizes": [s["size"] for s in passing]}
    return record


def markdown(record: dict) -> str:
    m = record["machine"]
    lines = [
        "# Nested cages and the distance bound",
        "",
        f"- machine: {m['cpu']}, {m['usable_cores']} usable cores, {m['ram_gib']} GiB; {m['os']}; Python "
        f"{m['python']}; Warp {m['warp']}; nested-cages {m['packages'].get('nested-cages')}; commit "
        f"{(m['git_commit'] or '')[:10]}{' (modified)' if m['git_dirty'] else ''}; {m['date']}",
        *[f"- {part} measured in an earlier run: {record[f'machine_{part}']['date']}, commit "
          f"{(record[f'machine_{part}']['git_commit'] or '')[:10]}" for part in ("hierarchies", "bounds")
          if f"machine_{part}" in record],
        "- a shared 2-core CPU, loaded by other work: compare ratios within a row, not seconds across runs",
        "",
        "## Hierarchies, level by level",
        "",
        "Each level checked against the level inside it (level 1: the model) by `audit_cage`; distances from the "
        "inner level's vertices (and the model's) to the level's surface, in % of the model's bounding-box "
        "diagonal; vol.: the level's volume over the inner level's. warpcage: warm wall time of each level; "
        "Nested Cages: one call for every level (its total only). single: one warpcage run of the level's size "
        "on the model.",
        "",
        "| case | level | faces asked | method | valid (inner / model) | faces | s | to inner max | to inner mean "
        "| vol. | to model max | single run: to model max | to inner max / single's | single s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for case in record["hierarchies"]:
        methods = [("warpcage", case["warpcage"])]
        if "nested_cages" in case:
            methods.append(("Nested Cages", case["nested_cages"]))
        for label, run in methods:
            if "levels" not in run:
                lines.append(f"| {case['case']} | - | {case['faces']} | {label} | {run['status']} | | | | | | | | | |")
                continue
            for k, level in enumerate(run["levels"]):
                seconds = run["level_seconds"][k] if "level_seconds" in run else (run["seconds"] if k == 0 else None)
                single = case["single"][k]
                valid = f"{'yes' if level['valid_around_inner'] else 'NO'} / " \
                        f"{'yes' if level['valid_around_model'] else 'NO'}"
                vol = f"{level['inner_volume_ratio']:.3f}" if level["inner_volume_ratio"] else "-"
                when = "" if seconds is None else f"{seconds:.2f}" + (" (all)" if label != "warpcage" else "")
                lines.append(
                    f"| {case['case']} | {k + 1} | {case['faces'][k]} | {label} | {valid} | {level['faces']} | "
                    f"{when} | "
                    f"{100 * level['to_inner_max']:.2f} | {100 * level['to_inner_mean']:.2f} | {vol} | "
                    f"{100 * level['to_model_max']:.2f} | {100 * single['to_model_max']:.2f} | "
                    f"{level['to_inner_max'] / single['to_model_max']:.2f} | {single['seconds']:.2f} |")
        if "nested_cages" in case and "seconds" in case["nested_cages"]:
            ratio = case["nested_cages"]["seconds"] / case["warpcage"]["seconds"]
            lines.append(f"| {case['case']} | all | | Nested Cages / warpcage time | | | {ratio:.1f} | | | | | | | |")
    lines += [
        "",
        "## The distance bound: the search against a brute-force scan of sizes",
        "",
        "Search: `generate_cage(V, F, max_distance=BOUND)` from the default first guess (500 vertices). Scan: "
        "every vertex target of a geometric ladder, each cage measured as the search measures it (the model's "
        "vertices and face centroids to the cage); fewest faces: the smallest valid scanned cage within the bound.",
        "",
        "| model | bound | search: sizes tried (distance %) | search s | of which load + BVH s | search faces "
        "| distance % | scan: fewest faces (at size) | scan runs | scan s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for case in record["bounds"]:
        tried = ", ".join(f"{t['size']} ({100 * t['distance']:.2f})" if t["valid"] else f"{t['size']} (invalid)"
                          for t in case["tried"])
        scan = case["scan"]
        setup = sum(t.get("setup_seconds", 0.0) for t in case["tried"])
        lines.append(f"| {case['model']} | {case['bound']} | {tried} | {case['seconds']:.2f} | {setup:.2f} | "
                     f"{case['faces']} | "
                     f"{100 * case['distance']:.2f} | {scan['fewest_faces']} ({scan['at_size']}) | "
                     f"{len(scan['runs'])} | {scan['seconds']:.1f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "docs" / "benchmarks" / "nested")
    parser.add_argument("--cases", default=None, help="comma-separated hierarchy cases (default: all; 'none')")
    parser.add_argument("--bounds", default=None, help="comma-separated distance-bound cases (default: all; 'none')")
    parser.add_argument("--timeout", type=float, default=300.0, help="seconds for Nested Cages per case")
    parser.add_argument("--no-peer", action="store_true", help="skip Nested Cages")
    parser.add_argument("--scan-ratio", type=float, default=1.1)
    parser.add_argument("--keep-other", action="store_true",
                        help="keep the part of --out/results.json that this run skips ('none'), with its machine")
    parser.add_argument("--render", action="store_true", help="only rewrite --out/results.md from results.json")
    parser.add_argument("--peer-worker", nargs=3, metavar=("MODEL", "OUT", "FACES"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.peer_worker:
        return peer_worker(*args.peer_worker)
    if args.render:
        (args.out / "results.md").write_text(markdown(json.loads((args.out / "results.json").read_text())))
        return 0

    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    pick = lambda table, names: [c for c in table if names is None or c[0] in names.split(",")]  # noqa: E731
    record = {"machine": machine_info(), "hierarchies": [], "bounds": []}
    args.out.mkdir(parents=True, exist_ok=True)
    if args.keep_other and (args.out / "results.json").exists():
        old = json.loads((args.out / "results.json").read_text())
        for part, names in (("hierarchies", args.cases), ("bounds", args.bounds)):
            if names == "none":
                record[part] = old[part]
                record[f"machine_{part}"] = old.get(f"machine_{part}", old["machine"])
    for case in pick(CASES, args.cases):
        record["hierarchies"].append(hierarchy_case(*case, args.timeout, not args.no_peer))
        print(json.dumps({k: v for k, v in record["hierarchies"][-1].items() if k != "single"})[:400], flush=True)
        _write(args.out, record)
    for case in pick(BOUNDS, args.bounds):
        record["bounds"].append(bound_case(*case, args.scan_ratio))
        print(json.dumps({k: v for k, v in record["bounds"][-1].items() if k != "scan"})[:400], flush=True)
        _write(args.out, record)
    return 0


def _write(out: Path, record: dict) -> None:
    (out / "results.json").write_text(json.dumps(record, indent=1, default=float) + "\n")
    (out / "results.md").write_text(markdown(record))


if __name__ == "__main__":
    sys.exit(main())
