"""Verification of valid and invalid cages of a large model: does a broken cage cost more to check?

A valid cage of the model is made once (``generate_cage``), then broken in four ways:
``dented`` (50 vertices pushed through the model), ``shrunk`` (scaled by 0.9 about its centre:
crossings everywhere and most of the model outside), ``open`` (one face removed) and ``inward``
(orientation reversed). Each is verified against the same model BVH and model facts (components,
closedness, volume: computed once per run, as ``generate_cage`` does, and timed apart), after one
untimed warm-up.
Writes a JSON file and a Markdown table.

Usage::

    python scripts/verify_timing.py [--model igea_x16] [--vertices 20000] [--device cpu]
                                    [--out docs/benchmarks/large/verify-cpu]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

ROOT = Path(__file__).resolve().parents[1]


def broken_cages(V: np.ndarray, F: np.ndarray, model_V: np.ndarray) -> dict:
    """The valid cage ``(V, F)`` and four invalid ones made from it, by name."""
    centre = V.mean(axis=0)
    rng = np.random.default_rng(0)
    dented = V.copy()
    picks = rng.choice(len(V), size=min(50, len(V)), replace=False)
    for i in picks:  # through the model: to the far side of the model vertex nearest to it
        nearest = model_V[np.argmin(np.linalg.norm(model_V - V[i], axis=1))]
        dented[i] = nearest + 0.5 * (nearest - V[i]) + 0.05 * (centre - nearest)
    return {
        "valid": (V, F),
        "dented": (dented, F),
        "shrunk": (centre + 0.9 * (V - centre), F),
        "open": (V, F[1:]),
        "inward": (V, F[:, ::-1].copy()),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", default="igea_x16")
    parser.add_argument("--vertices", type=int, default=20_000)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks" / "large" / "verify-cpu")
    args = parser.parse_args()

    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    import warpcage
    from common import load_model, machine_info
    from warpcage.device import device_mesh
    from warpcage.mesh import clean_mesh
    from warpcage.verify import model_facts, verify_cage

    model_V, model_F, cleanup = clean_mesh(*load_model(args.model))
    result = warpcage.generate_cage(model_V, model_F, vertices=args.vertices, device=args.device)
    if not result.valid:
        print("the cage to break is not valid:", result.report.problems, file=sys.stderr)
        return 1
    rows = []
    with wp.ScopedDevice(args.device):
        model = device_mesh(model_V, model_F, winding=True)
        model.signed = cleanup.closed
        tic = time.perf_counter()
        facts = model_facts(model_V, model_F, closed=cleanup.closed, volume=cleanup.volume)
        facts_seconds = time.perf_counter() - tic
        cages = broken_cages(np.asarray(result.V), np.asarray(result.F), model_V)
        verify_cage(*cages["valid"], model_V, model_F, model, facts)  # warm-up: kernels compiled
        for name, (V, F) in cages.items():
            tic = time.perf_counter()
            check = verify_cage(V, F, model_V, model_F, model, facts)
            seconds = time.perf_counter() - tic
            rows.append({"cage": name, "valid": check.valid, "seconds": round(seconds, 2),
                         "problems": check.problems(), "winding_method": check.details.get("winding_method")})
            print(json.dumps(rows[-1]), flush=True)

    info = machine_info({})
    machine = f"{info['cpu']}, {info['usable_cores']} cores, Warp device {args.device}, commit {info['git_commit'][:7]}"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    record = {"machine": machine, "model": args.model, "model_faces": int(len(model_F)),
              "model_facts_seconds": round(facts_seconds, 2), "rows": rows}
    args.out.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")
    base = rows[0]["seconds"]
    lines = [f"# Verifying valid and broken cages ({machine})", "",
             f"{args.model}, {len(model_F)} faces, cage of {len(result.V)} vertices; the model's facts, computed "
             f"once per run, took {facts_seconds:.2f} s more.", "",
             "| cage | valid | seconds | over valid | problems found | enclosure by |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['cage']} | {r['valid']} | {r['seconds']:.2f} | {r['seconds'] / base:.2f} | "
                     f"{'; '.join(r['problems']) or '-'} | {r['winding_method']} |")
    args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
