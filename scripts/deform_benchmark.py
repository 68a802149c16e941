"""Time binding and deformation by mean value and Green coordinates.

For each model (the bundled Spot, 5856 faces; igea, 268k faces, from the models folder when
present) a cage of about 300 vertices is built with ``warpcage.generate_cage``, then the model is
bound to it by each method and moved by a random smooth deformation of the cage. Reported per
model and method: bind seconds, deform seconds (median of repeats) with the cage as a
``wp.array`` (one launch, synchronized) and as numpy (upload, launch and download), the binding's
memory, and the error of the rest cage's reproduction, relative to the model's diagonal.

    python scripts/deform_benchmark.py                    # CPU device, writes docs/benchmarks/deform/
    python scripts/deform_benchmark.py --device cuda:0 --out /tmp/deform_gpu

The models folder is ``WARPCAGE_MODELS``, default ``../shared/models`` beside the repository.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
import warp as wp

import warpcage
from warpcage.data import bundled_model
from warpcage.deform import METHODS
from warpcage.device import resolve_device

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO_ROOT as REPO, machine_info, models_folder  # noqa: E402

MODELS = models_folder()


def timed(function, repeats: int = 1):
    """Median seconds of ``repeats`` calls, and the last result."""
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        wp.synchronize()
        seconds.append(time.perf_counter() - start)
    return float(np.median(seconds)), result


def run_model(name: str, path: str, cage_vertices: int, device: str, repeats: int) -> list[dict]:
    V, F = warpcage.load_mesh(path)
    cage = warpcage.generate_cage(V, F, vertices=cage_vertices, device=device)
    if not cage.valid:
        raise SystemExit(f"{name}: no valid cage ({cage.report.status})")
    cage_V, cage_F = cage.numpy()
    diagonal = float(np.linalg.norm(V.max(0) - V.min(0)))
    moved_cage = cage_V + 0.05 * diagonal * np.sin(3.0 * cage_V / diagonal)
    rows = []
    for method in METHODS:
        bind_s, binding = timed(partial(warpcage.bind, V, cage_V, cage_F, method=method, device=device))
        error = np.abs(warpcage.deform(binding, cage_V) - V).max() / diagonal
        with wp.ScopedDevice(device):
            cage_array = wp.array(moved_cage, dtype=wp.vec3)
            out = wp.empty(len(V), dtype=wp.vec3)
        warpcage.deform(binding, cage_array, out=out)  # loads the module
        device_s, _ = timed(partial(warpcage.deform, binding, cage_array, out=out), repeats)
        numpy_s, _ = timed(partial(warpcage.deform, binding, moved_cage), repeats)
        rows.append(dict(model=name, faces=len(F), vertices=len(V), cage_vertices=len(cage_V),
                         cage_faces=len(cage_F), method=method, bind_s=bind_s, deform_device_s=device_s,
                         deform_numpy_s=numpy_s, binding_mib=binding.nbytes / 2**20, reproduction_error=float(error)))
        print(f"{name} {method}: bind {bind_s:.2f} s, deform {device_s * 1e3:.1f} ms (wp.array) "
              f"{numpy_s * 1e3:.1f} ms (numpy), {binding.nbytes / 2**20:.1f} MiB, error {error:.1e}", flush=True)
        del binding
    return rows


def write_results(rows: list[dict], device: str, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    machine = f"{machine_info()['cpu']} ({os.cpu_count()} cores, shared), Warp {wp.config.version}, device {device}"
    (out / "results.json").write_text(json.dumps({"machine": machine, "rows": rows}, indent=1) + "\n")
    lines = [
        "# Deformation benchmark",
        "",
        f"`python scripts/deform_benchmark.py` on {machine}. Cages of about 300 vertices built by",
        "`generate_cage`; deform times are medians, with the deformed cage as a `wp.array` (one kernel",
        "launch, synchronized) and as numpy (upload, launch, download). Error: largest distance between",
        "the model and its reproduction by the rest cage, relative to the model's bounding-box diagonal.",
        "",
        "| model | faces | vertices | cage V / F | method | bind (s) | deform, wp.array (ms) | deform, numpy (ms) "
        "| binding (MiB) | error |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['model']} | {r['faces']} | {r['vertices']} | {r['cage_vertices']} / {r['cage_faces']} | "
                     f"{r['method']} | {r['bind_s']:.2f} | {r['deform_device_s'] * 1e3:.1f} | "
                     f"{r['deform_numpy_s'] * 1e3:.1f} | {r['binding_mib']:.1f} | {r['reproduction_error']:.1e} |")
    (out / "results.md").write_text("\n".join(lines) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", help="Warp device (default cpu)")
    parser.add_argument("--cage-vertices", type=int, default=300, help="target cage size (default 300)")
    parser.add_argument("--repeats", type=int, default=5, help="deform calls timed per case (default 5)")
    parser.add_argument("--out", default=str(REPO / "docs" / "benchmarks" / "deform"), help="results folder")
    args = parser.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    device = resolve_device(args.device)
    models = [("spot", bundled_model())]
    if (MODELS / "igea.ply").is_file():
        models.append(("igea", str(MODELS / "igea.ply")))
    else:
        print(f"igea skipped: no {MODELS / 'igea.ply'}")
    rows = [row for name, path in models for row in run_model(name, path, args.cage_vertices, device, args.repeats)]
    write_results(rows, device, Path(args.out))


if __name__ == "__main__":
    main()
