"""USD in and out: every ``UsdGeom.Mesh`` of a stage read as one triangle mesh, a mesh written as a
``UsdGeom.Mesh``, and a mesh animated by time samples of its points.

>>> V, F, units = read_usd("scene.usda")             # world space, polygons as triangle fans
>>> data = usd_bytes(V, F, units)                      # the bytes of a .usda, .usdc or .usd file

USD comes from the optional ``usd-core`` package (``pip install usd-core``, or the ``usd`` extra);
without it every function here raises :class:`UsdProblem` saying so. :func:`warpcage.mesh.load_mesh` and
:func:`warpcage.mesh.save_mesh` call these functions for ``.usd``, ``.usda`` and ``.usdc`` files and
turn :class:`UsdProblem` into ``InputError``; nothing here writes the target file (the bytes go
through ``mesh.atomic_write``), and nothing imports another ``warpcage`` module. Points are written
as USD's ``point3f`` (float32), the schema's type: a cage's float64 vertices are rounded there.
"""

from __future__ import annotations

import os
import re
import tempfile
from dataclasses import dataclass

import numpy as np

READ_FORMATS = (".usd", ".usda", ".usdc")
WRITE_FORMATS = (".usd", ".usda", ".usdc")
INSTALL_HINT = "USD files need usd-core: pip install usd-core (or '.[usd]' in warpcage's folder)"
MESH_PATH = "/cage"  # the prim written by usd_bytes


class UsdProblem(ValueError):
    """What is wrong with a USD file or with reading USD at all, one line, without the file's name."""


@dataclass(frozen=True)
class StageUnits:
    """A stage's up axis and scale, where the file says them (None: not authored).

    Attributes
    ----------
    up_axis : {"Y", "Z"} or None
    meters_per_unit : float or None
    """

    up_axis: str | None = None
    meters_per_unit: float | None = None


def _pxr():
    """``(Usd, UsdGeom, Vt, Gf, Sdf)``, or :class:`UsdProblem` with the install hint."""
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, Vt
    except ImportError:
        raise UsdProblem(INSTALL_HINT) from None
    return Usd, UsdGeom, Vt, Gf, Sdf


def available() -> bool:
    """Whether USD can be read and written here (usd-core is importable)."""
    try:
        _pxr()
    except UsdProblem:
        return False
    return True


def require() -> None:
    """Raise :class:`UsdProblem` with the install hint when usd-core is missing."""
    _pxr()


def _open(path: str):
    Usd = _pxr()[0]
    try:
        stage = Usd.Stage.Open(os.fspath(path))
    except Exception as exc:  # pxr raises Tf.ErrorException with a multi-line message
        raise UsdProblem(f"not a readable USD file (USD: {_reason(exc)})") from None
    if stage is None:
        raise UsdProblem("not a readable USD file")
    return stage


def _reason(exc: Exception) -> str:
    """USD's message of ``exc`` without its source location and file name: "Failed to open layer"."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    if not lines:
        return type(exc).__name__
    quoted = re.search(r"'([^']*)'\s*$", lines[-1])
    text = quoted.group(1) if quoted else lines[-1]
    return re.sub(r"\s*@[^@]*@", "", text).strip() or type(exc).__name__


def stage_units(path: str | os.PathLike) -> StageUnits:
    """The up axis and meters per unit that the USD file at ``path`` authors (None where it does not)."""
    _, UsdGeom, *_ = _pxr()
    stage = _open(os.fspath(path))
    up = str(UsdGeom.GetStageUpAxis(stage)) if stage.HasAuthoredMetadata("upAxis") else None
    meters = float(UsdGeom.GetStageMetersPerUnit(stage)) if UsdGeom.StageHasAuthoredMetersPerUnit(stage) else None
    return StageUnits(up, meters)


def _meshes(stage):
    Usd, UsdGeom, *_ = _pxr()
    return [UsdGeom.Mesh(prim) for prim in stage.Traverse(Usd.TraverseInstanceProxies())
            if prim.IsA(UsdGeom.Mesh)]


def read_usd(path: str | os.PathLike, time=None) -> tuple[np.ndarray, np.ndarray, StageUnits]:
    """Every ``UsdGeom.Mesh`` of the stage at ``path``, in world space, as one triangle mesh.

    Parameters
    ----------
    path : str or PathLike
    time : float, optional
        The time code to read points and transforms at; default the earliest time sample (the
        default value where nothing is sampled).

    Returns
    -------
    V : (n, 3) float64 array
        Every mesh's points moved by its local-to-world transform.
    F : (m, 3) int64 array
        Polygons as fans from their first corner; left-handed meshes and mirroring transforms
        reversed, so that faces keep their outward side.
    units : StageUnits

    Raises
    ------
    UsdProblem
        usd-core missing, an unreadable file, no mesh with faces in it, face counts and indices that
        do not match, indices out of range, non-finite points.
    """
    stage = _open(os.fspath(path))
    meshes = _meshes(stage)
    if not meshes:
        raise UsdProblem("the USD stage holds no UsdGeom.Mesh")
    Usd = _pxr()[0]
    at = Usd.TimeCode.EarliestTime() if time is None else Usd.TimeCode(float(time))
    parts = [_mesh_triangles(mesh, at) for mesh in meshes]
    parts = [part for part in parts if len(part[1])]
    if not parts:
        raise UsdProblem(f"none of the stage's {len(meshes)} UsdGeom.Mesh prims has a face")
    offsets = np.cumsum([0] + [len(V) for V, _ in parts[:-1]])
    V = np.concatenate([V for V, _ in parts])
    F = np.concatenate([F + offset for (_, F), offset in zip(parts, offsets)])
    return V, F, stage_units(path)


def _mesh_triangles(mesh, at) -> tuple[np.ndarray, np.ndarray]:
    """One mesh's world-space points ``(n, 3)`` and fan triangles ``(m, 3)`` at time code ``at``."""
    name = str(mesh.GetPath())
    points = np.asarray(mesh.GetPointsAttr().Get(at) or [], dtype=np.float64).reshape(-1, 3)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(at) or [], dtype=np.int64)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(at) or [], dtype=np.int64)
    if counts.sum() != len(indices) or (counts < 0).any():
        raise UsdProblem(f"{name}: faceVertexCounts sum to {int(counts.sum())}, but there are "
                         f"{len(indices)} faceVertexIndices")
    if len(indices) and (indices.min() < 0 or indices.max() >= len(points)):
        raise UsdProblem(f"{name}: face indices out of range: found {int(indices.min())}..{int(indices.max())} "
                         f"with {len(points)} points")
    if not np.isfinite(points).all():
        raise UsdProblem(f"{name}: {int((~np.isfinite(points).all(axis=1)).sum())} points have non-finite coordinates")
    matrix = np.array(mesh.ComputeLocalToWorldTransform(at), dtype=np.float64)  # row vectors: p' = p M
    world = points @ matrix[:3, :3] + matrix[3, :3]
    F = fan_triangles(counts, indices)
    left = mesh.GetOrientationAttr().Get(at) == "leftHanded"
    if left != (np.linalg.det(matrix[:3, :3]) < 0):
        F = F[:, ::-1]
    return world, np.ascontiguousarray(F)


def fan_triangles(counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Polygons given as corner counts ``(p,)`` and concatenated corners ``(sum counts,)`` as fan
    triangles ``(sum(counts - 2), 3)`` from each polygon's first corner; polygons of fewer than
    three corners give none."""
    counts = np.asarray(counts, dtype=np.int64)
    starts = np.cumsum(counts) - counts
    keep = counts >= 3
    counts, starts = counts[keep], starts[keep]
    fans = counts - 2
    polygon = np.repeat(np.arange(len(counts)), fans)
    k = np.arange(int(fans.sum())) - np.repeat(np.cumsum(fans) - fans, fans)  # 0..fans-1 within a polygon
    first = starts[polygon]
    return np.column_stack([indices[first], indices[first + k + 1], indices[first + k + 2]]).astype(np.int64)


def time_samples(path: str | os.PathLike) -> list[float]:
    """The time codes at which the stage's meshes' points or transforms are sampled, ascending
    (empty for a stage without animation)."""
    _, UsdGeom, *_ = _pxr()
    times = set()
    stage = _open(os.fspath(path))  # held: the prims are valid while their stage lives
    for mesh in _meshes(stage):
        times.update(mesh.GetPointsAttr().GetTimeSamples())
        prim = mesh.GetPrim()
        while prim and not prim.IsPseudoRoot():
            xformable = UsdGeom.Xformable(prim)
            if xformable:
                for op in xformable.GetOrderedXformOps():
                    times.update(op.GetAttr().GetTimeSamples())
            prim = prim.GetParent()
    return sorted(times)


def mesh_name(path: str | os.PathLike) -> str:
    """A prim name for a mesh made from the file at ``path`` (a model moved by its cage): for a USD
    file, the name of its one mesh prim, or where it has several, of its default prim (else its first
    mesh's); for another file, its stem, made a valid USD identifier (``my model.ply`` -> ``my_model``)."""
    path = os.fspath(path)
    _pxr()
    from pxr import Tf
    if os.path.splitext(path)[1].lower() in READ_FORMATS:
        stage = _open(path)
        meshes = _meshes(stage)
        default = stage.GetDefaultPrim()
        if len(meshes) != 1 and default and default.GetName():
            return default.GetName()
        if meshes:
            return meshes[0].GetPrim().GetName()
    return Tf.MakeValidIdentifier(os.path.splitext(os.path.basename(path))[0]) or "mesh"


def usd_bytes(V, F, units: StageUnits | None = None, ext: str = ".usda", *, frames=None, times=None,
              fps: float | None = None, name: str | None = None) -> bytes:
    """The bytes of a USD file holding ``(V, F)`` as one ``UsdGeom.Mesh`` at :data:`MESH_PATH`, or at
    ``/name`` (a valid USD identifier, such as :func:`mesh_name` gives).

    Parameters
    ----------
    V : (n, 3) array
        The points (the default value; the rest pose of an animation).
    F : (m, 3) int array
    units : StageUnits, optional
        Up axis and meters per unit to author; None or None fields: not authored.
    ext : {".usda", ".usdc", ".usd"}
        The file's format (``.usd`` is written as binary crate, as USD does).
    frames : sequence of (n, 3) arrays, optional
        Points sampled at ``times``: an animation.
    times : sequence of float, optional
        The time code of each frame; default 1, 2, ...
    fps : float, optional
        The stage's time codes per second (default USD's 24).

    Raises
    ------
    UsdProblem
        usd-core missing, an unknown extension, frames of the wrong shape.
    """
    Usd, UsdGeom, Vt, Gf, Sdf = _pxr()
    if ext not in WRITE_FORMATS:
        raise UsdProblem(f"unknown USD format '{ext}': use one of {', '.join(WRITE_FORMATS)}")
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int32)
    frames = [] if frames is None else [np.asarray(P, dtype=np.float64) for P in frames]
    if any(P.shape != V.shape for P in frames):
        raise UsdProblem(f"every frame must have the mesh's {len(V)} points")
    times = [float(t) for t in (times if times is not None else range(1, len(frames) + 1))]
    if len(times) != len(frames):
        raise UsdProblem(f"{len(frames)} frames but {len(times)} time codes")
    with tempfile.TemporaryDirectory(prefix="warpcage-usd-") as folder:
        target = os.path.join(folder, "mesh" + ext)
        stage = Usd.Stage.CreateNew(target)
        if units is not None and units.up_axis is not None:
            UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if units.up_axis.upper() == "Z" else UsdGeom.Tokens.y)
        if units is not None and units.meters_per_unit is not None:
            UsdGeom.SetStageMetersPerUnit(stage, float(units.meters_per_unit))
        mesh = UsdGeom.Mesh.Define(stage, MESH_PATH if name is None else f"/{name}")
        stage.SetDefaultPrim(mesh.GetPrim())
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(F), 3, dtype=np.int32)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(F.reshape(-1)))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)  # a cage is flat triangles, not a subdivision surface
        points, extent = mesh.CreatePointsAttr(), mesh.CreateExtentAttr()
        points.Set(_vec3f(Vt, V))
        extent.Set(_extent(Vt, V))
        for t, P in zip(times, frames):
            points.Set(_vec3f(Vt, P), Usd.TimeCode(t))
            extent.Set(_extent(Vt, P), Usd.TimeCode(t))
        if frames:
            stage.SetStartTimeCode(times[0])
            stage.SetEndTimeCode(times[-1])
        if fps is not None:
            stage.SetTimeCodesPerSecond(float(fps))
            stage.SetFramesPerSecond(float(fps))
        stage.GetRootLayer().Save()
        with open(target, "rb") as handle:
            return handle.read()


def _vec3f(Vt, V: np.ndarray):
    # USD's point3f is float32: the cage's float64 vertices are rounded once, here.
    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(V, dtype=np.float32))


def _extent(Vt, V: np.ndarray):
    return Vt.Vec3fArray.FromNumpy(np.stack([V.min(axis=0), V.max(axis=0)]).astype(np.float32))
