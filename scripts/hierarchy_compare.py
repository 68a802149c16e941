"""warpcage's hierarchies against Nested Cages', level by level, from two runs of
``scripts/nested_benchmark.py``: warpcage's (``--bounds none --no-peer``) and one holding Nested
Cages' levels of the same cases and sizes (its cages of an input do not change between runs).

Usage::

    python scripts/nested_benchmark.py --bounds none --no-peer --out /tmp/nested
    python scripts/hierarchy_compare.py /tmp/nested/results.json [--peer docs/benchmarks/nested/results.json]
        [--out docs/benchmarks/tightness/hierarchies.md]

Writes a Markdown table: each level's faces (asked and made) and its largest distances to the model
and to the level inside, in % of the model's bounding-box diagonal, and how many coarse levels
(2 and below) stand at or below Nested Cages' distance to the model.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def compare(ours: dict, peer: dict) -> tuple[list[str], dict]:
    """The table's rows and the counts of the coarse levels compared."""
    theirs = {h["case"]: h.get("nested_cages") or {} for h in peer["hierarchies"]}
    rows, counts = [], {"coarse": 0, "at_or_below": 0, "peer_failed": [], "within_10_percent": 0, "levels": 0}
    for h in ours["hierarchies"]:
        nc = theirs.get(h["case"], {})
        nc_levels = nc.get("levels") if nc.get("status") == "ok" else None
        for k, (asked, level) in enumerate(zip(h["faces"], h["warpcage"]["levels"]), start=1):
            counts["levels"] += 1
            counts["within_10_percent"] += abs(level["faces"] / asked - 1.0) <= 0.1 + 1e-9
            other = nc_levels[k - 1] if nc_levels and k <= len(nc_levels) else None
            if k > 1:
                if other is None:
                    if h["case"] not in counts["peer_failed"]:
                        counts["peer_failed"].append(h["case"])
                else:
                    counts["coarse"] += 1
                    counts["at_or_below"] += level["to_model_max"] <= other["to_model_max"]
            cells = [h["case"], f"{k} ({asked})", str(level["faces"]), f"{100 * level['to_model_max']:.2f}",
                     str(other["faces"]) if other else "failed", f"{100 * other['to_model_max']:.2f}" if other else "",
                     f"{100 * level['to_inner_max']:.2f}", f"{100 * other['to_inner_max']:.2f}" if other else ""]
            rows.append("| " + " | ".join(cells) + " |")
    return rows, counts


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("ours", type=Path, help="nested_benchmark.py's results.json of warpcage's run")
    parser.add_argument("--peer", type=Path, default=ROOT / "docs" / "benchmarks" / "nested" / "results.json")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks" / "tightness" / "hierarchies.md")
    args = parser.parse_args()
    ours, peer = json.loads(args.ours.read_text()), json.loads(args.peer.read_text())
    rows, counts = compare(ours, peer)
    mine = ours.get("machine_hierarchies") or ours["machine"]
    theirs = peer.get("machine_hierarchies") or peer["machine"]
    lines = [
        "# Hierarchies against Nested Cages, level by level", "",
        f"- warpcage {mine['packages'].get('warpcage', '')} at {mine['git_commit'][:7]}: "
        f"`scripts/nested_benchmark.py --bounds none --no-peer`, {mine['cpu']}, {mine['usable_cores']} cores, "
        f"Warp {mine['warp']} CPU device, {mine['date'][:10]}",
        f"- Nested Cages {theirs['packages'].get('nested-cages', '')}: the same cases and sizes from "
        f"`{args.peer.relative_to(ROOT) if args.peer.is_relative_to(ROOT) else args.peer}` ({theirs['cpu']}, "
        f"{theirs['date'][:10]}); its cages of an input do not change between runs",
        "- distances only (the two ran on different machines and days); "
        "`scripts/hierarchy_compare.py` wrote this page", "",
        "Largest distances from the model's vertices to each level's surface, in % of the model's bounding-box "
        "diagonal; `to inner`: from the inner level's vertices. Faces: as made (asked in brackets).", "",
        "| case | level (asked) | warpcage faces | warpcage to model | Nested Cages faces | Nested Cages to model "
        "| warpcage to inner | Nested Cages to inner |",
        "|---|---|---|---|---|---|---|---|", *rows, "",
        f"Coarse levels (2 and below) at or below Nested Cages' distance to the model: {counts['at_or_below']} of "
        f"{counts['coarse']}" + (f" (Nested Cages failed on {', '.join(counts['peer_failed'])})"
                                 if counts["peer_failed"] else "") +
        f". warpcage's levels within 10% of the faces asked: {counts['within_10_percent']} of {counts['levels']}.",
    ]
    args.out.write_text("\n".join(lines) + "\n")
    print(lines[-1])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
