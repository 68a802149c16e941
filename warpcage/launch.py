"""Kernel launches over rows, spread across the CPU's cores.

Warp runs a CPU launch on one thread. For a kernel whose threads are independent (each reads
shared inputs and writes only its own row of the outputs) the rows can be cut into chunks with the
same result, bit for bit; Warp releases the GIL while a chunk runs, so the chunks run at once, one
per core. On CUDA, and for launches too small to gain, it is one plain ``wp.launch``.

Used for the large queries (the envelope's distance samples, the nearest point of every model
vertex on the cage, exact winding numbers) and for the costly ones: step 3's candidate tests and the
triangle-against-model tests, whose every row is a BVH traversal with exact triangle tests.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import warp as wp

# rows of a cheap kernel (one point query) below which a second thread costs more than it saves
MIN_ROWS_PER_CHUNK = 8192
MIN_COSTLY_ROWS_PER_CHUNK = 64  # the same for a kernel whose rows each test triangles against a BVH


def cpu_threads() -> int:
    """Threads for CPU launches: ``WARPCAGE_CPU_THREADS`` if set, else the cores this process may use."""
    given = os.environ.get("WARPCAGE_CPU_THREADS")
    if given:
        return max(1, int(given))
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def launch_rows(kernel, dim: int, inputs: list, outputs: list, rows: tuple[str, ...], device=None,
                first: str | None = None, min_rows: int = MIN_ROWS_PER_CHUNK) -> None:
    """``wp.launch(kernel, dim, inputs, outputs, device)``, split by rows on the CPU.

    Parameters
    ----------
    kernel : wp.Kernel
        Its thread ``i`` reads row ``i`` of the arguments named in ``rows`` (and anything else only
        as shared input) and writes only row ``i`` of its outputs.
    rows : tuple of str
        The argument names whose arrays have one row per thread (outputs among them).
    device : the Warp device, default the current one.
    first : str, optional
        The name of an ``int`` argument that receives the first row of the chunk (0 for a single
        launch): a kernel that decodes its row from ``first + wp.tid()`` and indexes whole arrays
        with it needs no array cut (``rows`` may then be empty).
    min_rows : int
        Rows per chunk below which the launch is not split.
    """
    device = wp.get_device(device)
    names = [arg.label for arg in kernel.adj.args]
    unknown = (set(rows) | ({first} if first else set())) - set(names)
    if unknown:
        raise ValueError(f"{kernel.key} has no arguments {sorted(unknown)}")
    args = list(inputs) + list(outputs)
    at = names.index(first) if first else -1
    chunks = min(cpu_threads(), dim // max(min_rows, 1)) if device.is_cpu else 1
    if chunks <= 1:
        if at >= 0:
            args[at] = 0
        wp.launch(kernel, dim=dim, inputs=args[:len(inputs)], outputs=args[len(inputs):], device=device)
        return
    wp.load_module(kernel.module, device=device)  # compiled or loaded once, before the threads
    split = [i for i, name in enumerate(names) if name in rows]
    bounds = [dim * k // chunks for k in range(chunks + 1)]

    def run(start: int, end: int) -> None:
        part = [a[start:end] if i in split else a for i, a in enumerate(args)]
        if at >= 0:
            part[at] = start
        wp.launch(kernel, dim=end - start, inputs=part[:len(inputs)], outputs=part[len(inputs):], device=device)

    futures = [_pool().submit(run, a, b) for a, b in zip(bounds[:-2], bounds[1:-1])]
    run(bounds[-2], bounds[-1])  # the last chunk on this thread
    for future in futures:
        future.result()


_POOL: tuple[int, int, ThreadPoolExecutor] | None = None  # (process id, threads, pool)
_POOL_LOCK = threading.Lock()  # several threads may launch at once (warpcage.locks)


def _pool() -> ThreadPoolExecutor:
    """The process's thread pool for launch chunks, made on first use and kept: starting threads
    for every launch cost about a tenth of a small cage's run. A new one after a fork (a batch's
    worker process inherits no threads) or when ``cpu_threads`` changes."""
    global _POOL
    threads = cpu_threads()
    with _POOL_LOCK:
        if _POOL is None or _POOL[0] != os.getpid() or _POOL[1] != threads:
            pool = ThreadPoolExecutor(max(threads - 1, 1), thread_name_prefix="warpcage-launch")
            _POOL = (os.getpid(), threads, pool)
        return _POOL[2]
