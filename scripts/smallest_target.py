"""The smallest vertex target at which each model gets a valid cage.

For every model of the models folder and every target of a descending ladder, runs
``generate_cage`` with and without the shrink-wrap fallback and records whether the cage is valid
and how many vertices it has, against the number asked for. Writes a JSON file and a Markdown table.

Usage::

    python scripts/smallest_target.py [--out docs/smallest_targets] [--models a,b] [--weights tight]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO_ROOT as ROOT, manifest, models_folder  # noqa: E402

MODELS = models_folder()
LADDER = [300, 150, 70, 35, 16, 8]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "smallest_targets")
    parser.add_argument("--models", default=None)
    parser.add_argument("--weights", default="tight")
    args = parser.parse_args()

    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    import warpcage

    names = args.models.split(",") if args.models else [m["name"] for m in manifest()]
    rows = []
    for name in names:
        V, F = warpcage.load_mesh(MODELS / f"{name}.ply")
        row = {"model": name, "faces": len(F), "runs": []}
        for target in LADDER:
            result = warpcage.generate_cage(V, F, vertices=target, weights=args.weights, device="cpu")
            paper = result.report.attempts[0]
            row["runs"].append({"target": target, "paper_valid": paper["valid"], "paper_vertices": paper["vertices"],
                                "valid": result.valid, "strategy": result.report.strategy,
                                "vertices": result.report.final_cage["vertices"],
                                "initial_vertices": result.report.initial_cage["vertices"]})
            print(name, row["runs"][-1], flush=True)
        paper_ok = [r for r in row["runs"] if r["paper_valid"]]
        any_ok = [r for r in row["runs"] if r["valid"]]
        row["smallest_paper"] = min(paper_ok, key=lambda r: r["target"]) if paper_ok else None
        row["smallest_any"] = min(any_ok, key=lambda r: r["target"]) if any_ok else None
        rows.append(row)

    args.out.mkdir(parents=True, exist_ok=True)
    record = {"weights": args.weights, "ladder": LADDER, "models": rows}
    (args.out / "results.json").write_text(json.dumps(record, indent=1))
    lines = ["| model | faces | smallest target, paper's method (cage vertices) "
             "| smallest target, with fallback (cage vertices, strategy) |",
             "|---|---|---|---|"]
    for row in rows:
        p, a = row["smallest_paper"], row["smallest_any"]
        paper = "none" if p is None else "{} ({})".format(p["target"], p["paper_vertices"])
        best = "none" if a is None else "{} ({}, {})".format(a["target"], a["vertices"], a["strategy"])
        lines.append(f"| {row['model']} | {row['faces']} | {paper} | {best} |")
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
