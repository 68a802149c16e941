"""Cage-based deformation: bind a model to a cage once, then move it with the cage every frame.

>>> binding = warpcage.bind(model_V, cage_V, cage_F, method="mvc")     # weights on the device
>>> moved_V = warpcage.deform(binding, new_cage_V)                     # one kernel launch
>>> binding.save("model.binding.npz")                                  # bound once, loaded later
>>> check_deformed_cage(binding, new_cage_V).ok                        # no inverted face, no crossing

Two kinds of coordinates (kernels in :mod:`warpcage.kernels.coordinates` and
:mod:`warpcage.kernels.fast_mvc`):

- ``"mvc"``: mean value coordinates (Ju, Schaefer and Warren 2005); the model point is a weighted
  average of the cage vertices, which reproduces affine maps of the cage exactly, inside the cage
  and outside it.
- ``"green"``: Green coordinates (Lipman, Levin and Cohen-Or 2008); vertex coordinates plus face
  coordinates times the deformed faces' scaled normals, a conformal map in 3D: details keep their
  shape, and similarities of the cage (rotation, uniform scale, translation) are reproduced.
  Points outside the cage (``outside="allow"``) get the paper's exterior extension, continued
  across the cage face nearest to each: they follow similarities exactly too, and other
  deformations continuously within each face's region, not across the regions' borders.

The weights are dense (mean value weights do not vanish anywhere inside a closed cage): ``(#model,
#cage vertices)``, plus ``(#model, #cage faces)`` for Green, float32 by default (``precision``;
see :mod:`warpcage.weights`); :attr:`Binding.nbytes` tells their size. Binding spreads over every
CPU core or the GPU (:mod:`warpcage.weights`) and reports progress past a couple of seconds.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from .binding_file import read_binding, save_binding
from .cage_check import CageCheck, check_deformed_cage
from .device import as_numpy_F, as_numpy_V, resolve_device, use_device, vec3d_array, vec3i_array
from .kernels import coordinates as kc
from .geometry import bbox_diagonal, face_areas, signed_volume
from .launch import launch_rows
from .mesh import InputError, check_arrays, check_output_path, load_mesh, save_mesh
from .topology import edge_counts
from .weights import CPU_CHUNK, ON_CAGE_TOLERANCE, PRECISIONS, coordinates

METHODS = ("mvc", "green")
DEFAULT_CHUNK = CPU_CHUNK
#: The end of the message of model points outside the cage; the command line names its own option instead.
OUTSIDE_HINT = "pass outside='allow' to bind them anyway"
__all__ = ["METHODS", "ON_CAGE_TOLERANCE", "PRECISIONS", "Binding", "CageCheck", "bind", "check_deformed_cage",
           "deform", "deform_files"]


@dataclass
class Binding:
    """A model bound to a cage: the coordinates of every model point, held on ``device``.

    Attributes
    ----------
    method : str
        ``"mvc"`` or ``"green"``.
    device : str
        The Warp device holding the arrays.
    weights : wp.array2d of float32 or float64, shape (#model, #cage vertices)
        Mean value coordinates, or Green's vertex coordinates φ.
    face_weights : wp.array2d of float32 or float64, shape (#model, #cage faces), or None
        Green's face coordinates ψ (None for ``"mvc"``).
    cage_F : wp.array of wp.vec3i, shape (#cage faces,)
        The cage's faces, oriented outward (reversed from the input if it was inward).
    face_rest : wp.array of wp.vec4d, shape (#cage faces,), or None
        Green only: per rest face ``(|u|², |v|², u·v, sqrt(8) area)`` for the stretch factors.
    outside : (k,) int array
        Model points outside the cage (bound anyway with ``outside="allow"``: mean value
        coordinates extend outside, Green coordinates by the exterior extension).
    on_cage : int
        Model points lying on the cage (they get the linear interpolation of their face).
    cage_V : (c, 3) float64 numpy array, or None
        The rest cage's vertices (for :meth:`save`, and checking a cage against the binding).
    faces : (m, 3) int64 numpy array, or None
        The rest cage's faces as given to :func:`bind` (before any reorientation).
    """

    method: str
    device: str
    weights: wp.array
    face_weights: wp.array | None
    cage_F: wp.array
    face_rest: wp.array | None
    outside: np.ndarray
    on_cage: int
    cage_V: np.ndarray | None = field(default=None, repr=False)
    faces: np.ndarray | None = field(default=None, repr=False)
    _face_vectors: wp.array | None = field(default=None, repr=False, compare=False)  # Green's, per deformation

    @property
    def num_points(self) -> int:
        return self.weights.shape[0]

    @property
    def num_cage_vertices(self) -> int:
        return self.weights.shape[1]

    @property
    def num_cage_faces(self) -> int:
        return self.cage_F.shape[0]

    @property
    def precision(self) -> str:
        """``"float32"`` or ``"float64"``: the weights' type."""
        return "float32" if self.weights.dtype == wp.float32 else "float64"

    @property
    def nbytes(self) -> int:
        """Device memory held by the binding, in bytes."""
        arrays = (self.weights, self.face_weights, self.cage_F, self.face_rest)
        return sum(a.capacity for a in arrays if a is not None)

    def save(self, path) -> None:
        """Write the binding to ``path`` (``.npz``), atomically: weights, method, rest cage."""
        save_binding(self, path)

    @staticmethod
    def load(path, cage_V=None, cage_F=None, device: str | None = None) -> Binding:
        """Read a binding written by :meth:`save` onto ``device`` (default CUDA when present, else
        the CPU); with ``cage_V, cage_F``, check that it was bound to that cage
        (:class:`InputError` in one line if not)."""
        stored = read_binding(path, cage_V, cage_F)
        rest_V, rest_F = check_cage(stored.cage_V, stored.cage_F)
        device = resolve_device(device)
        with use_device(device):
            weights = wp.array(stored.weights, device=device)
            face_weights = None if stored.face_weights is None else wp.array(stored.face_weights, device=device)
            face_rest = (wp.array(green_rest_frames(rest_V, rest_F), dtype=wp.vec4d, device=device)
                         if stored.method == "green" else None)
            return Binding(stored.method, device, weights, face_weights, vec3i_array(rest_F, device), face_rest,
                           stored.outside, stored.on_cage, rest_V, stored.cage_F)


def bind(model_V, cage_V, cage_F, method: str = "mvc", *, device: str | None = None,
         chunk_size: int | None = None, outside: str = "raise", precision: str = "float32",
         progress=None) -> Binding:
    """Compute the coordinates of the model's points with respect to a closed cage.

    Parameters
    ----------
    model_V : (n, 3) array or wp.array of wp.vec3 / wp.vec3d
        The points to bind (the model's vertices).
    cage_V : (c, 3) array
        The cage's vertices at rest.
    cage_F : (m, 3) int array
        The cage's triangles; the cage must be closed and consistently oriented.
    method : {"mvc", "green"}
        Mean value or Green coordinates.
    device : str, optional
        Warp device; default CUDA when present, else the CPU.
    chunk_size : int, optional
        Model points per launch (default 16384 on the CPU, 262144 on CUDA): bounds the
        temporaries and sets the steps of progress. The result does not depend on it.
    outside : {"raise", "allow"}
        What to do with model points outside the cage (generalized winding number below 1/2):
        raise :class:`InputError` saying how many, or bind them anyway (listed in
        :attr:`Binding.outside`): mean value coordinates extend outside with linear precision,
        Green coordinates by their exterior extension (similarities reproduced).
    precision : {"float32", "float64"}
        The weights' type and the math behind them (:mod:`warpcage.weights`): float32 halves the
        memory and, for mean value coordinates, binds several times faster; the deformation
        differs by about 1e-7 of the cage's size.
    progress : callable(str), optional
        Called with a line per chunk once binding has taken a couple of seconds.

    Returns
    -------
    Binding
    """
    if method not in METHODS:
        raise InputError(f"unknown method '{method}': use one of {', '.join(METHODS)}")
    if outside not in ("raise", "allow"):
        raise InputError(f"outside must be 'raise' or 'allow', got '{outside}'")
    if precision not in PRECISIONS:
        raise InputError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    if chunk_size is not None and (not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1):
        raise InputError(f"chunk_size must be a positive whole number, got {chunk_size!r}")
    if progress is not None and not callable(progress):
        raise InputError(f"progress must be a function taking one str, or None; got {type(progress).__name__}")
    points = _model_points(model_V)
    given_F = check_arrays(as_numpy_V(cage_V), as_numpy_F(cage_F))[1]
    cage_V, cage_F = check_cage(cage_V, cage_F)
    device = resolve_device(device)
    with use_device(device):
        weights, face_weights, status = coordinates(points, cage_V, cage_F, method, precision, chunk_size, device,
                                                    progress)
        tris = vec3i_array(cage_F, device)
        face_rest = (wp.array(green_rest_frames(cage_V, cage_F), dtype=wp.vec4d, device=device)
                     if method == "green" else None)
    outside_points = np.flatnonzero(status == int(kc.OUTSIDE))
    if len(outside_points) and outside == "raise":
        raise InputError(f"{len(outside_points)} of {len(points)} model points lie outside the cage (generalized "
                         f"winding number below 1/2); {OUTSIDE_HINT}")
    return Binding(method, device, weights, face_weights, tris, face_rest, outside_points,
                   int(np.count_nonzero(status == int(kc.ON_CAGE))), cage_V, given_F)


def deform(binding: Binding, new_cage_V, out: wp.array | None = None, dtype=None):
    """Move the bound model with the cage's new vertex positions, in one kernel launch (on the
    CPU split over the cores).

    Parameters
    ----------
    binding : Binding
        From :func:`bind`.
    new_cage_V : (c, 3) array, or wp.array of wp.vec3 / wp.vec3d on the binding's device
        The cage's vertices, in the order they were bound.
    out : wp.array of wp.vec3 / wp.vec3d, shape (n,), optional
        Where to write the positions (needed inside a CUDA graph capture, where nothing may be
        allocated); with a numpy cage it is filled and its numpy copy returned.
    dtype : wp.vec3, wp.vec3d, np.float32 or np.float64, optional
        Precision of the output; default that of ``out``, else float64 for a numpy cage and the
        cage's own for a ``wp.array``.

    Returns
    -------
    (n, 3) numpy array for a numpy cage, else a wp.array of ``dtype`` on the binding's device.
    A ``wp.array`` cage is never copied to the host: the call only enqueues the launch.
    """
    on_host = not isinstance(new_cage_V, wp.array)
    with use_device(binding.device):
        cage = upload_cage(binding, new_cage_V) if on_host else _device_cage(binding, new_cage_V)
        out = _output(binding, out, dtype, wp.vec3d if on_host else cage.dtype)
        if binding.method == "green":
            if binding._face_vectors is None:  # allocated once, before any CUDA graph capture
                binding._face_vectors = wp.empty(binding.num_cage_faces, dtype=wp.vec3d, device=binding.device)
            wp.launch(kc.green_face_vectors, dim=binding.num_cage_faces,
                      inputs=[cage, binding.cage_F, binding.face_rest], outputs=[binding._face_vectors],
                      device=binding.device)
            launch_rows(kc.deform_green_faces, binding.num_points,
                        [binding.weights, binding.face_weights, cage, binding._face_vectors], [out],
                        rows=("phi", "psi", "out"), device=binding.device)
        else:
            launch_rows(kc.deform_mvc, binding.num_points, [binding.weights, cage], [out], rows=("weights", "out"),
                        device=binding.device)
    return out.numpy() if on_host else out


def check_cage(V, F) -> tuple[np.ndarray, np.ndarray]:
    """Validate a cage for binding and return it as float64 ``(c, 3)`` and int64 ``(m, 3)``,
    faces oriented outward.

    Raises
    ------
    InputError
        Bad arrays, open or non-manifold or inconsistently oriented cage, zero-area faces.
    """
    V, F = check_arrays(as_numpy_V(V), as_numpy_F(F))
    edges, counts = edge_counts(F)
    _, directed = edge_counts(F, directed=True)
    if np.any(counts != 2) or np.any(directed != 1):
        raise InputError(f"the cage must be closed and consistently oriented: {int(np.sum(counts != 2))} "
                         f"open or non-manifold edges, {int(np.sum(directed != 1))} repeated directed edges")
    area = face_areas(V, F)
    degenerate = area <= 1e-14 * bbox_diagonal(V) ** 2
    if degenerate.any():
        raise InputError(f"the cage has {int(degenerate.sum())} zero-area faces")
    return V, (F[:, ::-1].copy() if signed_volume(V, F) < 0 else F)


def green_rest_frames(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Per face ``(|u|², |v|², u·v, sqrt(8) area)`` ``(m, 4)``, with ``u, v`` its edges from corner
    0: what Green's stretch factor ``s_j`` needs of the rest cage."""
    u = V[F[:, 1]] - V[F[:, 0]]
    v = V[F[:, 2]] - V[F[:, 0]]
    area = face_areas(V, F)
    return np.column_stack([(u * u).sum(1), (v * v).sum(1), (u * v).sum(1), np.sqrt(8.0) * area])


def _cage_mismatch(cage_V, cage_F, new_V, new_F) -> str:
    """How a deformed cage ``(new_V, new_F)`` differs from the cage ``(cage_V, cage_F)``, in words."""
    if len(new_V) != len(cage_V):
        return f"the deformed cage has {len(new_V)} vertices, the cage {len(cage_V)}"
    if new_F.shape != cage_F.shape:
        return f"the deformed cage has {len(new_F)} faces, the cage {len(cage_F)}"
    first = int(np.flatnonzero(np.any(new_F != cage_F, axis=1))[0])
    return (f"face {first} of the deformed cage is {new_F[first].tolist()}, of the cage {cage_F[first].tolist()} "
            f"(both have {len(cage_V)} vertices and {len(cage_F)} faces)")


def deform_files(model_path, cage_path, deformed_cage_path, output_path, method: str | None = "mvc",
                 device: str | None = None, outside: str = "raise", *, binding_path=None,
                 precision: str = "float32", progress=None) -> str:
    """Read a model, its cage and the cage moved, write the model moved by the cage (atomically).

    With ``binding_path`` (``.npz``), the binding is read from there when the file exists (it must
    belong to the cage and the model), else bound and saved there. ``method`` None: ``"mvc"``, or
    the binding file's. The deformed cage is checked (:func:`check_deformed_cage`) and its
    problems named in the summary.

    Returns a one-line summary. Raises :class:`InputError` for bad files, a deformed cage whose
    vertex count or faces differ from the cage's, model points outside the cage, or a binding
    file of another cage, model or method.
    """
    check_output_path(output_path, model_path)
    V, F = load_mesh(model_path)
    cage_V, cage_F = load_mesh(cage_path)
    new_V, new_F = load_mesh(deformed_cage_path)
    if len(new_V) != len(cage_V) or new_F.shape != cage_F.shape or np.any(new_F != cage_F):
        raise InputError(f"{_cage_mismatch(cage_V, cage_F, new_V, new_F)}: the deformed cage must have the vertices "
                         "and faces of the cage, in the same order")
    loaded = binding_path is not None and os.path.exists(binding_path)
    if loaded:
        binding = Binding.load(binding_path, cage_V, cage_F, device=device)
        name = os.path.basename(os.fspath(binding_path))
        if binding.num_points != len(V):
            raise InputError(f"{name} binds {binding.num_points} points, the model has {len(V)} vertices")
        if method is not None and method != binding.method:
            raise InputError(f"{name} holds {binding.method} coordinates, not {method}")
    else:
        binding = bind(V, cage_V, cage_F, method=method or "mvc", device=device, outside=outside, precision=precision,
                       progress=progress)
        if binding_path is not None:
            binding.save(binding_path)
    save_mesh(output_path, deform(binding, new_V), F)
    check = check_deformed_cage(binding, new_V)
    how = f"loaded from {os.path.basename(os.fspath(binding_path))}" if loaded else "on " + binding.device
    return (f"moved {len(V)} vertices of {os.path.basename(os.fspath(model_path))} by {binding.method} coordinates "
            f"({binding.nbytes / 2**20:.1f} MiB of {binding.precision} weights {how})"
            + (f"; the deformed cage has {check.problems}" if not check.ok else ""))


def _model_points(model_V) -> np.ndarray:
    points = as_numpy_V(model_V)
    if len(points) == 0:
        raise InputError("the model has no points to bind")
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        raise InputError(f"{int(bad.sum())} model points have non-finite (NaN or infinite) coordinates")
    return points


def upload_cage(binding: Binding, V, what: str = "the deformed cage") -> wp.array:
    """A numpy pose of the binding's cage, checked (shape, finite; ``what`` names it in the
    errors), on the binding's device."""
    V = np.asarray(V, dtype=np.float64)
    if V.shape != (binding.num_cage_vertices, 3):
        raise InputError(f"{what} must be ({binding.num_cage_vertices}, 3), got shape {V.shape}")
    if not np.isfinite(V).all():
        raise InputError(f"{what} has non-finite (NaN or infinite) coordinates")
    return vec3d_array(V, binding.device)


def _device_cage(binding: Binding, cage: wp.array) -> wp.array:
    if cage.dtype not in (wp.vec3, wp.vec3d) or cage.ndim != 1 or cage.shape[0] != binding.num_cage_vertices:
        raise InputError(f"the deformed cage must be a wp.array of {binding.num_cage_vertices} wp.vec3 or wp.vec3d")
    if str(cage.device) != binding.device:
        raise InputError(f"the deformed cage is on {cage.device}, the binding on {binding.device}")
    return cage


def _output(binding: Binding, out: wp.array | None, dtype, default) -> wp.array:
    vector = _vector_type(dtype) if dtype is not None else None
    if out is None:
        return wp.empty(binding.num_points, dtype=vector or default, device=binding.device)
    if out.dtype not in (wp.vec3, wp.vec3d) or out.ndim != 1 or out.shape[0] != binding.num_points:
        raise InputError(f"out must be a wp.array of {binding.num_points} wp.vec3 or wp.vec3d")
    if vector is not None and out.dtype != vector:
        raise InputError("out's dtype differs from the dtype asked for")
    if str(out.device) != binding.device:
        raise InputError(f"out is on {out.device}, the binding on {binding.device}")
    return out


def _vector_type(dtype):
    if dtype in (wp.vec3, wp.vec3d):
        return dtype
    try:
        kind = np.dtype(dtype)
    except TypeError:
        kind = None
    if kind == np.float32:
        return wp.vec3
    if kind == np.float64:
        return wp.vec3d
    raise InputError(f"dtype must be wp.vec3, wp.vec3d, np.float32 or np.float64, got {dtype!r}")
