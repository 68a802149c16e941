"""Peak host memory of ``generate_cage`` against the model's size: the bound per million faces.

Shared models subdivided in memory (``common.subdivide``, each level four times the faces) to about
0.1M, 0.4M, 1M, 1.7M and 2.5M faces. Each case runs in a process of its own, which reads the model
from a ``.npz`` file (so that the subdivision's temporaries are not counted), and records its resident
memory after the imports and a warm-up run on a small model (the fixed cost: Python, Warp, the
loaded kernels), after loading the model, and its peak (``ru_maxrss``) after ``generate_cage``
with the default options. Writes ``docs/benchmarks/memory/results.json`` and ``results.md``.

    python scripts/memory_bounds.py [--device cpu]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO_ROOT, load_model, machine_info  # noqa: E402

OUT = REPO_ROOT / "docs" / "benchmarks" / "memory"
CASES = ("bunny_x16", "bunny_x64", "hand_smpl_x64", "bunny_x256", "beetle_x64")  # 0.11M to 2.47M faces


def model(name: str):
    """``NAME_xK``: the shared model NAME subdivided until it has K times its faces."""
    import numpy as np

    from common import subdivide

    base, _, times = name.rpartition("_x")
    V, F = load_model(base)
    for _ in range(int(round(np.log(int(times)) / np.log(4)))):
        V, F = subdivide(V, F)
    return V, F


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def child(path: str, device: str) -> dict:
    import numpy as np
    import warp as wp

    wp.config.quiet = True
    import warpcage

    sys.path.insert(0, str(REPO_ROOT / "tests"))
    from synthetic import perturbed_sphere

    warpcage.generate_cage(*perturbed_sphere(1, subdivisions=3), vertices=100, device=device)  # kernels loaded
    fixed = rss_mb()
    data = np.load(path)
    V, F = data["V"], data["F"]
    loaded = rss_mb()
    tic = time.perf_counter()
    result = warpcage.generate_cage(V, F, device=device)
    seconds = time.perf_counter() - tic
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"faces": int(len(F)), "vertices": int(len(V)), "fixed_mb": round(fixed, 1), "loaded_mb": round(loaded, 1),
            "peak_mb": round(peak, 1), "report_peak_host_mb": result.report.memory["peak_host_mb"],
            "valid": bool(result.valid), "strategy": result.report.strategy, "seconds": round(seconds, 2)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(args.child, args.device)))
        return 0
    import numpy as np

    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for name in CASES:
            path = Path(folder) / f"{name}.npz"
            V, F = model(name)
            np.savez(path, V=V, F=F)
            del V, F
            done = subprocess.run([sys.executable, __file__, "--device", args.device, "--child", str(path)],
                                  capture_output=True, text=True)
            row = {"model": name, **(json.loads(done.stdout.strip().splitlines()[-1]) if done.returncode == 0 else
                                     {"error": (done.stderr.strip().splitlines() or ["?"])[-1]})}
            if "peak_mb" in row:
                above = (row["peak_mb"] - row["fixed_mb"]) / (row["faces"] / 1e6)
                row["above_fixed_mb_per_million_faces"] = round(above, 1)
            print(json.dumps(row), flush=True)
            rows.append(row)
    write(rows, args.device)
    return 0


def write(rows: list[dict], device: str) -> None:
    info = machine_info()
    machine = (f"{info['cpu']} ({info['usable_cores']} cores, {info['ram_gib']} GiB), Warp {info['warp']} on {device}, "
               f"Python {info['python']}, commit {(info['git_commit'] or '?')[:7]}")
    good = [r for r in rows if "peak_mb" in r]
    bound = max(r["above_fixed_mb_per_million_faces"] for r in good) if good else None
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "results.json").write_text(json.dumps({"machine": machine, "device": device, "rows": rows,
                                                  "bound_mb_per_million_faces": bound}, indent=1) + "\n")
    lines = ["# Peak host memory against model size", "",
             f"{machine}. `python scripts/memory_bounds.py`: each model in a process of its own, read from a "
             "`.npz` file; `generate_cage` with the default options. Fixed: resident memory after the imports and a "
             "warm-up run (Python, Warp, the loaded kernels); loaded: after reading the model; peak: `ru_maxrss` at "
             "the end (what the report's `memory.peak_host_mb` says).", "",
             "| model | faces | strategy | valid | s | fixed MB | loaded MB | peak MB "
             "| (peak - fixed) MB per 1M faces |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['model']} | | | error: {r['error']} | | | | | |")
            continue
        lines.append(f"| {r['model']} | {r['faces']:,} | {r['strategy']} | {r['valid']} | {r['seconds']:.1f} | "
                     f"{r['fixed_mb']:.0f} | {r['loaded_mb']:.0f} | {r['peak_mb']:.0f} | "
                     f"{r['above_fixed_mb_per_million_faces']:.0f} |")
    if bound is not None:
        lines += ["", f"Bound: peak host memory <= fixed + {bound:.0f} MB per million input faces on these cases."]
    (OUT / "results.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(main())
