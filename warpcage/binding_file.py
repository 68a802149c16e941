"""Bindings saved and loaded (``.npz``): a large model is bound once.

The file holds the weights (as bound: float32 or float64), the method, the rest cage's vertices
and faces as given to :func:`warpcage.bind` and the points outside or on the cage. Loading checks
the format and, given the cage the caller means to deform, that the binding belongs to it: a
mismatch is one line of :class:`~warpcage.mesh.InputError`.
"""

from __future__ import annotations

import io
import os
import zipfile

from dataclasses import dataclass

import numpy as np

from .device import as_numpy_F, as_numpy_V
from .mesh import InputError, atomic_write, check_arrays

FORMAT = "warpcage-binding"
VERSION = 1


def save_binding(binding, path) -> None:
    """Write ``binding`` (a :class:`~warpcage.deform.Binding`) to ``path`` atomically (nothing is
    left on failure, an existing file stays as it was). The file is encoded in memory first
    (:func:`~warpcage.mesh.atomic_write`), so saving needs a second copy of the weights' size."""
    if binding.cage_V is None or binding.faces is None:
        raise InputError("this binding does not hold its rest cage; bind it again to save it")
    if os.path.splitext(os.fspath(path))[1].lower() != ".npz":
        raise InputError(f"a binding is saved as .npz, not {os.fspath(path)!r}")
    arrays = dict(format=np.array(FORMAT), version=np.array(VERSION), method=np.array(binding.method),
                  cage_V=binding.cage_V, cage_F=binding.faces, weights=binding.weights.numpy(),
                  outside=np.asarray(binding.outside, dtype=np.int64), on_cage=np.array(binding.on_cage))
    if binding.face_weights is not None:
        arrays["face_weights"] = binding.face_weights.numpy()

    def encode() -> bytes:
        buffer = io.BytesIO()
        np.savez(buffer, **arrays)
        return buffer.getvalue()

    atomic_write(path, encode)


@dataclass
class StoredBinding:
    """What a binding file holds, as numpy (:meth:`warpcage.deform.Binding.load` puts it on the device)."""

    method: str
    cage_V: np.ndarray
    cage_F: np.ndarray
    weights: np.ndarray
    face_weights: np.ndarray | None
    outside: np.ndarray
    on_cage: int


def read_binding(path, cage_V=None, cage_F=None) -> StoredBinding:
    """Read a binding written by :func:`save_binding`; with ``cage_V`` and ``cage_F``, check that
    it was bound to that cage.

    Raises
    ------
    InputError
        Missing or unreadable file, not a binding, or bound to another cage.
    """
    name = os.path.basename(os.fspath(path))
    try:
        with np.load(path, allow_pickle=False) as data:
            stored = {key: data[key] for key in data.files}
    except FileNotFoundError:
        raise InputError(f"no binding file {os.fspath(path)!r}") from None
    except (OSError, ValueError, zipfile.BadZipFile) as error:
        raise InputError(f"{name} is not a readable .npz binding ({error})") from None
    if str(stored.get("format", "")) != FORMAT or int(stored.get("version", -1)) != VERSION:
        raise InputError(f"{name} is not a warpcage binding (version {VERSION})")
    V, F = stored["cage_V"], stored["cage_F"]
    if cage_V is not None and cage_F is not None:
        _check_same_cage(name, V, F, *check_arrays(as_numpy_V(cage_V), as_numpy_F(cage_F)))
    return StoredBinding(str(stored["method"]), V, F, stored["weights"], stored.get("face_weights"),
                         stored["outside"], int(stored["on_cage"]))


def _check_same_cage(name: str, V, F, cage_V, cage_F) -> None:
    """One line saying how ``(cage_V, cage_F)`` differs from the binding's cage, raised."""
    if cage_V.shape != V.shape or cage_F.shape != F.shape:
        raise InputError(f"{name} was bound to a cage of {len(V)} vertices and {len(F)} faces, not this one of "
                         f"{len(cage_V)} vertices and {len(cage_F)} faces")
    if np.any(cage_F != F):
        first = int(np.flatnonzero((cage_F != F).any(1))[0])
        raise InputError(f"{name} was bound to a cage with other faces (face {first} differs)")
    scale = max(float(np.abs(V).max()), 1e-300)
    moved = np.abs(cage_V - V).max(axis=1) > 1e-9 * scale
    if moved.any():
        raise InputError(f"{name} was bound to this cage at another rest pose ({int(moved.sum())} of {len(V)} "
                         "vertices differ)")
