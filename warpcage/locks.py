"""The parts of warpcage's dependencies that one thread at a time may run, and the lock of each.

``generate_cage``, ``bind``, ``deform`` and ``verify_files`` may be called from several threads at
once (a program's own threads, a Dask worker with several threads). Everything they run is safe
to run concurrently except what is locked here, for the reason given:

- :data:`PYMESHLAB`: pymeshlab (vcglib and MeshLab's filter plugins) keeps process-wide state;
  two threads inside its filters crash the process (seen in quadric edge collapse). Every
  ``pymeshlab.MeshSet`` of the package (decimation, the hull, the audit) is made and used under it.
- :data:`FAST_SIMPLIFICATION`: fast-simplification's collapse keeps its mesh in global C++ vectors.
- :func:`cuda_device_lock`, one per CUDA device, held by :func:`warpcage.device.use_device` for a
  whole call on that device: Warp's radix sort (every BVH build, every sort on the device) keeps its
  temporary buffer in a process-wide table keyed by stream, without a lock, and every thread uses
  the device's one stream; two threads sorting at once free each other's buffer (an illegal memory
  access, seen with two threads' first ``generate_cage`` on an H100). Calls on one GPU from several
  threads therefore take turns; on the CPU they run at once.

One hazard is not a lock: where pymeshlab's libraries and Warp's are loaded on a thread that then
ends, the heap is found corrupt afterwards (``malloc_consolidate(): unaligned fastbin chunk``,
signal 6, at the latest when the process exits; seen with a single ``generate_cage`` on one worker
thread, nothing else running). Loaded on the main thread, or on a thread that never ends, they
are safe. :func:`native_libraries_first` loads them so, once, on the first look-up of a public name
(``warpcage.generate_cage``) and before warpcage starts Warp.

Warp's launches are safe: a CPU launch runs on the calling thread (and :mod:`warpcage.launch`
already runs chunks of one launch from several). Two things of Warp's are not, and are handled
where the device is: it loads a kernel module on its first launch, and two threads loading one
module at once break the other's launches (:func:`warpcage.device.load_kernels` loads every module
first, one thread at a time); and its *current device* is one per process
(:func:`warpcage.device.use_device` shares it between threads). A lock here is held for the
dependency's call alone: the Warp stages around it stay concurrent.
"""

from __future__ import annotations

import importlib
import threading

PYMESHLAB = threading.RLock()  # re-entrant: the hull's remeshing calls the convex hull under it
FAST_SIMPLIFICATION = threading.Lock()
_CUDA_DEVICES: dict[str, threading.RLock] = {}
_CUDA_DEVICES_GUARD = threading.Lock()


def cuda_device_lock(name: str) -> threading.RLock:
    """The lock of the CUDA device ``name`` (``"cuda:0"``; see above), re-entrant: a call may
    make another inside it."""
    with _CUDA_DEVICES_GUARD:
        return _CUDA_DEVICES.setdefault(name, threading.RLock())

_loaded = threading.Event()
_loading = threading.Lock()


def native_libraries_first() -> None:
    """Import pymeshlab (where installed) and Warp, in that order, on the main thread, or, called
    from another thread, on a daemon thread that stays (see above). Later calls return at once."""
    if _loaded.is_set():
        return
    with _loading:
        if _loaded.is_set():
            return
        if threading.current_thread() is threading.main_thread():
            _import_native_libraries()
        else:
            imported = threading.Event()

            def load_and_stay():
                try:
                    _import_native_libraries()
                finally:
                    imported.set()
                threading.Event().wait()  # the hazard comes with the end of the thread that loaded them

            threading.Thread(target=load_and_stay, name="warpcage-loader", daemon=True).start()
            imported.wait()
        _loaded.set()


def _import_native_libraries() -> None:
    for name in ("pymeshlab", "warp"):
        try:
            importlib.import_module(name)
        except ImportError:  # pymeshlab is needed only by the starts that decimate
            pass
