"""Every start on every kind of mesh: the shared models at several sizes, and a sweep of variants
against lazy_cage in the same run.

``models``: every model of the models folder at 150, 300, 1500 and 3000 target vertices, tight and
loose: strategy, verdict (the pipeline's and the independent audit's), distances, smallest angle,
time. ``sweep``: the shared models, their variants (``scripts/variants.py``: holes, half, overlapping
copy, flattened, noise) and the sample meshes that pymeshlab ships, each at min(1000, 40% of its
faces) cage faces, by warpcage and by gpytoolbox's ``lazy_cage``, both checked by the same
evaluation as the benchmark (``scripts/benchmark.py``).

Usage::

    python scripts/envelope_sweep.py models [--out docs/benchmarks/envelope] [--models a,b]
    python scripts/envelope_sweep.py sweep [--out docs/benchmarks/envelope] [--no-peer]
        [--nested-cages | --nested-cages-from JSON] [--variants holes,noise] [--peer-timeout S]
        [--repeats N]
    python scripts/envelope_sweep.py large [--out docs/benchmarks/envelope] [--no-peer]

``--nested-cages`` adds Nested Cages (Sacht et al. 2015, pip ``nested-cages``) as a second peer at the
same face budget, each call in a subprocess under ``--peer-timeout`` (it crashes or hangs on some
inputs: that is its result), and the summary's ``tightness`` compares the three: warpcage's max
model-to-cage distance against Nested Cages' on the inputs it cages, and against lazy_cage's.
``--nested-cages-from`` takes Nested Cages' records of the same inputs from an earlier sweep's JSON
instead of running it again (its result on an input does not change). warpcage and lazy_cage are
each timed as the fastest of ``--repeats`` calls (default 2): one call alone was seen to take twice
as long right after a peer's.

``large``: models of 24k-80k faces with thin parts and overlaps at 10000 cage faces, warpcage's
best of three warm runs beside one lazy_cage run.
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
from benchmark import evaluate_cage, make_runner  # noqa: E402
from common import machine_info, models_folder  # noqa: E402
from variants import VARIANTS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODELS = models_folder()
TARGETS = [150, 300, 1500, 3000]


def _cases_of_models(names):
    import warpcage

    for name in names:
        V, F = warpcage.load_mesh(MODELS / f"{name}.ply")
        yield name, V, F


def _sample_meshes():
    import pymeshlab
    import warpcage

    folder = Path(pymeshlab.__file__).parent / "tests" / "sample_meshes"
    for path in sorted(folder.glob("*")):
        if path.suffix in (".obj", ".ply", ".stl", ".off"):
            try:
                yield f"pymeshlab/{path.stem}", *warpcage.load_mesh(path)
            except warpcage.InputError:
                continue


def run_models(args) -> dict:
    import warpcage

    names = (args.models.split(",") if args.models
             else [m["name"] for m in json.loads((MODELS / "manifest.json").read_text())])
    rows = []
    for name, V, F in _cases_of_models(names):
        for target in TARGETS:
            for weights in ("tight", "loose"):
                tic = time.perf_counter()
                result = warpcage.generate_cage(V, F, vertices=target, weights=weights, device="cpu")
                seconds = time.perf_counter() - tic
                cage_V, cage_F = result.numpy()
                evaluation = evaluate_cage(cage_V, cage_F, V, F)
                report = result.report
                rows.append({"model": name, "faces": len(F), "target": target, "weights": weights,
                             "strategy": report.strategy, "attempts": [a["strategy"] for a in report.attempts],
                             "valid": bool(result.valid), "audit_valid": evaluation["audit"]["valid"],
                             "vertices": len(cage_V), "model_to_cage_max": evaluation.get("model_to_cage_max"),
                             "model_to_cage_mean": evaluation.get("model_to_cage_mean"),
                             "min_angle": report.quality.get("min_angle"), "seconds": round(seconds, 3)})
                print(json.dumps(rows[-1]), flush=True)
    return {"rows": rows}


def run_sweep(args) -> dict:

    warp_run = make_runner("warpcage-cpu")
    peer = None if args.no_peer else make_runner("lazy_cage")
    nested = _nested_cages_runner(args.peer_timeout) if args.nested_cages else None
    names = [m["name"] for m in json.loads((MODELS / "manifest.json").read_text()) if m["faces"] <= args.max_faces
             and (args.models is None or m["name"] in args.models.split(","))]
    variants = VARIANTS if args.variants is None else {k: VARIANTS[k] for k in args.variants.split(",") if k}
    rows = []

    def cases():
        for name, V, F in _cases_of_models(names):
            yield name, V, F
            for variant, make in variants.items():
                yield f"{name}/{variant}", *make(V, F)
        if args.samples:
            yield from _sample_meshes()

    earlier = _earlier_rows(args.nested_cages_from)
    for name, V, F in cases():
        faces = int(min(1000, 0.4 * len(F)))
        row = {"model": name, "faces": len(F), "cage_faces": faces}
        for method, run in (("warpcage", warp_run), ("lazy_cage", peer), ("nested_cages", nested)):
            if run is None:
                continue
            tic = time.perf_counter()
            try:
                seconds, (cage_V, cage_F, extra) = _fastest(run, V, F, faces,
                                                            1 if method == "nested_cages" else args.repeats)
                evaluation = evaluate_cage(cage_V, cage_F, V, F)
                row[method] = {"seconds": round(seconds, 3), "valid": evaluation["audit"]["valid"],
                               "made_faces": int(len(cage_F)),
                               "max": evaluation.get("model_to_cage_max"), "mean": evaluation.get("model_to_cage_mean"),
                               "max_exposed": evaluation.get("model_to_cage_max_exposed"),
                               **({"strategy": extra["strategy"], "self_valid": extra["self_valid"],
                                   "stages": {k: round(v, 3) for k, v in extra["stages"].items()},
                                   "attempts": extra["attempts"]} if extra else {})}
            except Exception as exc:  # a peer that fails is a result too
                row[method] = {"seconds": round(time.perf_counter() - tic, 3), "valid": False,
                               "error": f"{type(exc).__name__}: {str(exc)[:120]}"}
        if nested is None and (name, len(F), faces) in earlier:
            row["nested_cages"] = {**earlier[name, len(F), faces], "from": str(args.nested_cages_from)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return {"rows": rows, "summary": summarize_sweep(rows), "tightness": summarize_tightness(rows)}


def _fastest(run, V, F, faces: int, repeats: int):
    """``(seconds, result)`` of the fastest of ``repeats`` calls ``run(V, F, faces)`` (the last result)."""
    times = []
    for _ in range(repeats):
        tic = time.perf_counter()
        result = run(V, F, faces)
        times.append(time.perf_counter() - tic)
    return min(times), result


def _earlier_rows(path: Path | None) -> dict:
    """Nested Cages' records of an earlier sweep (``--nested-cages-from``), by (model, faces, cage
    faces): its result on an input is the same in every run, so a sweep of warpcage alone can still
    be compared with it."""
    if path is None:
        return {}
    rows = json.loads(Path(path).read_text())["rows"]
    return {(r["model"], r["faces"], r["cage_faces"]): r["nested_cages"] for r in rows if "nested_cages" in r}


LARGE_CASES = [("hook", "overlap"), ("beetle", None), ("hand_smpl", "overlap"), ("camelhead", "overlap"),
               ("bunny_raw_zipper", "overlap"), ("hook", None)]


def run_large(args) -> dict:
    """Models of 24k-80k faces (thin parts, overlaps) at 10000 cage faces: warpcage's best of three
    warm runs, lazy_cage once, in the same process."""
    warp_run = make_runner("warpcage-cpu")
    peer = None if args.no_peer else make_runner("lazy_cage")
    rows = []
    for name, variant in LARGE_CASES:
        (_, V, F), = _cases_of_models([name])
        if variant:
            V, F = VARIANTS[variant](V, F)
        row = {"model": f"{name}/{variant}" if variant else name, "faces": len(F), "cage_faces": 10_000}
        seconds, (cage_V, cage_F, extra) = _fastest(warp_run, V, F, 10_000, 3)
        evaluation = evaluate_cage(cage_V, cage_F, V, F)
        row["warpcage"] = {"seconds": round(seconds, 3), "valid": evaluation["audit"]["valid"],
                           "max": evaluation.get("model_to_cage_max"), "mean": evaluation.get("model_to_cage_mean"),
                           "strategy": extra["strategy"], "self_valid": extra["self_valid"],
                           "stages": {k: round(v, 3) for k, v in extra["stages"].items()}}
        if peer is not None:
            tic = time.perf_counter()
            try:
                cage_V, cage_F, _ = peer(V, F, 10_000)
                seconds = time.perf_counter() - tic
                evaluation = evaluate_cage(cage_V, cage_F, V, F)
                row["lazy_cage"] = {"seconds": round(seconds, 3), "valid": evaluation["audit"]["valid"],
                                    "max": evaluation.get("model_to_cage_max"),
                                    "mean": evaluation.get("model_to_cage_mean")}
            except Exception as exc:  # a peer that fails is a result too
                row["lazy_cage"] = {"seconds": round(time.perf_counter() - tic, 3), "valid": False,
                                    "error": f"{type(exc).__name__}: {str(exc)[:120]}"}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return {"rows": rows, "summary": summarize_sweep(rows)}


def _nested_cages_runner(timeout: float):
    """Nested Cages at one level, in a subprocess of its own under ``timeout`` seconds: ``run(V, F,
    faces) -> (V, F, {})``, raising where it crashes, hangs or fails."""

    code = ("import sys, numpy as np, nested_cages\n"
            "d = np.load(sys.argv[1])\n"
            "levels = nested_cages.nested_cages(np.asfortranarray(d['V'], dtype=np.float64),\n"
            "    np.asfortranarray(d['F'], dtype=np.int32), num_faces=[int(d['faces'])])\n"
            "np.savez(sys.argv[2], V=np.asarray(levels[0][0]), F=np.asarray(levels[0][1]))\n")

    def run(V, F, faces):
        with tempfile.TemporaryDirectory() as folder:
            given, made = Path(folder) / "in.npz", Path(folder) / "out.npz"
            np.savez(given, V=V, F=F, faces=faces)
            try:
                done = subprocess.run([sys.executable, "-c", code, str(given), str(made)], capture_output=True,
                                      text=True, timeout=timeout)
            except subprocess.TimeoutExpired:
                raise TimeoutError(f"no cage within {timeout:g} s") from None
            if done.returncode != 0 or not made.exists():
                tail = (done.stderr.strip().splitlines() or [f"exit code {done.returncode}"])[-1]
                raise RuntimeError(tail[:200])
            out = np.load(made)
            return out["V"], out["F"], {}

    return run


def summarize_tightness(rows) -> dict:
    """warpcage's max model-to-cage distance against Nested Cages' (on the inputs it cages: valid by
    the audit) and lazy_cage's, all valid cages of the same inputs and face budgets."""
    ours = {r["model"]: r["warpcage"] for r in rows if r["warpcage"].get("valid")}
    out = {"warpcage_median_max": float(np.median([o["max"] for o in ours.values()])) if ours else None}
    for peer in ("nested_cages", "lazy_cage"):
        pairs = [(ours[r["model"]]["max"], r[peer]["max"]) for r in rows
                 if r["model"] in ours and r.get(peer, {}).get("valid")]
        tried = sum(peer in r for r in rows)
        if not tried:
            continue
        out[peer] = {"tried": tried, "valid": len(pairs),
                     "median_max": float(np.median([p for _, p in pairs])) if pairs else None,
                     "warpcage_median_max_on_these": float(np.median([w for w, _ in pairs])) if pairs else None,
                     "warpcage_at_or_below": int(sum(w <= p for w, p in pairs))}
    sized = [r["warpcage"]["made_faces"] / r["cage_faces"] for r in rows if r["model"] in ours
             and "made_faces" in r["warpcage"]]
    if sized:  # the final size against the face budget asked for
        out["warpcage_faces_over_asked"] = {"median": float(np.median(sized)), "max": float(np.max(sized)),
                                            "min": float(np.min(sized)),
                                            "within_10_percent": int(sum(abs(x - 1.0) <= 0.1 + 1e-9 for x in sized)),
                                            "cases": len(sized)}
    return out


def summarize_sweep(rows) -> dict:
    ours = [r["warpcage"] for r in rows]
    valid = [o for o in ours if o["valid"]]
    both = [r for r in rows if r["warpcage"]["valid"] and r.get("lazy_cage", {}).get("valid")]
    out = {
        "models": len(rows),
        "valid": len(valid),
        "hull": sum(o.get("strategy") == "hull" for o in valid),
        "strategies": {s: sum(o.get("strategy") == s for o in valid) for s in ("paper", "envelope", "hull")},
        "median_max": float(np.median([o["max"] for o in valid])) if valid else None,
    }
    for start in ("paper", "envelope", "hull"):  # lazy_cage's time over ours, per start of our cage
        ratios = [r["lazy_cage"]["seconds"] / r["warpcage"]["seconds"] for r in rows
                  if r["warpcage"]["valid"] and r["warpcage"].get("strategy") == start and "lazy_cage" in r]
        if ratios:
            out[f"{start}_time_ratio"] = {"cases": len(ratios), "median": float(np.median(ratios)),
                                          "min": float(np.min(ratios)), "at_least_2x": int(sum(x >= 2 for x in ratios))}
        maxima = [o["max"] for o in valid if o.get("strategy") == start]
        exposed = [o["max_exposed"] for o in valid if o.get("strategy") == start and o.get("max_exposed") is not None]
        if maxima:
            out[f"{start}_max_distance"] = {"median": float(np.median(maxima)),
                                            "above_8_percent": int(sum(m > 0.08 for m in maxima)),
                                            "median_exposed": float(np.median(exposed)) if exposed else None,
                                            "exposed_above_8_percent": int(sum(m > 0.08 for m in exposed))}
    ratios = [r["lazy_cage"]["seconds"] / r["warpcage"]["seconds"] for r in rows
              if r["warpcage"]["valid"] and "lazy_cage" in r]
    if ratios:
        out["time_ratio_all_valid"] = {"cases": len(ratios), "median": float(np.median(ratios))}
    # an envelope cage after a failed attempt of another start: the whole run against its envelope
    # attempts alone (what --strategy envelope costs: it makes the same tries); and how many
    # envelope cages took more than one envelope try
    envelope_cages = [o for o in valid if o.get("strategy") == "envelope"]
    wasted = [sum(a["seconds"] for a in o["attempts"]) / sum(a["seconds"] for a in o["attempts"]
                                                          if a["strategy"] == "envelope")
              for o in envelope_cages if any(a["strategy"] != "envelope" for a in o.get("attempts", []))]
    out["envelope_after_a_failed_start"] = {
        "cases": len(wasted), "median_cost_over_envelope_alone": float(np.median(wasted)) if wasted else None,
        "max": float(np.max(wasted)) if wasted else None}
    out["envelope_cages_after_several_tries"] = sum(sum(a["strategy"] == "envelope" for a in o.get("attempts", [])) > 1
                                                    for o in envelope_cages)
    stages = {}
    for o in valid:
        for k, v in o.get("stages", {}).items():
            stages.setdefault(k, []).append(v)
    out["median_stage_seconds"] = {k: round(float(np.median(v)), 4) for k, v in stages.items()}
    if both:
        out["both_valid"] = len(both)
        out["peer_valid"] = sum(bool(r.get("lazy_cage", {}).get("valid")) for r in rows)
        out["median_max_peer"] = float(np.median([r["lazy_cage"]["max"] for r in both]))
        out["median_max_ours_same_models"] = float(np.median([r["warpcage"]["max"] for r in both]))
        out["tighter"] = sum(r["warpcage"]["max"] < r["lazy_cage"]["max"] for r in both)
        out["median_time_ratio_peer_over_ours"] = float(np.median([r["lazy_cage"]["seconds"] / r["warpcage"]["seconds"]
                                                                   for r in both]))
    return out


def _machine() -> str:
    info = machine_info({})
    return (f"{info['cpu']}, {info['usable_cores']} cores, Python {info['python']}, Warp CPU device, "
            f"commit {info['git_commit'][:7]}")


def write(out: Path, kind: str, payload: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    payload = {"machine": _machine(), "date": time.strftime("%Y-%m-%d"), **payload}
    (out / f"{kind}.json").write_text(json.dumps(payload, indent=1) + "\n")
    title = {"models": "Shared models at every size", "sweep": "Sweep against lazy_cage",
             "large": "Models of 24k-80k faces at 10000 cage faces, against lazy_cage"}[kind]
    if "tightness" in payload:
        title += " and Nested Cages"
    lines = [f"# {title}", "",
             f"Machine: {payload['machine']}. Date: {payload['date']}. Distances: max/mean from the model's vertices "
             "to the cage, of the bounding-box diagonal (`exposed`: the max over the vertices inside no other part "
             "of the model); `audit`: the independent check (`warpcage.audit`).", ""]
    if kind == "models":
        lines += ["| model | faces | target | weights | strategy (attempts) | valid / audit | vertices | max | mean "
                  "| min angle | s |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in payload["rows"]:
            lines.append(f"| {r['model']} | {r['faces']} | {r['target']} | {r['weights']} | "
                         f"{r['strategy']} ({', '.join(r['attempts'])}) "
                         f"| {r['valid']} / {r['audit_valid']} | {r['vertices']} | {r['model_to_cage_max']:.4f} | "
                         f"{r['model_to_cage_mean']:.4f} | {r['min_angle']:.1f} | {r['seconds']:.2f} |")
    else:
        s = payload["summary"]
        lines += ["```", json.dumps({**s, **({"tightness": payload["tightness"]} if "tightness" in payload else {})},
                                    indent=1), "```", "",
                  "| model | faces | cage faces | warpcage strategy | faces made | valid | max | exposed | s "
                  "| lazy_cage valid | max | s | nested_cages valid | max | s |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in payload["rows"]:
            w, p, n = r["warpcage"], r.get("lazy_cage", {}), r.get("nested_cages", {})
            lines.append(f"| {r['model']} | {r['faces']} | {r['cage_faces']} | {w.get('strategy', '-')} | "
                         f"{w.get('made_faces', '-')} | {w['valid']} | "
                         f"{w.get('max') or float('nan'):.4f} | {w.get('max_exposed') or float('nan'):.4f} | "
                         f"{w['seconds']:.2f} | {p.get('valid', '-')} | "
                         f"{p.get('max') or float('nan'):.4f} | {p.get('seconds', float('nan')):.2f} | "
                         f"{n.get('valid', '-')} | {n.get('max') or float('nan'):.4f} | "
                         f"{n.get('seconds', float('nan')):.2f} |")
    (out / f"{kind}.md").write_text("\n".join(lines) + "\n")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("kind", choices=["models", "sweep", "large"])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks" / "envelope")
    parser.add_argument("--models", default=None, help="comma-separated names (models and sweep runs)")
    parser.add_argument("--no-peer", action="store_true", help="skip lazy_cage (sweep run)")
    parser.add_argument("--max-faces", type=int, default=60_000, help="largest shared model in the sweep")
    parser.add_argument("--nested-cages", action="store_true", help="Nested Cages as a second peer (sweep run)")
    parser.add_argument("--peer-timeout", type=float, default=300.0, help="seconds per Nested Cages call")
    parser.add_argument("--repeats", type=int, default=2,
                        help="warpcage and lazy_cage: the fastest of this many calls (Nested Cages: one)")
    parser.add_argument("--nested-cages-from", type=Path, default=None, metavar="JSON",
                        help="Nested Cages' records from an earlier sweep's JSON, for the same inputs (sweep run)")
    parser.add_argument("--variants", default=None, help="comma-separated variants of the sweep (default: all)")
    parser.add_argument("--no-samples", dest="samples", action="store_false", help="leave out pymeshlab's samples")
    args = parser.parse_args()
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    payload = {"models": run_models, "sweep": run_sweep, "large": run_large}[args.kind](args)
    write(args.out, args.kind, payload)
    return 0


if __name__ == "__main__":
    sys.exit(main())
