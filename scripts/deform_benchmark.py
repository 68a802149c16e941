"""Time binding and deformation by mean value and Green coordinates, and their peak memory.

The model is igea (268k faces, from the models folder), its cage built by ``generate_cage``
(about 1000 faces, and 600 for the case of the original complaint); the points bound are
sampled uniformly on igea's surface (100k and 1M of them: model vertices, as a finer mesh of it
would have them). Each case runs in a fresh process; its peak memory is the process's largest
resident size during ``bind`` (sampled every 5 ms) less what it held before. Reported per case: bind seconds,
peak memory and the weights' size, deform milliseconds (a ``wp.array`` cage, one launch,
synchronized; median of 5), and for float32 bindings the deformation's difference from float64's
on 20k of the points under a smooth deformation of the cage, relative to the model's diagonal.

    python scripts/deform_benchmark.py                    # CPU device, writes docs/benchmarks/deform/
    python scripts/deform_benchmark.py --device cuda:0 --out /tmp/deform_gpu

The models folder is ``WARPCAGE_MODELS``, default ``../shared/models`` beside the repository.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np
import psutil

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO_ROOT as REPO, machine_info, models_folder  # noqa: E402

# (points, cage faces, method, precision): the target, Green beside it, float64 for the ratio, the complaint
CASES = [(100_000, 1000, "mvc", "float32"), (100_000, 1000, "mvc", "float64"), (1_000_000, 1000, "mvc", "float32"),
         (50_000, 600, "mvc", "float32"), (50_000, 600, "green", "float32"), (100_000, 1000, "green", "float32"),
         (1_000_000, 1000, "green", "float32")]
COMPLAINT = "Green 50k x 600 faces took 159 s and 892 MB (MVC 28 s), on this CPU"
ERROR_POINTS = 20_000


def surface_points(V: np.ndarray, F: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """``count`` points uniform on the mesh's surface."""
    rng = np.random.default_rng(seed)
    area = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    faces = rng.choice(len(F), size=count, p=area / area.sum())
    u, v = rng.random((2, count))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    T = V[F[faces]]
    return T[:, 0] + u[:, None] * (T[:, 1] - T[:, 0]) + v[:, None] * (T[:, 2] - T[:, 0])


class PeakMemory:
    """The largest resident size of this process inside the block, less the size at its start
    (sampled every 5 ms by a thread)."""

    def __enter__(self):
        self.process = psutil.Process()
        self.start = self.process.memory_info().rss
        self.peak, self.running = 0, True
        self.thread = threading.Thread(target=self._sample, daemon=True)
        self.thread.start()
        return self

    def _sample(self) -> None:
        while self.running:
            self.peak = max(self.peak, self.process.memory_info().rss - self.start)
            time.sleep(0.005)

    def __exit__(self, *exc) -> None:
        self.running = False
        self.thread.join()
        self.peak = max(self.peak, self.process.memory_info().rss - self.start)


def run_case(args: tuple) -> dict:
    """One case in its own process: bind, deform, and the float32 error against float64."""
    points_count, cage_faces, method, precision, cage_file, device = args
    import warp as wp

    import warpcage

    wp.config.log_level = wp.LOG_WARNING
    data = np.load(cage_file)
    V, F, cage_V, cage_F = data["V"], data["F"], data[f"cage_V{cage_faces}"], data[f"cage_F{cage_faces}"]
    points = surface_points(V, F, points_count)
    diagonal = float(np.linalg.norm(V.max(0) - V.min(0)))
    moved = cage_V + 0.05 * diagonal * np.sin(3.0 * cage_V / diagonal)
    warpcage.bind(points[:64], cage_V, cage_F, method=method, precision=precision, device=device)  # compiles
    lines = []
    with PeakMemory() as memory:
        start, cpu = time.perf_counter(), time.process_time()
        binding = warpcage.bind(points, cage_V, cage_F, method=method, precision=precision, device=device,
                                progress=lines.append)
        wp.synchronize()
        bind_s, cpu_s = time.perf_counter() - start, time.process_time() - cpu
    peak = memory.peak
    cage = wp.array(moved, dtype=wp.vec3, device=device)
    out = wp.empty(len(points), dtype=wp.vec3, device=device)
    warpcage.deform(binding, cage, out=out)
    seconds = []
    for _ in range(5):
        start = time.perf_counter()
        warpcage.deform(binding, cage, out=out)
        wp.synchronize()
        seconds.append(time.perf_counter() - start)
    row = dict(points=points_count, cage_vertices=len(cage_V), cage_faces=len(cage_F), method=method,
               precision=precision, device=device, bind_s=bind_s, bind_cpu_s=cpu_s,
               pairs_per_cpu_s=points_count * len(cage_F) / cpu_s, load=os.getloadavg()[0],
               peak_mib=peak / 2**20, binding_mib=binding.nbytes / 2**20, deform_ms=1e3 * float(np.median(seconds)),
               progress_lines=len(lines))
    if precision == "float32":
        part = points[:ERROR_POINTS]
        exact = warpcage.bind(part, cage_V, cage_F, method=method, precision="float64", device=device)
        rows32 = warpcage.deform(binding, moved)[:ERROR_POINTS]
        row["error_vs_float64"] = float(np.abs(rows32 - warpcage.deform(exact, moved)).max() / diagonal)
    return row


def make_cages(cage_file: Path, device: str) -> None:
    """igea and its cages of about 1000 and 600 faces, saved once for the cases' processes."""
    import warpcage

    V, F = warpcage.load_mesh(models_folder() / "igea.ply")
    cages = {}
    for faces in sorted({c[1] for c in CASES}):
        result = warpcage.generate_cage(V, F, vertices=faces // 2 + 2, device=device)
        if not result.valid:
            raise SystemExit(f"no valid cage of {faces} faces for igea ({result.report.status})")
        cages[f"cage_V{faces}"], cages[f"cage_F{faces}"] = result.numpy()
    np.savez(cage_file, V=V, F=F, **cages)


def write_results(rows: list[dict], machine: str, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps({"machine": machine, "complaint": COMPLAINT, "rows": rows},
                                                 indent=1) + "\n")
    lines = [
        "# Binding and deformation benchmark",
        "",
        f"`python scripts/deform_benchmark.py` on {machine}. The points are sampled on igea's",
        "surface; its cages were built by `generate_cage`. Each case ran in a fresh process: peak = the",
        "process's largest resident size during `bind` (sampled every 5 ms), less what it held before.",
        "Deform: a `wp.array` cage, one launch (split over the cores on the CPU), median of 5. Error:",
        f"largest distance between the float32 and the float64 binding's deformation of {ERROR_POINTS // 1000}k",
        "of the points under a smooth deformation of the cage, relative to the model's diagonal.",
        f"Before this change: {COMPLAINT}.",
        "",
        "Bind: wall seconds, and CPU seconds of the process (all its threads), which the other work on the",
        "machine inflates less; load: the machine's 1-minute load average at the end of the bind (2 cores).",
        "",
        "| points | cage V / F | method | weights | bind (s) | bind CPU (s) | pairs / CPU s | load | peak (MiB) "
        "| weights (MiB) | deform (ms) | error vs float64 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        error = f"{r['error_vs_float64']:.1e}" if "error_vs_float64" in r else "-"
        lines.append(f"| {r['points']:,} | {r['cage_vertices']} / {r['cage_faces']} | {r['method']} | {r['precision']} "
                     f"| {r['bind_s']:.2f} | {r['bind_cpu_s']:.2f} | {r['pairs_per_cpu_s']:.2e} | {r['load']:.1f} "
                     f"| {r['peak_mib']:.0f} | {r['binding_mib']:.0f} "
                     f"| {r['deform_ms']:.1f} | {error} |")
    (out / "results.md").write_text("\n".join(lines) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", help="Warp device (default cpu)")
    parser.add_argument("--out", default=str(REPO / "docs" / "benchmarks" / "deform"), help="results folder")
    parser.add_argument("--max-points", type=int, default=None, help="skip cases with more points (a quick run)")
    args = parser.parse_args()
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from warpcage.device import resolve_device

    device = resolve_device(args.device)
    machine = (f"{machine_info()['cpu']} ({os.cpu_count()} cores, shared with other work), Warp {wp.config.version}, "
               f"device {device}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cage_file = out / ".cages.npz"
    make_cages(cage_file, device)
    rows = []
    context = multiprocessing.get_context("spawn")
    try:
        for case in CASES:
            if args.max_points and case[0] > args.max_points:
                continue
            with context.Pool(1) as pool:
                row = pool.apply(run_case, ((*case, str(cage_file), device),))
            rows.append(row)
            print(f"{row['points']:>9,} x {row['cage_faces']} {row['method']:5} {row['precision']}: bind "
                  f"{row['bind_s']:.2f} s ({row['bind_cpu_s']:.2f} CPU s, load {row['load']:.1f}), peak "
                  f"{row['peak_mib']:.0f} MiB (weights {row['binding_mib']:.0f}), deform {row['deform_ms']:.1f} ms, "
                  f"error {row.get('error_vs_float64', float('nan')):.1e}", flush=True)
            write_results(rows, machine, out)  # after every case: a long run stopped early keeps what it measured
    finally:
        cage_file.unlink(missing_ok=True)


if __name__ == "__main__":
    main()
