"""Many models: one :func:`warpcage.generate_cage` per model, resume, progress and one row each.

The per-model work is :func:`run_model`, whichever executor runs it (local processes or Dask, see
:mod:`warpcage.executors`). It reads its model, makes the cage, writes the cage and the report into
the output folder and returns one summary row. A failure of any kind (an unreadable file, a crash,
a timeout) becomes a row and a report too, and the batch goes on.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from dataclasses import dataclass, field

from .inputs import REPORT_SUFFIX
from .mesh import InputError, load_mesh, save_mesh
from .options import resolved_options
from .pipeline import generate_cage
from .report import Report, file_sha256

STATUSES = ("valid", "invalid", "error", "timeout", "crash")


class OutputWriteError(RuntimeError):
    """The output folder stopped taking files (full, gone read-only): the batch ends, what was
    written before is complete."""


@dataclass
class Job:
    """One model of a batch: where it is read from, where its cage and report go, and how.

    ``options`` are keyword arguments of :func:`warpcage.generate_cage` (the device aside: the
    executor gives each worker its own), passed through as they are, so new options flow through.
    """

    name: str
    input: str
    cage: str
    report: str
    options: dict = field(default_factory=dict)
    keep_invalid: bool = False


def plan_jobs(inputs: list[str], names: list[str], outdir: str, options: dict, fmt: str = "ply",
              keep_invalid: bool = False) -> list[Job]:
    """One job per input: cage ``OUTDIR/NAME.FMT``, report ``OUTDIR/NAME.report.json``."""
    outdir = os.path.abspath(outdir)
    return [Job(name, path, os.path.join(outdir, f"{name}.{fmt}"), os.path.join(outdir, name + REPORT_SUFFIX),
                dict(options), keep_invalid) for path, name in zip(inputs, names)]


def warm_up(device: str | None) -> None:
    """Load every Warp kernel of the pipeline on ``device`` (a worker's set-up; again, a no-op)."""
    import warp as wp

    from .device import resolve_device

    wp.config.log_level = wp.LOG_WARNING
    wp.force_load(resolve_device(device))


def run_model(job: Job, device: str | None) -> dict:
    """Make, write and report the cage of one model; never raises for a bad model.

    Returns
    -------
    dict
        The model's summary row (see :func:`row_from_report`).
    """
    tic = time.perf_counter()
    try:
        V, F = load_mesh(job.input)
        result = generate_cage(V, F, device=device, **job.options)
    except InputError as exc:
        return write_failure(job, "error", str(exc), time.perf_counter() - tic)
    except Exception as exc:  # a bug or a device error: recorded, the batch goes on
        first = (str(exc).strip().splitlines() or [""])[0]
        return write_failure(job, "error", f"internal error ({type(exc).__name__}: {first})", time.perf_counter() - tic)
    report = result.report
    report.record_input(job.input)
    report.request = dict(job.options)
    try:
        if result.valid or job.keep_invalid:
            save_mesh(job.cage, *result.numpy())
            report.output = job.cage
        report.write(job.report)
    except BaseException:  # a full disk, or the worker stopped: no cage without its report
        with contextlib.suppress(OSError):
            os.unlink(job.cage)
        raise
    return row_from_report(job, report.as_dict(), time.perf_counter() - tic)


def write_failure(job: Job, kind: str, message: str, seconds: float) -> dict:
    """Write the report of a model that got no cage at all, and return its row."""
    report = Report(status=f"{kind}: {message}", request=dict(job.options))
    if os.path.isfile(job.input):
        report.record_input(job.input)
    else:
        report.input["path"] = job.input
    report.write(job.report)
    return row_from_report(job, report.as_dict(), seconds, kind=kind)


def row_from_report(job: Job, report: dict, seconds: float, kind: str | None = None, resumed: bool = False) -> dict:
    """The summary row of one model: its name, verdict, sizes, distances, time and error."""
    d = report.get("distances") or {}
    status = kind or ("valid" if report.get("valid") else "invalid")
    return {
        "model": job.name,
        "status": status,
        "valid": bool(report.get("valid")),
        "strategy": report.get("strategy", ""),
        "faces": report.get("input", {}).get("faces", ""),
        "cage_vertices": report.get("final_cage", {}).get("vertices", ""),
        "cage_faces": report.get("final_cage", {}).get("faces", ""),
        "model_to_cage_max": d.get("model_to_cage_max", ""),
        "model_to_cage_mean": d.get("model_to_cage_mean", ""),
        "cage_to_model_max": d.get("cage_to_model_max", ""),
        "seconds": round(seconds, 3),
        "resumed": resumed,
        "error": "" if status == "valid" else report.get("status", ""),
        "input": job.input,
        "cage": report.get("output", ""),
    }


def resumed_row(job: Job) -> dict | None:
    """The row of a model done before, when its cage and report exist and its input file and
    options are unchanged (same SHA-256; the report's ``options`` are those the job's options
    resolve to, so that ``--vertices 500``, the default, given or not, is the same); else None."""
    if not (os.path.isfile(job.cage) and os.path.isfile(job.report) and os.path.isfile(job.input)):
        return None
    try:
        with open(job.report, encoding="utf-8") as handle:
            report = json.load(handle)
    except (OSError, ValueError):
        return None
    same = (report.get("input", {}).get("sha256") == file_sha256(job.input)
            and report.get("options") == resolved_options(job.options)
            and (report.get("valid") or job.keep_invalid))
    if not same:
        return None
    return row_from_report(job, report, report.get("seconds", {}).get("total", 0.0), resumed=True)


def other_options(job: Job) -> list[str]:
    """The options whose values differ from those in the report of an earlier run of ``job``
    (empty where there is no such report, or the options resolve alike)."""
    try:
        with open(job.report, encoding="utf-8") as handle:
            before = json.load(handle).get("options") or {}
    except (OSError, ValueError, AttributeError):
        return []
    now = resolved_options(job.options)
    return sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))


def run_batch(jobs: list[Job], executor, *, timeout: float | None = None, resume: bool = False,
              quiet: bool = False) -> list[dict]:
    """Run every job (skipping, with ``resume``, those done before) and return their rows in the
    order of ``jobs``. Outputs of a job about to run are removed first, so that a failed run never
    leaves the cage of an earlier one beside its new report."""
    rows: dict[str, dict] = {}
    todo, changed, names = [], 0, set()
    for job in jobs:
        row = resumed_row(job) if resume else None
        if row is not None:
            rows[job.name] = row
        else:
            differ = other_options(job) if resume else []
            changed += bool(differ)
            names.update(differ)
            for stale in (job.cage, job.report):
                if os.path.isfile(stale):
                    os.unlink(stale)
            todo.append(job)
    if changed and not quiet:
        print(f"warpcage batch: {changed} models were made before with other options ({', '.join(sorted(names))}): "
              "made again, their cages replaced", file=sys.stderr)
    progress = Progress(len(todo), len(rows), quiet)
    with contextlib.closing(executor.run(run_model, todo, timeout)) as outcomes:  # closing stops the workers
        for job, outcome in outcomes:
            if isinstance(outcome, dict):
                row = outcome
            else:
                try:
                    row = write_failure(job, outcome.kind, outcome.message, outcome.seconds)
                except OSError as exc:
                    folder = os.path.dirname(job.report)
                    raise OutputWriteError(f"could not write to the output folder {folder} "
                                           f"({exc.strerror or exc}); the models finished before are kept "
                                           "(--resume goes on)") from None
            rows[job.name] = row
            progress.update(row)
    return [rows[job.name] for job in jobs]


class Progress:
    """One stderr line per finished model: counts done and failed, and the time left."""

    def __init__(self, total: int, resumed: int, quiet: bool = False):
        self.total, self.quiet = total, quiet
        self.finished = self.failed = 0
        self.tic = time.monotonic()
        if not quiet and resumed:
            print(f"warpcage batch: {resumed} models unchanged since the last run, kept", file=sys.stderr)

    def update(self, row: dict) -> None:
        self.finished += 1
        self.failed += row["status"] != "valid"
        if self.quiet:
            return
        elapsed = time.monotonic() - self.tic
        left = elapsed / self.finished * (self.total - self.finished)
        if row["status"] == "valid":
            what = f"valid ({row['strategy']}, {row['cage_vertices']} vertices)"
        else:
            what = row["error"]
        print(f"[{self.finished}/{self.total}] {row['model']}: {what} in {row['seconds']:.1f} s | "
              f"done {self.finished - self.failed}, failed {self.failed}, {_clock(left)} left",
              file=sys.stderr, flush=True)


def _clock(seconds: float) -> str:
    minutes, secs = divmod(int(round(seconds)), 60)
    return f"{minutes // 60}:{minutes % 60:02d}:{secs:02d}" if minutes >= 60 else f"{minutes}:{secs:02d}"
