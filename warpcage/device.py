"""The Warp device of a run, moving ``(V, F)`` between numpy and Warp, and meshes on the device:
the static BVH of the model, and the cage of one iteration.

Kernels take float64 positions (``wp.vec3d``) for their decisions and a float32 ``wp.Mesh`` for the
broad phase; both are made here, once per mesh state, from one upload of the positions and one of
the faces (or none, for ``wp.array`` input). Every copy goes through :mod:`warpcage.transfers`,
which counts them. The device is explicit: a function given ``wp.array``s works on theirs, one
given numpy on ``device`` (default the current one, which only the entry points set, with
:func:`use_device`), and every ``wp.empty`` and ``wp.launch`` here names it. A mesh reaches
kernels as one argument, its :class:`~warpcage.kernels.meshes.MeshView` (``DeviceMesh.view``).
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import warp as wp

from .kernels.arrays import bounds, index_range, to_float32, to_float64
from .kernels.meshes import MeshView
from .locks import cuda_device_lock, native_libraries_first
from .mesh import InputError, numeric_array
from .geometry import face_normals
from .topology import HalfEdges
from .transfers import build_mesh, download, refit_mesh, upload


#: What Warp's native library prints on stderr, when it starts, on a machine without a CUDA driver.
NO_CUDA_DRIVER_NOTE = "Could not find or load the NVIDIA CUDA driver"

_init_lock = threading.Lock()
_initialized = False


def init_warp() -> None:
    """Initialise Warp once, quietly, without its note that no CUDA driver was found.

    A library says nothing unless asked: where warpcage is the first to start Warp and Warp's log
    level is still its default (``LOG_INFO``), the level becomes ``LOG_WARNING``, which silences
    Warp's start-up banner and its ``Module ... load ...`` line per kernel module; warnings stay.
    Whoever wants those messages starts Warp first (``wp.init()``), or sets
    ``wp.config.log_level = wp.LOG_INFO`` after warpcage has started it.

    Warp 1.20 has no setting to skip CUDA at start-up: ``wp.init()`` always probes the driver and,
    where there is none, its native code writes :data:`NO_CUDA_DRIVER_NOTE` straight to file
    descriptor 2. Only during that call, stderr goes to a temporary file; afterwards every line of
    it but that note is written back to stderr. Whoever asks for a CUDA device is told by
    :func:`resolve_device` instead, in one line.
    """
    global _initialized
    with _init_lock:
        if _initialized:
            return
        native_libraries_first()
        if not _warp_started():
            _quiet_by_default()
        try:
            saved = os.dup(2)
        except OSError:  # no stderr to guard
            wp.init()
            _initialized = True
            return
        with tempfile.TemporaryFile() as captured:
            sys.stderr.flush()
            os.dup2(captured.fileno(), 2)
            try:
                wp.init()
                _initialized = True
            finally:
                os.dup2(saved, 2)
                os.close(saved)
                captured.seek(0)
                _echo_all_but_the_note(captured.read())


def _warp_started() -> bool:
    """Whether Warp's runtime exists already (someone called ``wp.init()`` or used Warp)."""
    try:
        from warp._src import context
    except ImportError:  # older Warp
        from warp import context
    return getattr(context, "runtime", None) is not None


def _quiet_by_default() -> None:
    """Warp's informational messages off, unless its log level was changed from the default."""
    if hasattr(wp.config, "log_level"):
        if wp.config.log_level == wp.LOG_INFO:
            wp.config.log_level = wp.LOG_WARNING
    elif hasattr(wp.config, "quiet"):  # Warp before the log levels
        wp.config.quiet = True


def _echo_all_but_the_note(output: bytes) -> None:
    """Write ``output`` to stderr, less the lines holding :data:`NO_CUDA_DRIVER_NOTE`."""
    lines = output.decode("utf-8", errors="replace").splitlines(keepends=True)
    kept = "".join(line for line in lines if NO_CUDA_DRIVER_NOTE not in line)
    if kept:
        sys.stderr.write(kept)
        sys.stderr.flush()


def resolve_device(device=None) -> str:
    """The Warp device to run on: ``device`` if given, else CUDA when present, else the CPU.

    Parameters
    ----------
    device : str, wp.Device or None
        ``"cpu"``, ``"cuda"``, ``"cuda:0"``, ...

    Returns
    -------
    str
        The device's alias, e.g. ``"cpu"`` or ``"cuda:0"``.

    Raises
    ------
    InputError
        An unknown device, or a CUDA device where CUDA is not available.
    """
    init_warp()
    if device is None:
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    if isinstance(device, wp.Device):
        return device.alias
    if not isinstance(device, str):
        raise InputError(f"device must be a name such as 'cpu' or 'cuda:0'; got {type(device).__name__}")
    available = ", ".join(str(d) for d in wp.get_devices())
    name = device.strip().lower()
    if name.startswith("cuda") and not wp.is_cuda_available():
        # asked before wp.get_device, which prints native CUDA errors where there is no driver
        raise InputError(f"unknown or unavailable device '{device}': no CUDA driver or GPU found "
                         f"(available: {available})")
    try:
        return str(wp.get_device(name))
    except (ValueError, RuntimeError):
        raise InputError(f"unknown or unavailable device '{device}' (available: {available})") from None


class _Lease:
    """Warp's current device as the entry points hold it: one per process, shared by threads.

    ``wp.ScopedDevice`` saves the current device, sets its own and puts the saved one back on exit:
    two threads whose scopes interleave can leave the wrong device current after both have
    finished. Here the first thread to enter saves the caller's device and the last to leave puts it
    back; other threads asking for the device it entered with share it, and a thread asking for
    another waits until the others have left. A thread already inside may switch to another device
    (a nested call), once it is alone; no other thread joins until it has switched back."""

    def __init__(self):
        self.changed = threading.Condition()
        self.device = None  # Warp's current device while any thread is inside
        self.base = None  # the device the first thread entered with: the one others may join
        self.holders: dict[int, int] = {}  # thread id -> scopes it is inside
        self.saved = None  # the current device before the first scope

    def _may_enter(self, me: int, device) -> bool:
        if not self.holders:
            return True
        if me in self.holders:
            return device == self.device or len(self.holders) == 1
        return device == self.device == self.base

    def enter(self, device):
        me = threading.get_ident()
        with self.changed:
            while not self._may_enter(me, device):
                self.changed.wait()
            previous = self.device
            if previous is None:
                self.saved, self.base = wp.get_device(), device
            if device != previous:
                wp.set_device(device)
                self.device = device
            self.holders[me] = self.holders.get(me, 0) + 1
        return previous

    def leave(self, previous):
        me = threading.get_ident()
        with self.changed:
            self.holders[me] -= 1
            if not self.holders[me]:
                del self.holders[me]
            if not self.holders:
                wp.set_device(self.saved)
                self.device = self.base = None
            elif previous is not None and previous != self.device:  # the end of a nested switch
                wp.set_device(previous)
                self.device = previous
            self.changed.notify_all()


_lease = _Lease()


#: Warp's own kernel modules that warpcage launches, beside its own (``warpcage.kernels``).
WARP_KERNEL_MODULES = ("warp.geometry.sparse_marching_cubes",)
_kernels_lock = threading.Lock()
_kernels_loaded: set[str] = set()  # the devices every kernel module is loaded on


def _kernel_modules() -> list[str]:
    """The names of the Warp modules warpcage launches kernels of: its own kernel modules that
    define a kernel, and :data:`WARP_KERNEL_MODULES`."""
    import importlib
    import pkgutil

    import warp.geometry  # noqa: F401 - registers WARP_KERNEL_MODULES

    from . import kernels

    names = []
    for info in sorted(pkgutil.iter_modules(kernels.__path__), key=lambda i: i.name):
        module = importlib.import_module(f"{kernels.__name__}.{info.name}")
        if any(isinstance(v, wp.Kernel) and v.module.name == module.__name__ for v in vars(module).values()):
            names.append(module.__name__)
    return names + list(WARP_KERNEL_MODULES)


def load_kernels(device) -> None:
    """Compile (once; Warp caches them on disk) and load every kernel module warpcage launches on
    ``device``, one thread at a time. Warp loads a module on its first launch, and two threads
    loading one module at once leave a launch on a module that the other load has just replaced
    and unloaded (on CUDA: an illegal memory access, seen with two threads' first cages)."""
    device = wp.get_device(device)
    if device.alias in _kernels_loaded:
        return
    with _kernels_lock:
        if device.alias in _kernels_loaded:
            return
        for name in _kernel_modules():
            wp.load_module(name, device=device)
        _kernels_loaded.add(device.alias)


def kernels_compiled(device) -> bool | None:
    """Whether :func:`load_kernels` will find every module already compiled for ``device`` in Warp's
    kernel cache (then loading takes well under a second; otherwise Warp compiles them first, about
    16 s on a 2-core CPU). None where this Warp keeps its cache in a way not known here. Prints nothing."""
    device = wp.get_device(device)
    if device.alias in _kernels_loaded:
        return True
    try:
        for name in _kernel_modules():
            module = wp.get_module(name)
            dims = {1, module.options["block_dim"]} if device.is_cpu else {module.options["block_dim"]}
            if not any(os.path.exists(os.path.join(wp.config.kernel_cache_dir, module.get_module_identifier(dim),
                                                   module._get_compile_output_name(device, block_dim=dim)))
                       for dim in dims):  # a CPU launch's block size is 1 unless Warp's CPU blocks are on
                return False
        return True
    except Exception:  # a private part of Warp's API, renamed or changed
        return None


@contextmanager
def use_device(device):
    """``with use_device("cuda:0"):`` makes ``device`` Warp's current device, as ``wp.ScopedDevice``
    does, but safely from several threads at once (:class:`_Lease`), with every kernel module loaded
    on it (:func:`load_kernels`); the entry points use it. On a CUDA device it holds the device's
    lock (:func:`warpcage.locks.cuda_device_lock`): calls from several threads take turns there."""
    device = wp.get_device(device)
    load_kernels(device)
    if not device.is_cuda:
        with _leased(device):
            yield device
        return
    with cuda_device_lock(device.alias), _leased(device), device.context_guard:  # the context: per thread in CUDA
        yield device


@contextmanager
def _leased(device):
    previous = _lease.enter(device)
    try:
        yield
    finally:
        _lease.leave(previous)


def as_numpy_V(V) -> np.ndarray:
    """Float64 numpy copy of numpy- or Warp-held positions; ``wp.vec3``/``wp.vec3d`` give (n, 3).

    The shape of other inputs is left as it is, for :func:`warpcage.mesh.check_arrays` to judge.

    Raises
    ------
    InputError
        ``V`` is not an array of numbers.
    """
    if isinstance(V, wp.array):
        V = download(V)
        V = V.reshape(-1, 3) if V.ndim == 1 and V.size % 3 == 0 else V
    return numeric_array(V, "V", np.float64)


def as_numpy_F(F) -> np.ndarray:
    """Numpy array of numpy- or Warp-held triangle indices; flat ones (length 3m) become (m, 3).

    Raises
    ------
    InputError
        ``F`` is not an array of numbers.
    """
    if isinstance(F, wp.array):
        F = download(F)
    F = numeric_array(F, "F")
    return F.reshape(-1, 3) if F.ndim == 1 and F.size % 3 == 0 else F


def vec3d_array(V, device=None) -> wp.array:
    """``(n, 3)`` positions as ``wp.vec3d``: a ``wp.array`` converted on its device, numpy uploaded to
    ``device`` (default the current one)."""
    if isinstance(V, wp.array):
        if V.dtype == wp.vec3d:
            return V
        out = wp.empty(V.shape[0], dtype=wp.vec3d, device=V.device)
        wp.launch(to_float64, dim=V.shape[0], inputs=[V], outputs=[out], device=V.device)
        return out
    return upload(np.asarray(V, dtype=np.float64).reshape(-1, 3), wp.vec3d, device)


def vec3i_array(F, device=None) -> wp.array:
    """``(m, 3)`` triangles as ``wp.vec3i`` (a flat ``wp.int32`` array is viewed as such; numpy is
    uploaded to ``device``, default the current one)."""
    if isinstance(F, wp.array):
        return F if F.dtype == wp.vec3i else F.reshape((-1, 3)).view(wp.vec3i)
    return upload(np.asarray(F).reshape(-1, 3), wp.vec3i, device)


def int_array(values, device=None) -> wp.array:
    """``values`` as ``wp.int32`` (a ``wp.array`` as it is; numpy uploaded to ``device``)."""
    return values if isinstance(values, wp.array) else upload(values, wp.int32, device)


def all_indices(count: int, device=None) -> wp.array:
    """``0, 1, ..., count - 1`` as ``wp.int32``, made on ``device`` (default the current one)."""
    device = wp.get_device(device)
    out = wp.empty(count, dtype=wp.int32, device=device)
    if count:
        wp.launch(index_range, dim=count, outputs=[out], device=device)
    return out


@dataclass
class DeviceMesh:
    """A triangle mesh on the device: float32 BVH plus float64 positions and vec3i faces."""

    mesh: wp.Mesh
    points: wp.array  # (n,) vec3d
    tris: wp.array  # (m,) vec3i
    num_vertices: int
    num_faces: int
    pad: float  # broad-phase padding, covers float32 rounding of the BVH boxes
    signed: bool = True  # inside/outside is meaningful (closed); on an open model only distances are

    @property
    def id(self):
        return self.mesh.id

    @property
    def device(self) -> wp.Device:
        """The device the mesh lives on (its arrays', its BVH's)."""
        return self.points.device

    @property
    def view(self) -> MeshView:
        """The mesh as kernels take it: one :class:`~warpcage.kernels.meshes.MeshView` argument."""
        view = MeshView()
        view.id = self.mesh.id
        view.points = self.points
        view.tris = self.tris
        view.pad = self.pad
        view.is_signed = int(self.signed)
        return view


def device_mesh(V, F, winding: bool = False, device=None) -> DeviceMesh:
    """``V`` (n, 3) and ``F`` (m, 3) on the device, with their BVH.

    ``V`` and ``F`` may be numpy arrays (uploaded once each to ``device``, default the current one)
    or ``wp.array``s (``wp.vec3``/``wp.vec3d`` points, ``wp.vec3i`` or flat ``wp.int32`` indices),
    used in place on their device.
    """
    host_V = None if isinstance(V, wp.array) else np.asarray(V, dtype=np.float64).reshape(-1, 3)
    device = V.device if host_V is None else wp.get_device(device)
    points = vec3d_array(V if host_V is None else host_V, device)
    tris = vec3i_array(F, device)
    if tris.shape[0] == 0 or points.shape[0] == 0:  # wp.Mesh would fail hard (a crash, not an error)
        raise ValueError("a BVH needs at least one face")
    return _on_device(points, tris, winding, _pad(points if host_V is None else host_V))


def _on_device(points: wp.array, tris: wp.array, winding: bool, pad: float) -> DeviceMesh:
    """The BVH of ``points`` (vec3d) and ``tris`` (vec3i), its float32 points and flat index
    buffer made on their device from them."""
    device = points.device
    points32 = wp.empty(points.shape[0], dtype=wp.vec3, device=device)
    if points.shape[0]:
        wp.launch(to_float32, dim=points.shape[0], inputs=[points], outputs=[points32], device=device)
    mesh = build_mesh(points32, tris.view(wp.int32).flatten(), winding)
    return DeviceMesh(mesh, points, tris, points.shape[0], tris.shape[0], pad)


def _pad(V) -> float:
    """Broad-phase padding of a mesh with positions ``V``: numpy, or ``wp.vec3d`` on the device
    (then its bounds are reduced there and six numbers come back)."""
    if len(V) == 0:
        return 4.0 * float(np.finfo(np.float32).eps) + 1e-7
    if isinstance(V, wp.array):
        box = wp.array(np.array([np.inf] * 3 + [-np.inf] * 3), dtype=wp.float64, device=V.device)
        wp.launch(bounds, dim=V.shape[0], inputs=[V], outputs=[box], device=V.device)
        lo, hi = np.split(download(box), 2)
    else:
        lo, hi = V.min(axis=0), V.max(axis=0)
    scale = float(np.maximum(np.abs(lo), np.abs(hi)).max())
    extent = float(np.linalg.norm(hi - lo))
    return 4.0 * float(np.finfo(np.float32).eps) * max(scale, 1e-30) + 1e-7 * extent


@dataclass(eq=False)
class DeviceCage(DeviceMesh):
    """One state of the cage for the queries of an iteration: ``V`` (n, 3) float64 and ``F`` (m, 3)
    int64 on the host, where the driver edits them, the same on the device with their BVH, uploaded
    and built once; connectivity and face normals computed once, on first use."""

    V: np.ndarray = None
    F: np.ndarray = None

    @cached_property
    def half(self) -> HalfEdges:
        return HalfEdges(self.F, len(self.V))

    @cached_property
    def normals(self) -> tuple[np.ndarray, np.ndarray]:
        """Unit normals (m, 3) and areas (m,) of the faces."""
        return face_normals(self.V, self.F)


def device_cage(V, F, device=None) -> DeviceCage:
    """The cage ``(V, F)`` on the device with its BVH, and host copies.

    numpy ``V`` (n, 3) and ``F`` (m, 3) are uploaded once each to ``device`` (default the current
    one); ``wp.array``s (``wp.vec3d`` points, ``wp.vec3i`` faces) are used in place on their device
    and downloaded once each.
    """
    host_V, host_F = as_numpy_V(V).copy(), as_numpy_F(F).astype(np.int64)
    device = V.device if isinstance(V, wp.array) else wp.get_device(device)
    points = vec3d_array(V if isinstance(V, wp.array) else host_V, device)
    tris = vec3i_array(F if isinstance(F, wp.array) else host_F, device)
    return DeviceCage(**_on_device(points, tris, False, _pad(host_V)).__dict__, V=host_V, F=host_F)


def moved_cage(cage: DeviceCage, V: np.ndarray) -> DeviceCage:
    """``cage`` with its vertices at ``V`` (same faces): the positions uploaded, the BVH refitted in
    place. ``cage`` shares that BVH and must not be queried afterwards."""
    V = np.asarray(V, dtype=np.float64)
    points = vec3d_array(V, cage.device)
    wp.launch(to_float32, dim=len(V), inputs=[points], outputs=[cage.mesh.points], device=cage.device)
    refit_mesh(cage.mesh)
    moved = DeviceCage(cage.mesh, points, cage.tris, len(V), cage.num_faces, _pad(V), V=V, F=cage.F)
    if "half" in cage.__dict__:
        moved.half = cage.half
    return moved
