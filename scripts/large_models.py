"""``generate_cage`` end to end on large models: igea subdivided once (1.1M faces) and twice (4.3M).

Each case runs in its own process (so that peak memory is the case's own): load (the subdivision is
made in memory, not timed), every stage of the pipeline as the report times it, and the peak host
memory of the process. Writes a JSON file and a Markdown table.

``--input warp`` (the default on a GPU) gives ``generate_cage`` the model as ``wp.array``s already on
the device (uploaded before the clock starts), as a GPU pipeline holds its data: the clean-up then
runs on the device (``warpcage.device_cleanup``) and the model stays there. ``--input numpy`` (the
default on the CPU) gives numpy arrays. Either way, one more process per model times the clean-up
alone, on the host (``mesh.clean_mesh``) and on the device from ``wp.array``s
(``device_cleanup.clean_device_mesh``, after one untimed call), and checks that both give the same
mesh: the JSON's ``cleanup`` rows.

Usage::

    python scripts/large_models.py [--device cpu] [--input numpy|warp] [--decimators pymeshlab,warp]
                                   [--no-cleanup] [--out docs/benchmarks/large/cpu]
    python scripts/large_models.py --cli [--out docs/benchmarks/large/cli-cpu]

``--cli`` times ``warpcage generate`` as a user runs it instead: the model written once as binary
PLY, then one ``python -m warpcage.cli generate MODEL.ply -o cage.obj --report r.json`` per case, wall
clock from start to exit (imports, reading, every stage, writing), peak memory from the process's
own resource usage.

On a CUDA device an untimed run of the base model first compiles every kernel (Warp caches them for
the cases' processes), and each row also gives the peak of Warp's CUDA memory pool.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

ROOT = Path(__file__).resolve().parents[1]
CASES = [("igea_x4", 10_000), ("igea_x4", 20_000), ("igea_x16", 10_000), ("igea_x16", 20_000)]


def run_case(name: str, vertices: int, device: str, given: str = "numpy", decimator: str = "pymeshlab") -> dict:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    import warpcage
    from common import load_model

    V, F = load_model(name)
    faces = len(F)
    if given == "warp":  # the model on the device before the clock starts, as a GPU pipeline holds it
        import numpy as np

        V = wp.array(V, dtype=wp.vec3d, device=device)
        F = wp.array(F.astype(np.int32), dtype=wp.vec3i, device=device)
        wp.synchronize_device(device)
    tic = time.perf_counter()
    result = warpcage.generate_cage(V, F, vertices=vertices, device=device, decimator=decimator)
    seconds = time.perf_counter() - tic
    report = result.report
    return {"model": name, "faces": int(faces), "vertices": vertices, "input": given, "valid": bool(result.valid),
            "decimator": report.initial_cage.get("decimator"),
            "strategy": report.strategy, "attempts": [a["strategy"] for a in report.attempts],
            "cage_vertices": report.final_cage["vertices"], "seconds": round(seconds, 2),
            "stages": report.seconds, "model_to_cage_max": report.distances.get("model_to_cage_max"),
            "min_angle": report.quality.get("min_angle"),
            "peak_rss_mb": report.memory["peak_host_mb"], "peak_device_mb": report.memory["peak_device_mb"]}


def run_cleanup_case(name: str, device: str) -> dict:
    """The clean-up alone on one model: the host's and the device's from ``wp.array``s (warm), and
    whether they give the same mesh and record."""
    import numpy as np
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from common import load_model
    from warpcage.device_cleanup import clean_device_mesh, device_arrays
    from warpcage.mesh import clean_mesh

    V, F = load_model(name)
    dV, dF = wp.array(V, dtype=wp.vec3d, device=device), wp.array(F.astype(np.int32), dtype=wp.vec3i, device=device)
    tetrahedron = (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]), np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2],
                                                                                    [1, 2, 3]], dtype=np.int32))
    clean_device_mesh(*device_arrays(wp.array(tetrahedron[0], dtype=wp.vec3d, device=device),  # loads the kernels
                                     wp.array(tetrahedron[1], dtype=wp.vec3i, device=device)))
    wp.synchronize_device(device)
    tic = time.perf_counter()
    points, tris, record = clean_device_mesh(*device_arrays(dV, dF))
    wp.synchronize_device(device)
    seconds = time.perf_counter() - tic
    tic = time.perf_counter()
    host_V, host_F, host = clean_mesh(V, F)
    host_seconds = time.perf_counter() - tic
    same = bool(np.array_equal(points.numpy(), host_V) and np.array_equal(tris.numpy(), host_F)
                and record.as_dict() == host.as_dict())
    return {"model": name, "faces": int(len(F)), "vertices": int(len(V)), "valid": same, "seconds": round(seconds, 3),
            "host_seconds": round(host_seconds, 3), "what": "clean-up alone: seconds on the device from wp.arrays, "
            "host_seconds mesh.clean_mesh; valid: the same mesh and record"}


def run_cli_case(name: str, vertices: int, device: str, folder: Path) -> dict:
    """``warpcage generate`` on the model written as PLY in ``folder``, in a process of its own."""
    import os

    model = folder / f"{name}.ply"
    if not model.exists():
        from common import load_model
        from warpcage.mesh import save_mesh

        save_mesh(model, *load_model(name))
    report_path, cage = folder / f"{name}-{vertices}.json", folder / f"{name}-{vertices}.obj"
    command = [sys.executable, "-m", "warpcage.cli", "generate", str(model), "-o", str(cage), "--vertices",
               str(vertices), "--device", device, "-q", "--report", str(report_path)]
    tic = time.perf_counter()
    child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(child.pid, 0)
    seconds = time.perf_counter() - tic
    code = os.waitstatus_to_exitcode(status)
    if code not in (0, 1) or not report_path.exists():
        return {"model": name, "vertices": vertices, "error": child.stderr.read().decode().strip().splitlines()[-1:]}
    report = json.loads(report_path.read_text())
    return {"model": name, "faces": report["input"]["input_faces"], "vertices": vertices, "valid": code == 0,
            "strategy": report["strategy"], "attempts": [a["strategy"] for a in report["attempts"]],
            "cage_vertices": report["final_cage"]["vertices"], "seconds": round(seconds, 2),
            "stages": report["seconds"], "model_to_cage_max": report["distances"]["model_to_cage_max"],
            "min_angle": report["quality"]["min_angle"], "peak_rss_mb": round(usage.ru_maxrss / 1024.0, 1),
            "model_file_mb": round(model.stat().st_size / 2**20, 1)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks" / "large" / "cpu")
    parser.add_argument("--input", choices=("numpy", "warp"), default=None,
                        help="the model as numpy arrays or as wp.arrays on the device (default: warp on a GPU)")
    parser.add_argument("--cli", action="store_true", help="time `warpcage generate` on PLY files, end to end")
    parser.add_argument("--decimators", default="pymeshlab",
                        help="each case once per decimator of this comma list (pymeshlab, warp)")
    parser.add_argument("--no-cleanup", action="store_true", help="leave out the clean-up's rows")
    parser.add_argument("--case", default=None, help=argparse.SUPPRESS)  # one case, in a child process
    args = parser.parse_args()
    if args.cli and args.out == parser.get_default("out"):
        args.out = args.out.with_name("cli-" + args.out.name)
    given = args.input or ("numpy" if args.device == "cpu" else "warp")
    if args.case:
        name, vertices = args.case.split(":")
        if vertices == "cleanup":
            row = run_cleanup_case(name, args.device)
        else:
            row = run_case(name, int(vertices), args.device, given, args.decimators)
        print(json.dumps(row))
        return 0
    rows = []
    cases = list(CASES)
    if args.device != "cpu":
        cases.insert(0, ("igea_x4", 2_500))  # compiles the kernels (cached for the timed cases); not reported
    folder = None
    if args.cli:
        import tempfile

        folder = Path(tempfile.mkdtemp(prefix="warpcage-large-"))
    decimators = args.decimators.split(",")
    for (name, vertices), decimator in ((case, d) for case in cases for d in decimators):
        if args.cli:
            row = run_cli_case(name, vertices, args.device, folder)
            print(json.dumps(row), flush=True)
            if (name, vertices) in CASES:
                rows.append(row)
            continue
        row = _child(args.device, given, name, vertices, decimator)
        print(json.dumps(row), flush=True)
        if (name, vertices) in CASES:
            rows.append(row)
    _write(args, given, rows, [])  # the cases' records, before the clean-up's
    cleanup = []
    if not args.cli and not args.no_cleanup:
        for name in dict.fromkeys(name for name, _ in CASES):
            cleanup.append(_child(args.device, given, name, "cleanup"))
            print(json.dumps(cleanup[-1]), flush=True)
        _write(args, given, rows, cleanup)
    if folder is not None:
        import shutil

        shutil.rmtree(folder)
    return 0


def _write(args, given: str, rows: list, cleanup: list) -> None:
    """The JSON record (``machine``, ``rows``, ``cleanup``) and the Markdown table."""
    args.out.parent.mkdir(parents=True, exist_ok=True)
    from common import machine_info

    info = machine_info({})
    machine = f"{info['cpu']}, {info['usable_cores']} cores, Warp device {args.device}, commit {info['git_commit'][:7]}"
    if args.device != "cpu":
        import warp as wp

        gpu = wp.get_device(args.device)
        machine = f"{gpu.name} (sm_{gpu.arch}, {gpu.total_memory / 2**30:.0f} GiB), {machine}"
    record = {"machine": machine, "rows": rows, **({"cleanup": cleanup} if cleanup else {})}
    args.out.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")
    title = "`warpcage generate` on the large models as PLY files" if args.cli else "Large models end to end"
    note = ("s: wall clock of the `warpcage generate` process, start to exit (imports, reading the PLY, every "
            "stage, writing the cage and the report); stages: the report's." if args.cli else
            f"s: `generate_cage` from the arrays in memory "
            f"({'wp.arrays on the device' if given == 'warp' else 'numpy'}); stages: the report's.")
    lines = [f"# {title} ({machine})", "", note, "",
             "| model | faces | target | decimator | valid | strategy (attempts) | s | stages (s) | max distance "
             "| peak RSS (MB) | peak GPU pool (MB) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['model']} | | {r['vertices']} | | error: {r['error']} | | | | | | |")
            continue
        stages = ", ".join(f"{k} {v:.1f}" for k, v in r["stages"].items() if k != "total")
        lines.append(f"| {r['model']} | {r['faces']} | {r['vertices']} | {r.get('decimator')} | {r['valid']} | "
                     f"{r['strategy']} "
                     f"({', '.join(r['attempts'])}) | {r['seconds']:.1f} | {stages} | {r['model_to_cage_max']:.4f} | "
                     f"{r['peak_rss_mb']:.0f} | {_gpu_pool(r)} |")
    if cleanup:
        lines += ["", "The clean-up alone (same mesh and record: `same`):", "",
                  "| model | faces | device s (wp.array) | host s (numpy) | same |", "|---|---|---|---|---|"]
        lines += [f"| {c['model']} | {c.get('faces', '')} | {c.get('seconds', c.get('error'))} | "
                  f"{c.get('host_seconds', '')} | {c.get('valid', '')} |" for c in cleanup]
    args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")


def _child(device: str, given: str, name: str, vertices, decimator: str = "pymeshlab") -> dict:
    """One case (or ``"cleanup"``) in a process of its own; its row, or the error it ended with."""
    done = subprocess.run([sys.executable, __file__, "--device", device, "--input", given,
                           "--case", f"{name}:{vertices}",
                           "--decimators", decimator], capture_output=True, text=True)
    if done.returncode == 0:
        return json.loads(done.stdout.strip().splitlines()[-1])
    return {"model": name, "vertices": vertices, "error": done.stderr.strip().splitlines()[-1:]}


def _gpu_pool(row: dict) -> str:
    high = row.get("peak_device_mb")
    return "-" if high is None else f"{high:.0f}"


if __name__ == "__main__":
    sys.exit(main())
