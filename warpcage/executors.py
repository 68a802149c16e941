"""Where the per-model work of a batch runs: local worker processes, or a Dask cluster.

Both executors run one function over many jobs, ``fn(job, device)``, and yield ``(job, outcome)`` as
each job finishes, in the order they finish. ``outcome`` is what ``fn`` returned, or a
:class:`Failure` when the job ran past its time, its process died, or ``fn`` raised. A failure ends
that job only: the rest go on. ``fn``, ``setup`` and the jobs must be picklable (module-level
functions, small dataclasses): each worker reads its model itself, so no mesh is ever pickled.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import signal
import sys
import time
import uuid
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import wait as wait_ready

from .launch import cpu_threads

POLL_SECONDS = 0.5
STOP_GRACE_SECONDS = 2.0
STARTED_TOPIC = "warpcage-started"
PR_SET_PDEATHSIG = 1  # linux/prctl.h


@dataclass
class Failure:
    """A job that gave no result: ``kind`` is "timeout", "crash" or "error"."""

    kind: str
    message: str
    seconds: float


def default_workers() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def is_gpu(device: str | None) -> bool:
    return device is not None and device.startswith("cuda")


class ProcessExecutor:
    """One long-lived process per worker, each on one Warp device, started once per batch (so that
    the imports and the loading of kernels are paid once per worker, not once per model).

    Parameters
    ----------
    devices : list of str or None
        One entry per worker: its Warp device (``None``: CUDA when present, else the CPU).
    setup : callable(device), optional
        Run once in each worker before its first job (imports, kernel loading); not timed.
    """

    def __init__(self, devices: list[str | None], setup=None):
        self.devices = list(devices)
        self.setup = setup

    def run(self, fn, jobs: list, timeout: float | None = None):
        context = multiprocessing.get_context("spawn")  # CUDA does not survive fork
        pending = deque(jobs)
        devices = self.devices[: len(jobs)]
        threads = max(1, cpu_threads() // max(len(devices), 1))  # CPU launches share the cores among workers
        workers = [_LocalWorker(context, fn, self.setup, d, threads) for d in devices]
        try:
            while pending or any(w.job is not None for w in workers):
                if pending:  # replace the workers that crashed or were stopped
                    workers = [w if w.alive else _LocalWorker(context, fn, self.setup, w.device, threads)
                               for w in workers]
                for worker in workers:
                    if worker.ready and worker.job is None and pending:
                        worker.start(pending.popleft())
                ready = wait_ready([w.conn for w in workers if w.alive], timeout=_next_wait(workers, timeout))
                for worker in workers:
                    if worker.alive and worker.conn in ready:
                        yield from worker.receive()
                    elif worker.job is not None and timeout is not None and time.monotonic() - worker.started > timeout:
                        seconds = time.monotonic() - worker.started
                        yield worker.job, Failure("timeout", f"timed out after {timeout:g} s", seconds)
                        worker.job = None
                        worker.stop()
        finally:
            for worker in workers:
                worker.stop()


def _next_wait(workers, timeout: float | None) -> float:
    """Seconds until the next check: the nearest deadline of a running job, at most POLL_SECONDS."""
    if timeout is None:
        return POLL_SECONDS
    left = [w.started + timeout - time.monotonic() for w in workers if w.job is not None]
    return max(0.0, min([POLL_SECONDS] + left))


class _LocalWorker:
    """A worker process, its end of the pipe and the job it runs."""

    def __init__(self, context, fn, setup, device, threads: int):
        self.device = device
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_worker_main, args=(child, fn, setup, device, threads), daemon=True)
        self.process.start()
        child.close()
        self.alive, self.ready = True, False
        self.job = None
        self.started = 0.0

    def start(self, job) -> None:
        self.job, self.started = job, time.monotonic()
        self.conn.send(job)

    def receive(self):
        """Read one message; yield the job it finishes, if it finishes one."""
        try:
            kind, payload = self.conn.recv()
        except (EOFError, OSError):  # the process died
            was_ready = self.ready
            self.stop()
            if self.job is not None:
                job, self.job = self.job, None
                yield job, Failure("crash", f"the worker process died (exit code {self.process.exitcode})",
                                   time.monotonic() - self.started)
            elif not was_ready:
                raise RuntimeError(f"a worker on {self.device or 'the default device'} died while starting") from None
            return
        if kind == "ready":
            self.ready = True
        elif kind == "setup_error":
            raise RuntimeError(f"a worker on {self.device or 'the default device'} could not start: {payload}")
        else:
            job, self.job = self.job, None
            yield job, (payload if kind == "done" else Failure("error", payload, time.monotonic() - self.started))

    def stop(self) -> None:
        """End the process: SIGTERM (the worker exits cleanly, its partial writes removed), then SIGKILL."""
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(STOP_GRACE_SECONDS)
            if self.process.is_alive():
                self.process.kill()
        self.process.join()
        self.conn.close()
        self.alive = self.ready = False


def _worker_main(conn, fn, setup, device, threads: int) -> None:
    _die_with_parent()
    os.environ.setdefault("WARPCAGE_CPU_THREADS", str(threads))  # unless the user chose
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what an interrupt stops
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))  # SystemExit: atomic writes clean up
    try:
        if setup is not None:
            setup(device)
    except Exception as exc:
        conn.send(("setup_error", _one_line(exc)))
        return
    conn.send(("ready", None))
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        try:
            conn.send(("done", fn(job, device)))
        except Exception as exc:
            conn.send(("error", _one_line(exc)))


def _die_with_parent() -> None:
    """On Linux, have the kernel SIGKILL this worker when the batch's process dies (a SIGKILL to it
    alone would otherwise leave the worker writing into the output folder of the batch resumed
    after it). Elsewhere the worker ends at its next job, when the pipe is closed."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    parent = os.getppid()
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent died before the call
        os._exit(1)


class DaskExecutor:
    """The same jobs as tasks on a Dask cluster (``dask.distributed``).

    Tasks for a CUDA device ask the worker resource ``GPU: 1``, so that only workers started with
    ``--resources GPU=1`` (one per GPU, each seeing its own GPU as ``cuda:0``) take them. A task
    past its time is cancelled and its worker restarted by its nanny.

    Parameters
    ----------
    address : str
        The scheduler's address, or "local" for a ``LocalCluster`` on this machine (loopback only).
    device : str or None
        The Warp device every task runs on.
    workers : int
        Worker processes of the local cluster (one thread each); ignored for a remote scheduler.
    setup : callable(device), optional
        Run in a worker before its first job (imports, kernel loading); not timed.
    """

    def __init__(self, address: str, device: str | None, workers: int, setup=None):
        self.address, self.device, self.workers, self.setup = address, device, workers, setup

    def run(self, fn, jobs: list, timeout: float | None = None):
        import logging

        from dask.distributed import Client, LocalCluster

        cluster = None
        if self.address == "local":
            cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, silence_logs=logging.ERROR,
                                   resources={"GPU": 1} if is_gpu(self.device) else None)
        client = Client(cluster if cluster is not None else self.address)
        try:
            yield from self._run(client, fn, jobs, timeout)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()

    def _run(self, client, fn, jobs, timeout):
        from dask.distributed import TimeoutError as DaskTimeout
        from dask.distributed import wait

        if self.setup is not None:
            client.register_plugin(_setup_plugin(self.setup, self.device), name="warpcage-setup")
        begun: queue.Queue = queue.Queue()
        client.subscribe_topic(STARTED_TOPIC, lambda event: begun.put(event[1]))
        resources = {"GPU": 1} if is_gpu(self.device) else None
        workers = client.scheduler_info().get("workers", {}).values()
        if resources and workers and not any(w.get("resources", {}).get("GPU") for w in workers):
            raise RuntimeError("no worker of the Dask cluster offers the resource GPU "
                               "(start them with --resources GPU=1)")
        futures = {}
        for job in jobs:
            key = f"warpcage-{uuid.uuid4().hex}"
            future = client.submit(_dask_task, fn, self.setup, self.device, key, job, key=key, pure=False,
                                   resources=resources)
            futures[future] = job
        started: dict[str, tuple[float, str]] = {}  # task key -> (start time, worker address)
        pending = set(futures)
        while pending:
            try:
                done, pending = wait(pending, timeout=POLL_SECONDS, return_when="FIRST_COMPLETED")
            except DaskTimeout:
                done = set()
            while not begun.empty():
                event = begun.get()
                started[event["key"]] = (time.monotonic(), event["worker"])
            for future in done:
                yield futures[future], _dask_outcome(future, started.get(future.key, (time.monotonic(), ""))[0])
            if timeout is None:
                continue
            for future in [f for f in pending if f.key in started and time.monotonic() - started[f.key][0] > timeout]:
                pending.discard(future)
                since, worker = started[future.key]
                seconds = time.monotonic() - since
                message = f"timed out after {timeout:g} s" + _stop_task(client, future, worker)
                yield futures[future], Failure("timeout", message, seconds)


def _setup_plugin(setup, device):
    """A worker plugin running ``setup(device)`` on every worker, present and future, as it starts,
    in the worker's main thread (Warp's CPU runtime, initialized from another thread, corrupts the
    heap by the time the process exits)."""
    from dask.distributed import WorkerPlugin

    class Setup(WorkerPlugin):
        def setup(self, worker):
            setup(device)

    return Setup()


def _dask_task(fn, setup, device, key, job):
    from dask.distributed import get_worker

    if setup is not None:
        setup(device)  # done already by the plugin: costs nothing
    worker = get_worker()
    worker.log_event(STARTED_TOPIC, {"key": key, "worker": worker.address})
    return fn(job, device)


def _dask_outcome(future, since: float):
    from dask.distributed import KilledWorker

    seconds = time.monotonic() - since
    if future.status == "finished":
        return future.result()
    # a task whose worker died after it finished is computed again (the future is pending once more):
    # exception() waits for it, and is None where it then succeeds
    exc = future.exception()
    if exc is None:
        return future.result()
    if isinstance(exc, KilledWorker):
        return Failure("crash", "the worker process died", seconds)
    return Failure("error", _one_line(exc), seconds)


def _stop_task(client, future, worker: str) -> str:
    """Cancel a task that ran past its time and restart its worker; '' or why it runs on."""
    future.cancel()
    try:
        client.restart_workers([worker], raise_for_error=True)
        return ""
    except Exception:
        return f" (its worker {worker} could not be restarted: the task runs on until it ends)"


def _one_line(exc: BaseException) -> str:
    first = (str(exc).strip().splitlines() or [""])[0]
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__
