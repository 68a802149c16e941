"""``generate_cage`` from many threads for a long time: no crash, no leak, the cages of one thread.

Usage::

    python scripts/thread_stress.py [--threads 4,8] [--minutes 10] [--out docs/benchmarks/threads]
                                    [--dask 50]

Mixed models (the shared models that take the paper's start and the envelope's, an open variant
and an overlapping copy made in code, at 300 cage faces) are made once each on the main thread:
those cages are the reference. Then, for each thread count, that many threads take the models
round and round for the given minutes; every cage is compared with its reference, byte for byte,
and the process's resident memory is sampled once a second (flat: no leak). Also timed: the models
once through on 2 threads against the same on one thread (the wall time of concurrency).
``--dask N``: a batch of N models (the cases above, copied under new names) through ``warpcage batch
--scheduler`` on a real cluster, a scheduler and 2 worker processes of 2 threads each started as
``dask scheduler`` and ``dask worker`` would be: every cage valid, and no worker restarted (the same
process ids before and after). Written to ``--out/results.json`` and ``results.md`` with the machine.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import load_model, machine_info  # noqa: E402
from variants import VARIANTS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODELS = ("spot", "bunny", "fandisk", "hook", "three_holes", "camelhead")
FACES = 300


def _rss_mb() -> float:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _machine_line(info: dict) -> str:
    return (f"{info['cpu']}, {info['usable_cores']} cores, {info['ram_gib']} GiB, Python {info['python']}, "
            f"Warp {info['warp']} (CPU device)")


def cases() -> dict:
    out = {}
    for name in MODELS:
        V, F = load_model(name)
        out[name] = (V, F)
    out["bunny/holes"] = VARIANTS["holes"](*out["bunny"])
    out["spot/overlap"] = VARIANTS["overlap"](*out["spot"])
    return out


def run_for(models: dict, reference: dict, threads: int, seconds: float) -> dict:
    import warpcage

    names = list(models)
    stop = time.monotonic() + seconds
    counts, mismatches, errors, lock = [0] * threads, [], [], threading.Lock()
    rss = [(0.0, _rss_mb())]

    def worker(k: int):
        i = k
        while time.monotonic() < stop:
            name = names[i % len(names)]
            i += 1
            try:
                V, F = warpcage.generate_cage(*models[name], faces=FACES, device="cpu").numpy()
            except Exception as exc:  # recorded: any error fails the benchmark
                with lock:
                    errors.append(f"{name}: {type(exc).__name__}: {exc}")
                continue
            if not (np.array_equal(V, reference[name][0]) and np.array_equal(F, reference[name][1])):
                with lock:
                    mismatches.append(name)
            counts[k] += 1

    tic = time.monotonic()
    pool = [threading.Thread(target=worker, args=(k,)) for k in range(threads)]
    for t in pool:
        t.start()
    while any(t.is_alive() for t in pool):
        time.sleep(1.0)
        rss.append((round(time.monotonic() - tic, 1), _rss_mb()))
    for t in pool:
        t.join()
    tail = [m for t, m in rss if t >= 0.5 * rss[-1][0]]
    head = [m for t, m in rss if 0.1 * rss[-1][0] <= t < 0.5 * rss[-1][0]] or tail
    return {"threads": threads, "seconds": round(time.monotonic() - tic, 1), "cages": sum(counts),
            "mismatches": len(mismatches), "errors": errors[:10],
            "rss_mb": {"start": round(rss[0][1], 1), "first_half_max": round(max(head), 1),
                       "second_half_max": round(max(tail), 1), "end": round(rss[-1][1], 1)},
            "rss_samples": rss[:: max(1, len(rss) // 60)]}


def once_through(models: dict, threads: int) -> float:
    """Wall seconds for every model once, on ``threads`` threads (best of two)."""
    import warpcage

    def worker(todo: list, lock: threading.Lock):
        while True:
            with lock:
                if not todo:
                    return
                name = todo.pop()
            warpcage.generate_cage(*models[name], faces=FACES, device="cpu")

    best = float("inf")
    for _ in range(2):
        todo, lock = list(models), threading.Lock()
        tic = time.perf_counter()
        pool = [threading.Thread(target=worker, args=(todo, lock)) for _ in range(threads)]
        for t in pool:
            t.start()
        for t in pool:
            t.join()
        best = min(best, time.perf_counter() - tic)
    return best


def dask_batch(models: dict, count: int) -> dict:
    """``count`` models through ``warpcage batch --scheduler`` on 2 workers of 2 threads each."""
    from dask.distributed import Client

    import warpcage

    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        (folder / "in").mkdir()
        names = list(models)
        for k in range(count):
            warpcage.save_mesh(folder / "in" / f"m{k:03d}.ply", *models[names[k % len(names)]])
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                      "--port", "0", "--no-dashboard", "--scheduler-file", str(folder / "s.json")],
                                     env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                     start_new_session=True)
        workers = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
                                    str(folder / "s.json"), "--nworkers", "2", "--nthreads", "2", "--host", "127.0.0.1",
                                    "--no-dashboard"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                   start_new_session=True)
        try:
            while not (folder / "s.json").exists():
                time.sleep(0.1)
            client = Client(scheduler_file=str(folder / "s.json"), timeout=120)
            client.wait_for_workers(2, timeout=120)
            before = client.run(os.getpid)
            tic = time.perf_counter()
            done = subprocess.run([sys.executable, "-m", "warpcage.cli", "batch", str(folder / "in"), "-o",
                                   str(folder / "out"), "--faces", str(FACES), "--device", "cpu", "-q",
                                   "--scheduler", client.scheduler.address], capture_output=True, text=True)
            seconds = time.perf_counter() - tic
            after = client.run(os.getpid)
            client.close()
            with open(folder / "out" / "summary.csv", newline="") as handle:
                rows = list(csv.DictReader(handle))
        finally:
            for process in (workers, scheduler):
                os.killpg(process.pid, signal.SIGTERM)
                process.wait(timeout=60)
    return {"models": count, "workers": 2, "threads_per_worker": 2, "exit": done.returncode,
            "valid": sum(r["status"] == "valid" for r in rows), "rows": len(rows),
            "workers_restarted": sum(before.get(a) != after.get(a) for a in before) + abs(len(after) - len(before)),
            "seconds": round(seconds, 1)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", default="4,8")
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks" / "threads")
    parser.add_argument("--dask", type=int, default=0, metavar="N", help="also a Dask batch of N models")
    args = parser.parse_args()
    import warpcage

    models = cases()
    reference = {name: warpcage.generate_cage(V, F, faces=FACES, device="cpu").numpy()
                 for name, (V, F) in models.items()}
    runs = [run_for(models, reference, int(n), 60.0 * args.minutes) for n in args.threads.split(",")]
    for run in runs:
        print(json.dumps({k: v for k, v in run.items() if k != "rss_samples"}), flush=True)
    wall = {"one_thread_s": round(once_through(models, 1), 3), "two_threads_s": round(once_through(models, 2), 3)}
    dask = dask_batch(models, args.dask) if args.dask else None
    payload = {"machine": machine_info(), "date": time.strftime("%Y-%m-%d"), "models": list(models), "faces": FACES,
               "runs": runs, "wall": wall, "dask": dask}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(payload, indent=1) + "\n")
    lines = ["# generate_cage from many threads", "",
             f"Machine: {_machine_line(payload['machine'])}. Date: {payload['date']}. "
             f"Models: {', '.join(models)} at {FACES} faces, taken round and round; every cage compared byte for "
             "byte with the one the main thread made.",
             "", "| threads | minutes | cages | not identical | errors | RSS start | max, first half | "
             "max, second half | end (MB) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        m = r["rss_mb"]
        lines.append(f"| {r['threads']} | {r['seconds'] / 60:.1f} | {r['cages']} | {r['mismatches']} | "
                     f"{len(r['errors'])} | {m['start']} | {m['first_half_max']} | {m['second_half_max']} | "
                     f"{m['end']} |")
    lines += ["", f"Every model once: {wall['one_thread_s']} s on one thread, {wall['two_threads_s']} s on two "
              f"({wall['one_thread_s'] / wall['two_threads_s']:.2f}x)."]
    if dask:
        lines += ["", f"Dask: {dask['models']} models on {dask['workers']} workers of {dask['threads_per_worker']} "
                  f"threads: {dask['valid']} of {dask['rows']} cages valid, {dask['workers_restarted']} workers "
                  f"restarted, {dask['seconds']} s (batch exit {dask['exit']})."]
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    ok = all(not r["mismatches"] and not r["errors"] for r in runs)
    return 0 if ok and (not dask or (dask["valid"] == dask["models"] and not dask["workers_restarted"])) else 1


if __name__ == "__main__":
    sys.exit(main())
