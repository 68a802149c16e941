"""The summary of a batch: one row per model, as ``summary.csv`` and ``summary.md``."""

from __future__ import annotations

import csv
import io
import os

from .batch import STATUSES
from .mesh import atomic_write

COLUMNS = ("model", "status", "valid", "strategy", "faces", "cage_vertices", "cage_faces", "model_to_cage_max",
           "model_to_cage_mean", "cage_to_model_max", "seconds", "resumed", "error", "input", "cage")
TABLE_COLUMNS = COLUMNS[:-2]  # the paths stay in the CSV


def write_summary(rows: list[dict], outdir: str) -> tuple[str, str]:
    """Write ``OUTDIR/summary.csv`` and ``OUTDIR/summary.md`` atomically; return their paths."""
    csv_path, md_path = os.path.join(outdir, "summary.csv"), os.path.join(outdir, "summary.md")
    atomic_write(csv_path, lambda: _csv(rows).encode("utf-8"))
    atomic_write(md_path, lambda: _markdown(rows).encode("utf-8"))
    return csv_path, md_path


def counts(rows: list[dict]) -> dict:
    """How many rows have each status, and how many were kept from an earlier run."""
    out: dict = {}
    for row in rows:
        out[row["status"]] = out.get(row["status"], 0) + 1
    out["resumed"] = sum(bool(row["resumed"]) for row in rows)
    return out


def _csv(rows: list[dict]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: row.get(k, "") for k in COLUMNS} for row in rows)
    return buffer.getvalue()


def _markdown(rows: list[dict]) -> str:
    c = counts(rows)
    tally = ", ".join(f"{c[s]} {s}" for s in STATUSES if c.get(s))
    lines = [f"# Batch summary: {len(rows)} models", "",
             f"{tally or 'no models'}; {c['resumed']} kept from an earlier run.",
             "", "Distances are relative to each model's bounding-box diagonal.", "",
             "| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
    for row in rows:
        lines.append("| " + " | ".join(_cell(row.get(k, "")) for k in TABLE_COLUMNS) + " |")
    return "\n".join(lines) + "\n"


def _cell(value) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value).replace("|", "\\|").replace("\n", " ")
