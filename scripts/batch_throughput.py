"""Throughput of ``warpcage batch``: models per minute with 1 and 2 worker processes and through a
2-worker Dask ``LocalCluster``, against the sum of single ``warpcage generate`` runs.

Every configuration is a fresh command in its own process, as a user would run it, over the same
models (by default the ``--count`` smallest shared models by face count) at ``--vertices``. The
cages of every batch are compared byte for byte with those of the 1-worker batch. Writes
``results.json`` and ``results.md`` into ``--out``.

Usage::

    python scripts/batch_throughput.py [--out docs/benchmarks/batch] [--count 8] [--vertices 300]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO_ROOT as ROOT, machine_info, manifest, models_folder  # noqa: E402

MODELS = models_folder()
WARPCAGE = [sys.executable, "-m", "warpcage.cli"]


def timed(command: list[str]) -> tuple[float, int]:
    """Wall seconds and exit code of a command, its output discarded."""
    tic = time.perf_counter()
    code = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode
    return time.perf_counter() - tic, code


def single_runs(models: list[Path], vertices: int, folder: Path) -> dict:
    """One ``warpcage generate`` per model: wall seconds each, and the pipeline's own seconds."""
    runs = {}
    for model in models:
        report = folder / f"{model.stem}.json"
        wall, code = timed([*WARPCAGE, "generate", str(model), "-o", str(folder / f"{model.stem}.ply"),
                            "--vertices", str(vertices), "--device", "cpu", "-q", "--report", str(report)])
        pipeline = json.loads(report.read_text())["seconds"]["total"]
        runs[model.stem] = {"wall": round(wall, 3), "pipeline": pipeline, "exit": code}
        print(f"single {model.stem}: {wall:.2f} s (pipeline {pipeline:.2f} s)", flush=True)
    return runs


def batch_run(models: list[Path], vertices: int, outdir: Path, extra: list[str]) -> dict:
    wall, code = timed([*WARPCAGE, "batch", *map(str, models), "-o", str(outdir), "--vertices", str(vertices),
                        "--device", "cpu", "-q", *extra])
    print(f"batch {' '.join(extra)}: {wall:.2f} s", flush=True)
    return {"wall": round(wall, 3), "exit": code, "models_per_minute": round(60 * len(models) / wall, 2)}


def same_cages(a: Path, b: Path, names: list[str]) -> bool:
    return all((a / f"{n}.ply").exists() == (b / f"{n}.ply").exists()
               and (not (a / f"{n}.ply").exists() or (a / f"{n}.ply").read_bytes() == (b / f"{n}.ply").read_bytes())
               for n in names)


def machine() -> dict:
    info = machine_info()
    return {"cpu": info["cpu"], "cores": info["usable_cores"], "python": info["python"], "warp": info["warp"],
            "device": "Warp CPU device", "load_average_at_end": [round(x, 2) for x in os.getloadavg()]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks" / "batch")
    parser.add_argument("--count", type=int, default=8)
    parser.add_argument("--vertices", type=int, default=300)
    args = parser.parse_args()

    chosen = sorted(manifest(MODELS), key=lambda m: m["faces"])[: args.count]
    models = [MODELS / m["file"] for m in chosen]
    names = [m.stem for m in models]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "single").mkdir()
        singles = single_runs(models, args.vertices, tmp / "single")
        configs = {"1 worker": ["--workers", "1"], "2 workers": ["--workers", "2"],
                   "Dask LocalCluster, 2 workers": ["--scheduler", "local", "--workers", "2"]}
        batches = {}
        for label, extra in configs.items():
            batches[label] = batch_run(models, args.vertices, tmp / label.replace(" ", "_"), extra)
            summary = (tmp / label.replace(" ", "_") / "summary.csv").read_text().splitlines()[1:]
            batches[label]["valid"] = sum(",valid," in line for line in summary)
        first = tmp / "1_worker"
        for label in configs:
            batches[label]["same_cages_as_1_worker"] = same_cages(first, tmp / label.replace(" ", "_"), names)
    single_wall = sum(r["wall"] for r in singles.values())
    pipeline = sum(r["pipeline"] for r in singles.values())
    result = {"machine": machine(), "vertices": args.vertices,
              "models": [{"name": m["name"], "faces": m["faces"]} for m in chosen],
              "single_runs": singles, "sum_single_wall": round(single_wall, 3), "sum_pipeline": round(pipeline, 3),
              "single_models_per_minute": round(60 * len(models) / single_wall, 2), "batches": batches}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(result, indent=1) + "\n")
    (args.out / "results.md").write_text(markdown(result))
    print(markdown(result))


def markdown(r: dict) -> str:
    m = r["machine"]
    one = r["batches"]["1 worker"]["wall"]
    lines = [
        "# Batch throughput", "",
        f"{len(r['models'])} shared models ({', '.join(x['name'] for x in r['models'])}), "
        f"{r['vertices']}-vertex target, on {m['cpu']} ({m['cores']} cores), {m['device']}, Warp {m['warp']}, "
        f"Python {m['python']}. Each line is one fresh command (`python scripts/batch_throughput.py`). "
        f"Load average (1, 5, 15 min) at the end: {', '.join(map(str, m['load_average_at_end']))}: "
        "other processes were competing for the same cores.", "",
        "| how | wall seconds | models per minute | valid cages | cages identical to the 1-worker batch |",
        "|---|---|---|---|---|",
        f"| {len(r['models'])} separate `warpcage generate` runs | {r['sum_single_wall']:.1f} | "
        f"{r['single_models_per_minute']:.1f} | {sum(s['exit'] == 0 for s in r['single_runs'].values())} | - |",
    ]
    for label, b in r["batches"].items():
        lines.append(f"| `warpcage batch`, {label} | {b['wall']:.1f} | {b['models_per_minute']:.1f} | {b['valid']} | "
                     f"{'yes' if b['same_cages_as_1_worker'] else 'NO'} |")
    lines += [
        "",
        f"Sum of the pipeline's own time (`seconds.total` of the single runs' reports): {r['sum_pipeline']:.1f} s. "
        f"Overhead of the separate runs over it: {r['sum_single_wall'] - r['sum_pipeline']:.1f} s "
        f"(imports and kernel loading in every process, file reading and writing); of the 1-worker batch: "
        f"{one - r['sum_pipeline']:.1f} s (one worker started once, the summary, file reading and writing).",
        "",
        "| model | faces | single run, wall s | pipeline s |", "|---|---|---|---|",
    ]
    for model in r["models"]:
        s = r["single_runs"][Path(model["name"]).stem]
        lines.append(f"| {model['name']} | {model['faces']} | {s['wall']:.2f} | {s['pipeline']:.2f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
