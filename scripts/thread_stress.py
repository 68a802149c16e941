"""``generate_cage`` from many threads for a long time: no crash, no leak, the cages of one thread.

Usage::

    python scripts/thread_stress.py [--threads 4,8] [--minutes 10] [--out docs/benchmarks/threads]

Mixed models (the shared models that take the paper's start and the envelope's, an open variant
and an overlapping copy made in code, at 300 cage faces) are made once each on the main thread:
those cages are the reference. Then, for each thread count, that many threads take the models
round and round for the given minutes; every cage is compared with its reference, byte for byte,
and the process's resident memory is sampled once a second (flat: no leak). Also timed: the models
once through on 2 threads against the same on one thread (the wall time of concurrency). Written
to ``--out/results.json`` and ``results.md`` with the machine.
"""

from __future__ import annotations

import argparse
import json
import sys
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", default="4,8")
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks" / "threads")
    args = parser.parse_args()
    import warpcage

    models = cases()
    reference = {name: warpcage.generate_cage(V, F, faces=FACES, device="cpu").numpy()
                 for name, (V, F) in models.items()}
    runs = [run_for(models, reference, int(n), 60.0 * args.minutes) for n in args.threads.split(",")]
    for run in runs:
        print(json.dumps({k: v for k, v in run.items() if k != "rss_samples"}), flush=True)
    wall = {"one_thread_s": round(once_through(models, 1), 3), "two_threads_s": round(once_through(models, 2), 3)}
    payload = {"machine": machine_info(), "date": time.strftime("%Y-%m-%d"), "models": list(models), "faces": FACES,
               "runs": runs, "wall": wall}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(payload, indent=1) + "\n")
    lines = ["# generate_cage from many threads", "",
             f"Machine: {payload['machine']}. Date: {payload['date']}. Models: {', '.join(models)} at {FACES} "
             "faces, taken round and round; every cage compared byte for byte with the one the main thread made.",
             "", "| threads | minutes | cages | not identical | errors | RSS start | max, first half | "
             "max, second half | end (MB) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        m = r["rss_mb"]
        lines.append(f"| {r['threads']} | {r['seconds'] / 60:.1f} | {r['cages']} | {r['mismatches']} | "
                     f"{len(r['errors'])} | {m['start']} | {m['first_half_max']} | {m['second_half_max']} | "
                     f"{m['end']} |")
    lines += ["", f"Every model once: {wall['one_thread_s']} s on one thread, {wall['two_threads_s']} s on two "
              f"({wall['one_thread_s'] / wall['two_threads_s']:.2f}x)."]
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    return 0 if all(not r["mismatches"] and not r["errors"] for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
