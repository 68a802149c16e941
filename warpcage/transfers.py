"""Counted copies between numpy and the Warp device, and counted BVH builds.

Every array the pipeline sends to the device goes through :func:`upload`, every one it reads back
through :func:`download`, and every ``wp.Mesh`` it builds or refits through :func:`build_mesh` or
:func:`refit_mesh`. On CUDA each copy is a synchronisation and a transfer over the bus, and a BVH
build a sort of the whole mesh; the counts let a stage report how many it made
(``report.resolve["transfers"]``).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, fields

import numpy as np
import warp as wp

# numpy scalar type and number of components of each Warp dtype the pipeline moves
_LAYOUT = {
    wp.float32: (np.float32, 1), wp.float64: (np.float64, 1), wp.int32: (np.int32, 1),
    wp.vec2i: (np.int32, 2), wp.vec3i: (np.int32, 3), wp.vec3: (np.float32, 3), wp.vec3d: (np.float64, 3),
}
_SCALAR = {np.float32: wp.float32, np.float64: wp.float64, np.int32: wp.int32}


@dataclass
class Counts:
    uploads: int = 0
    downloads: int = 0
    uploaded_bytes: int = 0
    downloaded_bytes: int = 0
    bvh_builds: int = 0
    bvh_refits: int = 0

    def minus(self, other: "Counts") -> "Counts":
        return Counts(*(getattr(self, f.name) - getattr(other, f.name) for f in fields(self)))

    def as_dict(self) -> dict:
        return dict(self.__dict__)


_local = threading.local()  # the counts of each thread: a run's stages all run on the thread that
# called generate_cage, so runs on other threads at the same time do not add to its records


def _mine() -> Counts:
    """The calling thread's counts."""
    if not hasattr(_local, "counts"):
        _local.counts = Counts()
    return _local.counts


def counts() -> Counts:
    """A copy of the calling thread's counts so far (subtract two with :meth:`Counts.minus`)."""
    return Counts(**_mine().__dict__)


def upload(values, dtype, device=None) -> wp.array:
    """``values`` (k,) or (k, components) as a ``wp.array`` of ``dtype`` on ``device`` (default
    the current one)."""
    scalar, components = _LAYOUT[dtype]
    host = np.ascontiguousarray(values, dtype=scalar).reshape((-1, components) if components > 1 else (-1,))
    _mine().uploads += 1
    _mine().uploaded_bytes += host.nbytes
    return wp.array(host, dtype=dtype, device=wp.get_device(device))


def upload_together(parts: list, device=None) -> list[wp.array]:
    """Several arrays in one upload to ``device`` (default the current one): ``parts`` are
    ``(values, dtype)`` whose dtypes share one scalar type (e.g. ``wp.int32`` and ``wp.vec2i``);
    returns a device view of each, in order."""
    scalar = _LAYOUT[parts[0][1]][0]
    flat = [np.asarray(values, dtype=scalar).reshape(-1) for values, _ in parts]
    whole = upload(np.concatenate(flat), _SCALAR[scalar], device)
    return _views(whole, [len(values) for values in flat], [dtype for _, dtype in parts])


def empty_together(parts: list, device=None) -> tuple[wp.array, list[wp.array]]:
    """One buffer on ``device`` (default the current one) for several outputs, ``parts``
    ``(count, dtype)`` of one scalar type, so that they come back in one download: the buffer, and
    a view of each part in it."""
    scalar = _LAYOUT[parts[0][1]][0]
    sizes = [count * _LAYOUT[dtype][1] for count, dtype in parts]
    whole = wp.empty(sum(sizes), dtype=_SCALAR[scalar], device=wp.get_device(device))
    return whole, _views(whole, sizes, [dtype for _, dtype in parts])


def _views(whole: wp.array, sizes: list[int], dtypes: list) -> list[wp.array]:
    """Consecutive views of ``sizes`` scalars each into the flat ``whole``, as ``dtypes``."""
    views, begin = [], 0
    for size, dtype in zip(sizes, dtypes):
        components = _LAYOUT[dtype][1]
        if size == 0:
            views.append(wp.empty(0, dtype=dtype, device=whole.device))
            continue
        view = whole[begin:begin + size]
        views.append(view.reshape((-1, components)).view(dtype) if components > 1 else view)
        begin += size
    return views


def download(array: wp.array) -> np.ndarray:
    """The contents of ``array`` as numpy (vectors as rows)."""
    host = array.numpy()
    _mine().downloads += 1
    _mine().downloaded_bytes += host.nbytes
    return host


def build_mesh(points: wp.array, indices: wp.array, winding: bool = False) -> wp.Mesh:
    """A ``wp.Mesh`` (BVH) over float32 ``points`` and flat int32 ``indices`` already on the device
    (the mesh lives on theirs)."""
    _mine().bvh_builds += 1
    return wp.Mesh(points=points, indices=indices, support_winding_number=winding)


def refit_mesh(mesh: wp.Mesh) -> None:
    """Refit ``mesh``'s BVH after its points changed in place (same triangles)."""
    _mine().bvh_refits += 1
    mesh.refit()


class TransferLog:
    """The counts of one stage: what its start made, then each of its iterations, and the total."""

    def __init__(self):
        self._begin = self._mark = counts()
        self._start = Counts()
        self._iterations: list[Counts] = []

    def start(self) -> None:
        """Close the start (the work before the first iteration)."""
        self._start, self._mark = counts().minus(self._mark), counts()

    def iteration(self) -> None:
        """Close one iteration."""
        self._iterations.append(counts().minus(self._mark))
        self._mark = counts()

    def as_dict(self) -> dict:
        """``start`` and ``total`` as counts, ``per_iteration`` as one list per count."""
        names = [f.name for f in fields(Counts)]
        return {"start": self._start.as_dict(), "total": counts().minus(self._begin).as_dict(),
                "per_iteration": {name: [getattr(c, name) for c in self._iterations] for name in names}}
