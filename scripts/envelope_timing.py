"""The envelope's cost against the model's size, on any Warp device (no pymeshlab needed).

For igea (269k faces) and igea subdivided once (1.1M) and twice (4.3M), builds the model's BVH
and the envelope for a cage of 10000 and 20000 vertices, and records the seconds of each part
(BVH, level set, outer sheets), the shell's size and the peak memory the device's allocator held.
The shell's decimation (pymeshlab, CPU) is timed by ``scripts/envelope_sweep.py`` and the benchmark.

Usage::

    python scripts/envelope_timing.py --device cuda:0 --out envelope_cuda.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import load_model  # noqa: E402

CASES = [("igea", 10_000), ("igea_x4", 10_000), ("igea_x16", 20_000)]


def time_case(name: str, vertices: int, device: str) -> dict:
    import warp as wp

    from warpcage.device import device_mesh
    from warpcage.envelope import envelope

    V, F = load_model(name)
    with wp.ScopedDevice(device):
        one_V, one_F = V[F[0]], np.array([[0, 1, 2]])
        envelope(device_mesh(one_V, one_F), one_V, one_F, 100)  # compile and warm up
        wp.synchronize_device(device)
        tic = time.perf_counter()
        model = device_mesh(V, F, winding=False)
        wp.synchronize_device(device)
        bvh = time.perf_counter() - tic
        tic = time.perf_counter()
        EV, EF, record = envelope(model, V, F, vertices)
        wp.synchronize_device(device)
        seconds = time.perf_counter() - tic
    return {"model": name, "faces": int(len(F)), "target_vertices": vertices, "bvh_seconds": round(bvh, 4),
            "envelope_seconds": round(seconds, 4), "envelope": record}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    rows = []
    for name, vertices in CASES:
        rows.append(time_case(name, vertices, args.device))
        print(json.dumps(rows[-1]), flush=True)
    device = wp.get_device(args.device)
    payload = {"device": device.name if device.is_cuda else "cpu", "warp": wp.config.version, "rows": rows}
    args.out.write_text(json.dumps(payload, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
