"""Step 1's two quadric edge collapses, pymeshlab's and the parallel one on the Warp device, compared.

For each closed model (the shared models that are one closed manifold, and two synthetic ones):

- the decimation alone, as the paper's start makes it (``decimate(..., prereduce=PAPER_PREREDUCE)``
  on the model in the unit frame, to the default cage's target), once per decimator after an
  untimed warm-up: seconds, faces reached, and the symmetric Hausdorff distance to the model
  (sampled at vertices and face centroids, in percent of the bounding-box diagonal);
- for the first ``--shells`` models, the same for the envelope's shell (``envelope`` then its
  pre-reduction, as the envelope's start decimates it);
- ``generate_cage`` end to end with each decimator (the default options otherwise): seconds in all
  and in the ``decimate`` stage, whether the cage is valid, its largest distance from the model
  (``model_to_cage_max``, percent of the diagonal), and which decimator the report names.

Writes ``OUT.json`` and ``OUT.md`` (the machine, the tables, the medians of the ratios warp over
pymeshlab). Usage::

    python scripts/decimate_benchmark.py [--device cpu] [--out docs/benchmarks/decimate/cpu]
    python scripts/decimate_benchmark.py --device cuda:0 --out docs/benchmarks/decimate/cuda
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

from common import load_model, machine_info, manifest  # noqa: E402
from warpcage.decimate import DECIMATORS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
VERTICES = 500  # the default cage size


def synthetic_models() -> dict:
    """Two closed models made here: a bumpy sphere (genus 0) and a torus (genus 1)."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=5)
    V = np.asarray(sphere.vertices, dtype=np.float64)
    bumps = 1.0 + 0.08 * np.sin(7 * V[:, 0]) * np.sin(5 * V[:, 1]) * np.sin(6 * V[:, 2] + 1.0)
    torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=160, minor_sections=48)
    return {"bumpy_sphere": (V * bumps[:, None], np.asarray(sphere.faces, dtype=np.int64)),
            "torus": (np.asarray(torus.vertices, dtype=np.float64), np.asarray(torus.faces, dtype=np.int64))}


def closed_models() -> dict:
    """The shared models that are one closed manifold component, then the synthetic ones."""
    from warpcage.topology import is_closed_manifold

    out = {}
    for entry in manifest():
        if entry.get("is_watertight") and entry.get("connected_components") == 1:
            V, F = load_model(entry["name"])
            if is_closed_manifold(F, len(V)):
                out[entry["name"]] = (V, F)
    return {**out, **synthetic_models()}


def hausdorff(A: tuple, B: tuple, device: str) -> float:
    """Symmetric Hausdorff distance of two meshes, sampled at their vertices and face centroids."""
    from warpcage.device import device_mesh
    from warpcage.queries import nearest_on

    def one_sided(P, Q):
        points = np.concatenate([P[0], P[0][P[1]].mean(axis=1)])
        nearest, _, _ = nearest_on(device_mesh(*Q, device=device), points, False, normals=False)
        return float(np.linalg.norm(nearest - points, axis=1).max())

    return max(one_sided(A, B), one_sided(B, A))


def time_decimation(V, F, target: int, device: str, prereduce, shapely: bool = False) -> dict:
    """Each decimator on ``(V, F)`` (unit frame) to ``target``: seconds (after a warm-up), faces,
    Hausdorff distance (percent of the diagonal, which is 1)."""
    import warp as wp

    from warpcage.decimate import decimate
    from warpcage.device import use_device

    row = {"faces_in": len(F), "target": target}
    with use_device(device):
        for name in DECIMATORS:
            decimate(V, F, target, prereduce=prereduce, decimator=name, shapely=shapely)  # warm-up
            record = {}
            tic = time.perf_counter()
            out = decimate(V, F, target, prereduce=prereduce, decimator=name, shapely=shapely, record=record)
            wp.synchronize_device(device)
            row[name] = {"seconds": time.perf_counter() - tic, "faces": len(out[1]), "used": record.get("decimator"),
                         "rounds": record.get("rounds"), "hausdorff": 100.0 * hausdorff((V, F), out, device)}
    return row


def paper_case(V, F, device: str) -> dict:
    """The paper's start's decimation of the model, for the default cage."""
    from warpcage.decimate import target_faces
    from warpcage.geometry import unit_frame
    from warpcage.starts import PAPER_PREREDUCE

    centre, scale = unit_frame(V)
    return time_decimation((V - centre) / scale, F, target_faces(F, VERTICES), device, PAPER_PREREDUCE)


def shell_case(V, F, device: str) -> dict:
    """The envelope's start's decimation of the model's shell (pre-reduced as it is there)."""
    from warpcage.decimate import prereduced, target_faces
    from warpcage.device import device_mesh, use_device
    from warpcage.envelope import envelope
    from warpcage.geometry import unit_frame

    centre, scale = unit_frame(V)
    V = (V - centre) / scale
    with use_device(device):
        shell_V, shell_F, _ = envelope(device_mesh(V, F, winding=True), V, F, VERTICES)
    target = target_faces(shell_F, VERTICES)
    reduced = prereduced(shell_V, shell_F, target)
    row = time_decimation(*reduced, target, device, 0.0)
    row["shell_faces"] = len(shell_F)
    return row


def cage_case(V, F, device: str) -> dict:
    """``generate_cage`` with each decimator: seconds, decimation seconds, validity, max distance."""
    import warpcage

    row = {}
    for name in DECIMATORS:
        tic = time.perf_counter()
        result = warpcage.generate_cage(V, F, device=device, decimator=name)
        seconds = time.perf_counter() - tic
        report = result.report
        row[name] = {"seconds": seconds, "decimate_seconds": report.seconds.get("decimate"), "valid": result.valid,
                     "strategy": report.strategy, "used": report.initial_cage.get("decimator"),
                     "max_distance": 100.0 * report.distances["model_to_cage_max"]}
    return row


def _load_average() -> float | None:
    """The machine's load over the last minute (other work on a shared machine slows both decimators)."""
    try:
        return round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):
        return None


def _ratio(row: dict, key: str) -> float | None:
    a, b = row["warp"].get(key), row["pymeshlab"].get(key)
    return None if a is None or not b else a / b


def _median(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else None


def _fmt(value, spec: str = ".3f") -> str:
    return "-" if value is None else format(value, spec)


def markdown(result: dict) -> str:
    """The report: the machine, the three tables and the medians of the ratios."""
    m = result["machine"]
    lines = [f"# Step 1: pymeshlab's quadric edge collapse against the Warp decimator ({result['device']})", "",
             f"Machine: {m['cpu']}, {m['usable_cores']} usable cores, {m['ram_gib']} GiB; "
             f"Warp {m['warp']} on `{result['device']}`"
             + (f" ({', '.join(g['name'] for g in m['gpus'])})" if m.get("gpus") else "")
             + f"; commit {str(m.get('git_commit'))[:10]}; {m['date']}; load average {result.get('load_before')} "
             f"before, {result.get('load_after')} after.", "",
             "Distances in percent of the bounding-box diagonal; times in seconds (one run after a warm-up for the "
             "decimations; one run per cage). `scripts/decimate_benchmark.py` made this file.", ""]
    for title, key in (("The paper's start: the model decimated (after fast-simplification's pre-reduction)", "paper"),
                       ("The envelope's start: the shell decimated (after its pre-reduction)", "shell")):
        rows = result[key]
        if not rows:
            continue
        lines += [f"## {title}", "", "| model | faces in | target | pymeshlab s | warp s | time ratio | "
                  "pymeshlab Hausdorff | warp Hausdorff | distance ratio | warp rounds |", "|---" * 10 + "|"]
        for name, row in rows.items():
            p, w = row["pymeshlab"], row["warp"]
            lines.append(f"| {name} | {row['faces_in']} | {row['target']} | {p['seconds']:.3f} | {w['seconds']:.3f} | "
                         f"{_fmt(_ratio(row, 'seconds'), '.2f')} | {p['hausdorff']:.3f} | {w['hausdorff']:.3f} | "
                         f"{_fmt(_ratio(row, 'hausdorff'), '.2f')} | {w['rounds']} ({w['used']}) |")
        lines += ["", f"Median ratios (warp / pymeshlab): time {_fmt(result['summary'][key]['time'], '.2f')}, "
                  f"Hausdorff distance {_fmt(result['summary'][key]['distance'], '.2f')}.", ""]
    if result["cages"]:
        lines += ["## `generate_cage` end to end (500 vertices, default options)", "",
                  "| model | pymeshlab s | warp s | time ratio | decimate s (pymeshlab / warp) | valid | start | "
                  "pymeshlab max distance | warp max distance | distance ratio |", "|---" * 10 + "|"]
        for name, row in result["cages"].items():
            p, w = row["pymeshlab"], row["warp"]
            lines.append(f"| {name} | {p['seconds']:.2f} | {w['seconds']:.2f} | "
                         f"{_fmt(_ratio(row, 'seconds'), '.2f')} | {_fmt(p['decimate_seconds'], '.2f')} / "
                         f"{_fmt(w['decimate_seconds'], '.2f')} | "
                         f"{p['valid']} / {w['valid']} | {p['strategy']} / {w['strategy']} ({w['used']}) | "
                         f"{p['max_distance']:.3f} | {w['max_distance']:.3f} | "
                         f"{_fmt(_ratio(row, 'max_distance'), '.2f')} |")
        s = result["summary"]["cages"]
        lines += ["", f"Median ratios (warp / pymeshlab): time {_fmt(s['time'], '.2f')}, max distance "
                  f"{_fmt(s['distance'], '.3f')}; median max distance {_fmt(s['pymeshlab_distance'])}% (pymeshlab), "
                  f"{_fmt(s['warp_distance'])}% (warp); total time {_fmt(s['pymeshlab_seconds'], '.1f')} s "
                  f"(pymeshlab), {_fmt(s['warp_seconds'], '.1f')} s (warp).", ""]
    return "\n".join(lines)


def summarise(result: dict) -> dict:
    """Median ratios warp / pymeshlab per table, and the cages' medians and totals."""
    out = {}
    for key, distance in (("paper", "hausdorff"), ("shell", "hausdorff")):
        rows = result[key].values()
        out[key] = {"time": _median(_ratio(r, "seconds") for r in rows),
                    "distance": _median(_ratio(r, distance) for r in rows)}
    rows = list(result["cages"].values())
    out["cages"] = {"time": _median(_ratio(r, "seconds") for r in rows),
                    "distance": _median(_ratio(r, "max_distance") for r in rows),
                    "pymeshlab_distance": _median(r["pymeshlab"]["max_distance"] for r in rows),
                    "warp_distance": _median(r["warp"]["max_distance"] for r in rows),
                    "pymeshlab_seconds": sum(r["pymeshlab"]["seconds"] for r in rows) if rows else None,
                    "warp_seconds": sum(r["warp"]["seconds"] for r in rows) if rows else None}
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cpu", help="Warp device (cpu, cuda:0)")
    parser.add_argument("--out", default=None, help="output path without suffix (default docs/benchmarks/decimate/"
                                                     "cpu, or cuda on a GPU)")
    parser.add_argument("--models", nargs="*", default=None, help="model names (default: every closed one)")
    parser.add_argument("--shells", type=int, default=2, help="models whose envelope shell is decimated too")
    parser.add_argument("--no-cages", action="store_true", help="the decimations only, no generate_cage")
    args = parser.parse_args(argv)
    import warp as wp

    from warpcage.device import init_warp

    init_warp()  # quietly: no note that there is no CUDA driver
    out = Path(args.out or ROOT / "docs" / "benchmarks" / "decimate" / ("cpu" if args.device == "cpu" else "cuda"))
    models = closed_models()
    if args.models:
        models = {name: models[name] for name in args.models}
    env = {"cuda": [{"name": d.name, "alias": d.alias, "total_memory": d.total_memory}
                    for d in wp.get_cuda_devices()]} if args.device != "cpu" else {}
    result = {"device": args.device, "machine": machine_info(env), "paper": {}, "shell": {}, "cages": {},
              "load_before": _load_average()}
    for number, (name, (V, F)) in enumerate(models.items()):
        print(f"{name}: {len(F)} faces", flush=True)
        result["paper"][name] = paper_case(V, F, args.device)
        if number < args.shells:
            result["shell"][name] = shell_case(V, F, args.device)
        if not args.no_cages:
            result["cages"][name] = cage_case(V, F, args.device)
            print("  cages:", {k: (round(v["seconds"], 2), round(v["max_distance"], 3), v["valid"])
                               for k, v in result["cages"][name].items()}, flush=True)
    result["summary"] = summarise(result)
    result["load_after"] = _load_average()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(result, indent=1, default=float))
    out.with_suffix(".md").write_text(markdown(result))
    print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
