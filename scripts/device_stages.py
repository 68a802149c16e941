"""Per-stage timings of the Warp stages on a chosen device, from prepared initial cages.

Decimation (pymeshlab) runs on the CPU only; this script separates it from the rest so that the
Warp stages (offset, resolve, verify, and the shrink-wrap fallback) can be timed and checked on any
Warp device, including a CUDA machine without pymeshlab, on exactly the same inputs.

Usage::

    # on a machine with pymeshlab: decimate (timed), remesh hulls, write the cases
    python scripts/device_stages.py prepare --out .device/cases [--scale]
    # anywhere: run the Warp stages on a device and write the per-stage record (+ positions, .npz)
    python scripts/device_stages.py run --cases .device/cases --device cuda:0 --out cuda.json
    # compare two runs (validity, counts, positions up to float32 rounding)
    python scripts/device_stages.py compare cpu.json cuda.json

``prepare`` copies the model files beside the cases (``CASES_DIR/models``, about 8 MB) so that
``run`` needs nothing else. ``--scale`` adds igea subdivided once (about 1M faces, to a 10k-vertex
cage) and twice (about 4M faces, to 20k); subdivision is repeated on the run side from
``igea.ply`` so that the large models need not be carried. ``run --only NAMES --append`` adds
cases to an earlier record: a large case in its own process has its own peak GPU memory.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import resource
import shutil
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MODELS = Path(os.environ.get("WARPCAGE_MODELS", ROOT / ".." / "shared" / "models")).resolve()

CASES = [  # (model, target vertices, weights)
    *[(name, size, weights) for name in ("bunny", "spot", "hand_smpl", "hook", "three_holes", "fandisk",
                                           "adis16480", "rabbit_parts", "igea")
      for size in (300, 1500) for weights in ("tight", "loose")],
]
SCALE_CASES = [("igea_x4", 10_000, "tight"), ("igea_x16", 20_000, "tight")]
WARP_STAGES = ("bvh", "offset", "resolve", "tighten", "verify")  # load and decimate are host work
FALLBACK_FACES = 300_000  # the shrink-wrap fallback of larger models takes tens of minutes on a CPU


def subdivide(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One midpoint subdivision: every face into four; the surface is unchanged."""
    edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    m = inverse.reshape(3, -1).T + len(V)
    V = np.concatenate([V, V[unique].mean(axis=1)])
    a, b, c = F.T
    ab, bc, ca = m.T
    F = np.concatenate([np.stack(t, 1) for t in ((a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca))])
    return V, F


def load_model(name: str, models: Path = MODELS):
    from warpcage.mesh import clean_mesh, load_mesh

    base, _, level = name.partition("_x")
    V, F, _ = clean_mesh(*load_mesh(models / f"{base}.ply"))
    for _ in range({"": 0, "4": 1, "16": 2}[level]):
        V, F = subdivide(V, F)
    return V, F


def prepare(out: Path, scale: bool, only: list[str] | None = None) -> None:
    from warpcage.decimate import decimate, target_faces
    from warpcage.shrinkwrap import hull_cage

    out.mkdir(parents=True, exist_ok=True)
    (out / "models").mkdir(exist_ok=True)
    for path in MODELS.iterdir():  # the run side needs nothing else (contents only: no read-only modes)
        if path.is_file():
            shutil.copyfile(path, out / "models" / path.name)
    index_file = out / "cases.json"
    index = [c for c in json.loads(index_file.read_text()) if c["model"] not in only] if only and index_file.is_file() else []
    for name, size, weights in CASES + (SCALE_CASES if scale else []):
        if only and name not in only:
            continue
        V, F = load_model(name)
        target = target_faces(F, vertices=size)
        tic = time.perf_counter()
        cage = decimate(V, F, target) if target < len(F) else (V, F)
        seconds = time.perf_counter() - tic
        hull = hull_cage(V, F, size)
        key = f"{name}-{size}"
        np.savez_compressed(out / f"{key}.npz", cage_V=cage[0], cage_F=cage[1], hull_V=hull[0], hull_F=hull[1])
        index.append({"model": name, "vertices": size, "weights": weights, "file": f"{key}.npz",
                      "model_faces": len(F), "decimate_seconds_cpu": seconds})
        print(f"{key} {weights}: {len(F)} faces -> {len(cage[1])} in {seconds:.2f}s", flush=True)
    index_file.write_text(json.dumps(index, indent=1))


def run(cases_dir: Path, device: str, out: Path, only: list[str] | None, skip: list[str] | None = None,
        append: bool = False) -> None:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    import warpcage
    from warpcage.device import device_mesh
    from warpcage.shrinkwrap import shrinkwrap_cage
    from warpcage.verify import verify_cage

    index = json.loads((cases_dir / "cases.json").read_text())
    models_dir = cases_dir / "models" if (cases_dir / "models").is_dir() else MODELS
    records, positions = _read(out) if append and out.is_file() else ([], {})
    models = {}
    for case in index:
        if (only and case["model"] not in only) or (skip and case["model"] in skip):
            continue
        if case["model"] not in models:
            models = {case["model"]: load_model(case["model"], models_dir)}
        V, F = models[case["model"]]
        data = np.load(cases_dir / case["file"])
        kwargs = dict(weights=case["weights"], device=device, initial_cage=(data["cage_V"], data["cage_F"]), fallback=False)
        tic = time.perf_counter()
        warpcage.generate_cage(V, F, **kwargs)  # warm-up: kernels compiled (first case) and loaded
        wp.synchronize_device(device)
        first_run = time.perf_counter() - tic
        result = warpcage.generate_cage(V, F, **kwargs)
        record = {**case, "device": device, "strategy": "paper", "valid": result.valid, "first_run_seconds": first_run,
                  "seconds": result.report.seconds, "resolve": {k: result.report.resolve[k] for k in
                  ("iterations", "edge_splits", "face_splits", "vertex_moves", "stopped")},
                  "transfers": _transfers(result.report)}
        cage_V, cage_F = result.numpy()
        if not result.valid and case["model_faces"] > FALLBACK_FACES:
            record["fallback"] = f"not run: over {FALLBACK_FACES} model faces"
        elif not result.valid:  # the fallback's Warp part, from the hull made at preparation
            with wp.ScopedDevice(device):
                tic = time.perf_counter()
                model = device_mesh(V, F, winding=True)
                wrap_V, wrap_F, _ = shrinkwrap_cage(V, F, model, case["vertices"], hull=(data["hull_V"], data["hull_F"]))
                wrap_seconds = time.perf_counter() - tic
                tic = time.perf_counter()
                check = verify_cage(wrap_V, wrap_F, V, F, model)
                record["seconds"]["fallback"] = round(wrap_seconds, 4)
                record["seconds"]["verify_fallback"] = round(time.perf_counter() - tic, 4)
            if check.valid:
                cage_V, cage_F = wrap_V, wrap_F
                record.update(strategy="shrink-wrapped convex hull", valid=True)
        record.update(cage_vertices=len(cage_V), cage_faces=len(cage_F),
                      cage_sha1=hashlib.sha1(np.ascontiguousarray(cage_F).tobytes()).hexdigest()[:12])
        positions[f"{case['model']}-{case['vertices']}-{case['weights']}"] = cage_V
        record["peak_host_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # this process so far
        if device.startswith("cuda"):
            record["gpu_memory"] = gpu_memory(device)
        if case["model_faces"] < 50_000 and not any("warp_arrays" in r for r in records):
            record["warp_arrays"] = _warp_arrays_stay_on(device, V, F, data)
        records.append(record)
        _write(out, device, records, positions)  # after every case, so that a cut-off run keeps its results
        warp_stages = sum(v for k, v in record["seconds"].items() if k in WARP_STAGES)
        memory = record.get("gpu_memory", {}).get("mempool_high_mb")
        print(f"{case['model']:14s} {case['vertices']:6d} {case['weights']:5s} valid={record['valid']} "
              f"{record['strategy']:26s} V={len(cage_V):6d} warp stages {warp_stages:.3f}s {record['seconds']}"
              + (f" peak GPU memory {memory:.0f} MB" if memory is not None else ""), flush=True)


def _transfers(report) -> dict:
    """Uploads, downloads and BVH builds/refits of step 3 and of tightening: in total, and in the
    costliest iteration (a batch of moves, for tightening)."""
    out = {}
    for stage in ("resolve", "tighten"):
        log = (getattr(report, stage) or {}).get("transfers")
        if log:
            per = log["per_iteration"]
            out[stage] = {"total": log["total"], "iterations": len(per["uploads"]),
                          "max_per_iteration": {k: max(v, default=0) for k, v in per.items()}}
    return out


def gpu_memory(device: str) -> dict:
    """Peak and current use of Warp's CUDA memory pool in this process, and the card's size, MB."""
    import warp as wp

    mb = 2.0 ** 20
    memory = {"total_mb": wp.get_device(device).total_memory / mb, "free_mb_now": wp.get_device(device).free_memory / mb}
    if wp.is_mempool_enabled(device):
        memory.update(mempool_high_mb=wp.get_mempool_used_mem_high(device) / mb,
                      mempool_current_mb=wp.get_mempool_used_mem_current(device) / mb)
    return memory


def _warp_arrays_stay_on(device: str, V: np.ndarray, F: np.ndarray, data) -> dict:
    """``wp.array`` input on ``device`` gives ``wp.array`` output on ``device``, and the same cage."""
    import warp as wp
    import warpcage

    with wp.ScopedDevice(device):
        V_wp = wp.array(V, dtype=wp.vec3d)
        F_wp = wp.array(F.astype(np.int32), dtype=wp.vec3i)
        initial = (wp.array(data["cage_V"], dtype=wp.vec3d), wp.array(data["cage_F"].astype(np.int32), dtype=wp.vec3i))
        result = warpcage.generate_cage(V_wp, F_wp, initial_cage=initial, device=device, fallback=False)
        reference = warpcage.generate_cage(V, F, initial_cage=(data["cage_V"], data["cage_F"]), device=device, fallback=False)
    same = bool(np.array_equal(result.F.numpy(), reference.F) and np.array_equal(result.V.numpy(), reference.V))
    return {"output_device": str(result.V.device), "output_type": type(result.V).__name__,
            "valid": result.valid, "same_as_numpy_input": same}


def _read(out: Path) -> tuple[list, dict]:
    """The records and positions of an earlier ``run`` into ``out``."""
    records = json.loads(out.read_text())["records"]
    with np.load(out.with_suffix(".npz")) as data:
        return records, {key: data[key] for key in data.files}


def _write(out: Path, device: str, records: list, positions: dict) -> None:
    import warp as wp

    machine = {"platform": platform.platform(), "python": sys.version.split()[0], "warp": wp.config.version,
               "device": str(wp.get_device(device)), "device_name": wp.get_device(device).name,
               "peak_host_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    out.write_text(json.dumps({"machine": machine, "records": records}, indent=1))
    np.savez_compressed(out.with_suffix(".npz"), **positions)


FLOAT32_CLOSE = 1e-5  # max |dV| / diagonal still read as float32 rounding of the BVH and nearest points


def compare(a_path: Path, b_path: Path) -> None:
    """Case by case: validity, cage size, same triangles, vertex distance and stage speed-ups of
    run ``b`` against run ``a``; then a one-line verdict."""
    a, b = (json.loads(Path(p).read_text()) for p in (a_path, b_path))
    keyed = {(r["model"], r["vertices"], r["weights"]): r for r in b["records"]}
    pos_a, pos_b = np.load(Path(a_path).with_suffix(".npz")), np.load(Path(b_path).with_suffix(".npz"))
    print(f"{'case':28s} {'valid':>11s} {'V':>13s} {'F hash':>6s} {'max |dV| / diag':>16s}  stage speed-up (a/b)")
    cases = same = close = 0
    worst = 0.0
    for r in a["records"]:
        key = (r["model"], r["vertices"], r["weights"])
        if key not in keyed:
            continue
        s = keyed[key]
        cases += 1
        same_F = r["cage_sha1"] == s["cage_sha1"]
        dv = "-"
        if same_F:
            name = "-".join(map(str, key))
            va, vb = pos_a[name], pos_b[name]
            d = float(np.abs(va - vb).max() / np.linalg.norm(va.max(0) - va.min(0)))
            same, close, worst = same + 1, close + (d <= FLOAT32_CLOSE), max(worst, d)
            dv = f"{d:.1e}"
        speed = {k: round(r["seconds"][k] / s["seconds"][k], 1) for k in WARP_STAGES  # stages that ran in both
                 if min(r["seconds"].get(k, 0.0), s["seconds"].get(k, 0.0)) >= 1e-3}
        print(f"{'-'.join(map(str, key)):28s} {str(r['valid']):>5s}/{str(s['valid']):5s} "
              f"{r['cage_vertices']:6d}/{s['cage_vertices']:6d} {'same' if same_F else 'diff':>6s} {dv:>16s}  {speed}")
    print(f"{cases} cases in both: {same} with the same triangles, {close} of them with every vertex within "
          f"{FLOAT32_CLOSE:g} of the diagonal (largest {worst:.1e})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("prepare")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--scale", action="store_true")
    p.add_argument("--only", default=None, help="comma-separated model names: (re)make only these cases")
    r = sub.add_parser("run")
    r.add_argument("--cases", type=Path, required=True)
    r.add_argument("--device", default="cuda:0")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--only", default=None, help="comma-separated model names")
    r.add_argument("--skip", default=None, help="comma-separated model names")
    r.add_argument("--append", action="store_true", help="add to the records already in --out")
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    args = parser.parse_args()
    if args.command == "prepare":
        prepare(args.out, args.scale, args.only.split(",") if args.only else None)
    elif args.command == "run":
        names = {k: getattr(args, k).split(",") if getattr(args, k) else None for k in ("only", "skip")}
        run(args.cases, args.device, args.out, names["only"], names["skip"], args.append)
    else:
        compare(args.a, args.b)


if __name__ == "__main__":
    main()
