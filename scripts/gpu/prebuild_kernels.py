"""Compile warpcage's Warp kernels for a CUDA architecture ahead of time, on a machine without a GPU.

Warp compiles each kernel module with NVRTC on its first use on a GPU; for the exact predicates of
``warpcage.kernels.intersect`` that takes minutes. Compiled here into a Warp kernel cache (the same
file names Warp looks up at run time, as with ``WARP_CACHE_PATH``), the GPU machine finds them and
loads them at once, provided the module's source has not changed since (a changed module is
compiled again there, as without this cache).

Usage::

    python scripts/gpu/prebuild_kernels.py CACHE_DIR [--arch 90] [--list FILE]

Compiles every module of ``warpcage.kernels`` and the test modules that define kernels. ``--list``
writes the module folders this source needs (relative to ``CACHE_DIR``), one a line, for packing.
Modules already in the cache are not compiled again.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("cache", type=Path, help="Warp kernel cache base (as WARP_CACHE_PATH)")
    parser.add_argument("--arch", type=int, default=90, help="CUDA architecture (90: H100 and H200)")
    parser.add_argument("--list", type=Path, default=None, help="write the needed module folders here")
    args = parser.parse_args()

    import warp as wp

    wp.config.kernel_cache_dir = str(args.cache)
    wp.config.log_level = wp.LOG_WARNING
    wp.config.quiet = True
    wp.init()
    if args.arch not in wp.get_cuda_supported_archs():
        print(f"this Warp build cannot compile for sm_{args.arch}", file=sys.stderr)
        return 2
    import warpcage.kernels

    modules = [importlib.import_module(f"warpcage.kernels.{info.name}")
               for info in sorted(pkgutil.iter_modules(warpcage.kernels.__path__), key=lambda i: i.name)]
    # test modules are imported by pytest under their file name (tests/ is no package)
    sys.path.insert(0, str(ROOT / "tests"))
    for path in sorted((ROOT / "tests").glob("test_*.py")):
        if "@wp.kernel" in path.read_text():
            modules.append(importlib.import_module(path.stem))

    cache_root = Path(wp.config.kernel_cache_dir)
    folders = []
    for module in modules:
        tic = time.perf_counter()
        try:
            artifacts = wp.compile_aot_module(module, arch=args.arch, use_ptx=False)
        except RuntimeError as error:  # a module of generic kernels without overloads
            print(f"{module.__name__}: skipped ({error})", flush=True)
            continue
        for path in artifacts:
            folders.append(str(Path(path).parent.relative_to(cache_root.parent)))
        print(f"{module.__name__}: {time.perf_counter() - tic:.1f} s", flush=True)
    if args.list is not None:
        args.list.write_text("".join(f"{folder}\n" for folder in sorted(set(folders))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
