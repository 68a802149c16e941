"""The long fuzz run: N hostile meshes through ``generate_cage``, every valid cage audited.

The cases are those of ``tests/fuzz_cases.py`` (the fuzz tests' kinds: soups, slivers, coplanar
sheets, duplicated, overlapping and nested parts, a few faces), drawn from one seed: kind, scale
(1e-12 to 1e30) and shift. Each case runs in a worker process (``warpcage.executors.ProcessExecutor``),
so that a crash of the process or a case past ``--timeout`` is counted, not fatal. The tally goes to
``docs/benchmarks/fuzz/results.json`` and ``results.md``; every case that is not valid, invalid or
refused (a false valid, a crash, a timeout) is listed with what reproduces it.

    python scripts/fuzz.py --cases 400 --seed 1 --minutes 10
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from common import REPO_ROOT, machine_info  # noqa: E402
from fuzz_cases import KINDS, judge, make_case  # noqa: E402

OUT = REPO_ROOT / "docs" / "benchmarks" / "fuzz"
SCALES = (0.0, -12.0, -6.0, 6.0, 12.0, 30.0)
OPTIONS = {"vertices": 40, "time_limit": 5.0}
TALLY = ("valid", "invalid", "refused", "false_valid", "crash", "timeout")


def plan_cases(count: int, seed: int) -> list[dict]:
    """``count`` cases from ``seed``: each a kind, its own seed, a scale exponent and a shift."""
    import numpy as np

    rng = np.random.default_rng(seed)
    cases = []
    for i in range(count):
        scale = float(rng.choice(SCALES)) if rng.random() < 0.6 else float(rng.uniform(-12, 30))
        cases.append({"id": i, "kind": KINDS[i % len(KINDS)], "seed": int(rng.integers(2**32)),
                      "scale": round(scale, 3), "shift": float(rng.choice([0.0, 1.0, 1e3]))})
    return cases


def run_case(case: dict, device: str | None) -> dict:
    """One case in a worker: its outcome, detail, faces and seconds."""
    V, F = make_case(case["kind"], case["seed"], case["scale"], case["shift"])
    tic = time.perf_counter()
    outcome, detail = judge(V, F, device=device, **OPTIONS)
    return {**case, "faces": int(len(F)), "outcome": outcome, "detail": detail[:300],
            "seconds": round(time.perf_counter() - tic, 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=400)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--minutes", type=float, default=10.0, help="stop starting cases after this long")
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds per case before it counts as a hang")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()

    from warpcage.batch import warm_up
    from warpcage.executors import ProcessExecutor

    machine = machine_info()  # the commit the run loads, before it runs
    cases = plan_cases(args.cases, args.seed)
    results, tic = [], time.monotonic()
    executor = ProcessExecutor([args.device], setup=warm_up)
    runner = executor.run(run_case, cases, args.timeout)
    for case, outcome in runner:
        if isinstance(outcome, dict):
            results.append(outcome)
        else:
            kind = "timeout" if outcome.kind == "timeout" else "crash"
            results.append({**case, "outcome": kind, "detail": outcome.message, "seconds": round(outcome.seconds, 3)})
        print(f"[{len(results)}/{len(cases)}] {case['kind']} seed={case['seed']} 1e{case['scale']:g}: "
              f"{results[-1]['outcome']} ({results[-1]['seconds']:.2f} s)", flush=True)
        if time.monotonic() - tic > args.minutes * 60:
            runner.close()
            break
    write(results, args, time.monotonic() - tic, machine)


def write(results: list[dict], args, wall: float, machine: dict) -> None:
    import numpy as np

    tally = Counter(r["outcome"] for r in results)
    by_kind = {k: dict(Counter(r["outcome"] for r in results if r["kind"] == k)) for k in KINDS}
    machine_line = (f"{machine['cpu']} ({machine['usable_cores']} cores), Warp {machine['warp']} on {args.device}, "
                    f"Python {machine['python']}, commit {(machine['git_commit'] or '?')[:7]}")
    bad = [r for r in results if r["outcome"] in ("false_valid", "crash", "timeout")]
    data = {"machine": machine_line, "machine_info": machine, "seed": args.seed, "cases_planned": args.cases,
            "cases": len(results), "options": OPTIONS, "wall_seconds": round(wall, 1),
            "tally": {k: tally.get(k, 0) for k in TALLY}, "by_kind": by_kind, "not_answered": bad,
            "reasons": {o: dict(Counter(r["detail"][:90] for r in results if r["outcome"] == o).most_common(20))
                        for o in ("invalid", "refused")},
            "seconds": {"median": float(np.median([r["seconds"] for r in results])) if results else None,
                        "max": max((r["seconds"] for r in results), default=None)}}  # the cases: plan_cases(seed)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "results.json").write_text(json.dumps(data, indent=1) + "\n")
    t = data["tally"]
    lines = ["# Fuzz run", "",
             f"{len(results)} cases (seed {args.seed}; `python scripts/fuzz.py --cases {args.cases} --seed {args.seed} "
             f"--minutes {args.minutes:g}`), {wall / 60:.1f} minutes on {machine_line}. Options: "
             f"`{OPTIONS}`. Every cage called valid was checked by `warpcage.audit.audit_cage`.", "",
             "| cases | valid (audited) | invalid, said so | refused (one line) | false valid | crashes | timeouts |",
             "|---|---|---|---|---|---|---|",
             f"| {len(results)} | {t['valid']} | {t['invalid']} | {t['refused']} | {t['false_valid']} | {t['crash']} "
             f"| {t['timeout']} |", "", "| kind | " + " | ".join(TALLY) + " |", "|---|" + "---|" * len(TALLY)]
    lines += [f"| {k} | " + " | ".join(str(by_kind[k].get(o, 0)) for o in TALLY) + " |" for k in KINDS]
    if bad:
        lines += ["", "Cases not answered (reproduce with `tests/fuzz_cases.make_case(kind, seed, scale, shift)`):", ""]
        lines += [f"- {r['kind']} seed={r['seed']} scale={r['scale']} shift={r['shift']}: {r['outcome']}, "
                  f"{r['detail']}" for r in bad]
    (OUT / "results.md").write_text("\n".join(lines) + "\n")
    print(f"{len(results)} cases: {t}")


if __name__ == "__main__":
    main()
