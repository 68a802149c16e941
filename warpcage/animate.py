"""A model moved through a sequence of cage poses, written as a time-sampled USD animation.

>>> summary = animate_files("model.ply", "cage.ply", ["pose1.ply", "pose2.ply"], "anim.usda")

The model is bound once (:func:`warpcage.deform.bind`) and moved for every pose
(:func:`warpcage.deform.deform`); the poses are cage files with the cage's vertices and faces, one
frame each, or one USD file whose cage points (or transforms) are sampled in time, one frame per time
sample at its own time code. The output is one ``UsdGeom.Mesh`` whose points are sampled at the
frames (``warpcage.usd.usd_bytes``), written atomically; nothing is written on any error.
"""

from __future__ import annotations

import os

import numpy as np

from .deform import bind, deform
from .mesh import USD_FORMATS, InputError, atomic_write, check_output_path, load_mesh


def _usd(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` of :mod:`warpcage.usd`, its problems as :class:`InputError`."""
    from .usd import UsdProblem

    try:
        return fn(*args, **kwargs)
    except UsdProblem as problem:
        raise InputError(str(problem)) from None


def cage_poses(paths) -> tuple[list[np.ndarray], list[np.ndarray], list[float] | None]:
    """The cage poses of ``paths``: their vertices, faces and, for one time-sampled USD file, its time codes.

    Returns
    -------
    poses : list of (c, 3) float64 arrays
    faces : list of (m, 3) int64 arrays, one per pose
    times : list of float, or None (frames numbered 1, 2, ...)
    """
    from . import usd

    paths = [os.fspath(p) for p in paths]
    if len(paths) == 1 and os.path.splitext(paths[0])[1].lower() in USD_FORMATS:
        load_mesh(paths[0])  # the file's problems, worded as for any input
        samples = _usd(usd.time_samples, paths[0])
        if len(samples) > 1:
            read = [_usd(usd.read_usd, paths[0], time=t) for t in samples]
            return [V for V, _, _ in read], [F for _, F, _ in read], samples
    meshes = [load_mesh(p) for p in paths]
    return [V for V, _ in meshes], [F for _, F in meshes], None


def animate_files(model_path, cage_path, pose_paths, output_path, method: str = "mvc", device: str | None = None,
                  outside: str = "raise", fps: float | None = None) -> str:
    """Bind the model at ``model_path`` to the cage at ``cage_path``, move it by every pose of
    ``pose_paths`` and write the frames as a USD animation at ``output_path``.

    Parameters
    ----------
    model_path, cage_path : str or PathLike
        Mesh files (any format :func:`warpcage.mesh.load_mesh` reads).
    pose_paths : sequence of str or PathLike
        The cage moved, one file per frame, or one USD file with time samples.
    output_path : str or PathLike
        ``.usda``, ``.usdc`` or ``.usd``.
    method, device, outside
        As :func:`warpcage.deform.bind`.
    fps : float, optional
        Frames (time codes) per second of the stage; default USD's 24.

    Returns
    -------
    str
        A one-line summary.

    Raises
    ------
    InputError
        An output that is not USD, usd-core missing, bad files, a pose whose vertices or faces differ
        from the cage's, model points outside the cage.
    """
    from . import usd

    output_path = os.fspath(output_path)
    ext = os.path.splitext(output_path)[1].lower()
    if ext not in USD_FORMATS:
        raise InputError(f"an animation is written as USD: name the output *.usda, *.usdc or *.usd, not {output_path}")
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number, got {fps}")
    check_output_path(output_path, model_path)
    V, F = load_mesh(model_path)
    cage_V, cage_F = load_mesh(cage_path)
    poses, faces, times = cage_poses(pose_paths)
    for k, (P, PF) in enumerate(zip(poses, faces)):
        if P.shape != cage_V.shape or PF.shape != cage_F.shape or np.any(PF != cage_F):
            raise InputError(f"pose {k + 1} has {len(P)} vertices and {len(PF)} faces, the cage {len(cage_V)} and "
                             f"{len(cage_F)}: every pose must have the cage's vertices and faces, in the same order")
    binding = bind(V, cage_V, cage_F, method=method, device=device, outside=outside)
    frames = [deform(binding, P) for P in poses]
    is_usd_model = os.path.splitext(os.fspath(model_path))[1].lower() in USD_FORMATS
    units = _usd(usd.stage_units, model_path) if is_usd_model else None
    name = _usd(usd.mesh_name, model_path)  # the model's prim name, or its file's stem
    data = _usd(usd.usd_bytes, V, F, units, ext, frames=frames, times=times, fps=fps, name=name)
    atomic_write(output_path, lambda: data)
    poses = f"{len(frames)} cage pose{'' if len(frames) == 1 else 's'}"
    return (f"moved {len(V)} vertices of {os.path.basename(os.fspath(model_path))} through {poses} "
            f"by {method} coordinates ({binding.nbytes / 2**20:.1f} MiB of weights on {binding.device})")
