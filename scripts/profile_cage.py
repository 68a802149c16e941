"""Where ``generate_cage``'s time goes: one run under cProfile, the functions with the most time.

The model is given as ``wp.array``s on the device (uploaded before the clock starts), after an
untimed run on the base model that loads every kernel. On CUDA, launches return before their kernels
end, so a kernel's time lands on the next call that waits for the device (a copy to the host);
``--sync`` makes every launch wait (``wp.config.verify_cuda``), which puts each kernel's time on the
function that launched it, at the cost of the overlap.

    python scripts/profile_cage.py --model igea_x16 --vertices 10002 --device cuda:0 [--sync] [--out DIR]

Writes ``DIR/profile-MODEL-VERTICES[-sync][-DECIMATOR].txt`` (the report's stages, then pstats by cumulative and
by own time), and prints it.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import load_model  # noqa: E402

import warpcage  # noqa: E402


def on_device(V: np.ndarray, F: np.ndarray, device: str):
    return wp.array(V, dtype=wp.vec3d, device=device), wp.array(F.astype(np.int32), dtype=wp.vec3i, device=device)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="igea_x16", help="a shared model, or igea_x4 / igea_x16 (subdivided)")
    parser.add_argument("--vertices", type=int, default=10002, help="cage vertices asked for")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--decimator", default="auto")
    parser.add_argument("--sync", action="store_true", help="every launch waits for its kernel")
    parser.add_argument("--lines", type=int, default=45, help="functions listed per table")
    parser.add_argument("--out", default=None, help="folder for the text (default: print only)")
    args = parser.parse_args()

    wp.init()
    base = load_model(args.model.split("_x")[0])
    warpcage.generate_cage(*on_device(*base, args.device), vertices=min(args.vertices, 2002), device=args.device,
                           decimator=args.decimator)  # loads the kernels
    V, F = on_device(*load_model(args.model), args.device)
    wp.synchronize_device(args.device)
    wp.config.verify_cuda = args.sync
    profiler = cProfile.Profile()
    tic = time.perf_counter()
    profiler.enable()
    result = warpcage.generate_cage(V, F, vertices=args.vertices, device=args.device, decimator=args.decimator)
    wp.synchronize_device(args.device)
    profiler.disable()
    seconds = time.perf_counter() - tic
    wp.config.verify_cuda = False

    text = io.StringIO()
    report = result.report
    stages = ", ".join(f"{k} {v:.2f}" for k, v in report.seconds.items() if isinstance(v, (int, float)))
    print(f"{args.model} ({len(F)} faces) -> {args.vertices} vertices on {args.device}, decimator {args.decimator},"
          f" sync {args.sync}: {seconds:.2f} s under the profiler, valid {result.valid}, {len(result.F)} faces",
          file=text)
    print(f"stages (s): {stages}", file=text)
    start = report.initial_cage
    print(f"start: {report.strategy}, decimator {start.get('decimator')}, {start.get('faces')} faces; attempts "
          f"{[a.get('strategy') for a in report.attempts]}", file=text)
    for order in ("cumulative", "tottime"):
        print(f"\n== by {order}", file=text)
        pstats.Stats(profiler, stream=text).sort_stats(order).print_stats(args.lines)
    print(text.getvalue())
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        name = f"profile-{args.model}-{args.vertices}{'-sync' if args.sync else ''}"
        name += "" if args.decimator == "auto" else f"-{args.decimator}"
        (out / f"{name}.txt").write_text(text.getvalue())


if __name__ == "__main__":
    main()
