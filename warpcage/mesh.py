"""Reading, validation and clean-up of triangle meshes ``(V, F)``, and atomic writing.

Every problem with an input is raised as :class:`InputError` with a one-line message; the CLI turns
it into exit code 2. Nothing here touches Warp: this is the host-side entry and exit of the pipeline.
"""

from __future__ import annotations

import os
import tempfile
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from .geometry import bbox_diagonal, face_cross, signed_volume
from .topology import is_closed_oriented

WRITE_FORMATS = (".obj", ".ply", ".stl", ".off", ".usda", ".usdc", ".usd")
USD_FORMATS = (".usd", ".usda", ".usdc")  # read and written by warpcage.usd (usd-core, optional)
MAX_COORDINATE = 1e100  # larger coordinates overflow float64 in volumes (cubes) and covariances (squares)


class InputError(ValueError):
    """A bad input file, array or option. The message is one line, fit for a user."""


@dataclass
class CleanupRecord:
    """What :func:`clean_mesh` changed, for the report."""

    input_vertices: int = 0
    input_faces: int = 0
    merged_vertices: int = 0
    unreferenced_vertices: int = 0
    degenerate_faces: int = 0
    duplicate_faces: int = 0
    reoriented: bool = False
    closed: bool = False  # every edge in two faces, consistently oriented
    flat: bool = False  # all vertices on one plane
    volume: float = 0.0  # enclosed volume of a closed result (0 when open); not part of the report
    area: float = 0.0  # surface area of the result; not part of the report
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {
            "input_vertices": self.input_vertices,
            "input_faces": self.input_faces,
            "merged_vertices": self.merged_vertices,
            "unreferenced_vertices_removed": self.unreferenced_vertices,
            "degenerate_faces_removed": self.degenerate_faces,
            "duplicate_faces_removed": self.duplicate_faces,
            "reoriented": self.reoriented,
            "closed": self.closed,
            "flat": self.flat,
            **self.extra,
        }


def load_mesh(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh from any format trimesh reads; polygons are triangulated.

    Parameters
    ----------
    path : str or PathLike
        Mesh file (OBJ, PLY, STL, OFF, GLB, ...). Scenes are flattened into one mesh.

    Returns
    -------
    V : (n, 3) float64 array
    F : (m, 3) int64 array

    Raises
    ------
    InputError
        Missing, unreadable or empty file, or a file without triangles; a header that claims more
        elements than the file holds, a truncated binary file, binary data in a text format, an
        OBJ face index 0, face indices out of range, NaN or infinite coordinates. Sizes are
        checked against the file's length before anything is allocated (:mod:`warpcage.readers`).

    Polygons of any number of corners are triangulated as fans from their first corner (trimesh's
    reading); the cost is linear in the file's size, so no limit is set. The fan of a non-convex
    polygon covers the polygon and more, so a cage of it encloses the polygon.
    """
    import trimesh

    from .readers import FileProblem, check_mesh_file

    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(f"input file not found: {path}")
    if os.path.isdir(path):
        raise InputError(f"input is a directory, not a mesh file: {path}")
    if not os.path.isfile(path):  # reading a pipe or /dev/zero would block or never end
        raise InputError(f"input is not a regular file (a device, pipe or socket?): {path}")
    if not os.access(path, os.R_OK):
        raise InputError(f"input file is not readable: {path}")
    if os.path.getsize(path) == 0:
        raise InputError(f"input file is empty: {path}")
    if os.path.splitext(path)[1].lower() in USD_FORMATS:
        return _load_usd(path)
    try:
        check_mesh_file(path)
    except FileProblem as problem:
        raise InputError(f"could not read a mesh from {path}: {problem}") from None
    except OSError as exc:
        raise InputError(f"could not read {path}: {exc.strerror or exc}") from None
    try:
        # process=False: the clean-up below is ours, so that it is counted in the report.
        loaded = trimesh.load(path, process=False, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable data
        raise InputError(f"could not read a mesh from {path}: {_reader_reason(exc)}") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError(f"{path} holds no triangle mesh (points or lines only?)")
    V = np.asarray(loaded.vertices, dtype=np.float64)
    F = np.asarray(loaded.faces, dtype=np.int64)
    if F.size == 0:
        found = f"{len(V)} vertices and no faces" if len(V) else "no vertices and no faces"
        raise InputError(f"{path} holds no triangle mesh: {found} were read from it")
    F = F.reshape(-1, 3)
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        first = int(np.argmax(bad))
        raise InputError(f"could not read a mesh from {path}: {int(bad.sum())} of {len(V)} vertices have non-finite "
                         f"(NaN or infinite) coordinates (the first, vertex {first}: {V[first].tolist()})")
    if F.min() < 0 or F.max() >= len(V):
        raise InputError(f"could not read a mesh from {path}: face indices out of range: found "
                         f"{int(F.min())}..{int(F.max())} with {len(V)} vertices")
    return V, F


def _load_usd(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Every ``UsdGeom.Mesh`` of a USD file in world space (:func:`warpcage.usd.read_usd`)."""
    from .usd import UsdProblem, read_usd

    try:
        V, F, _ = read_usd(path)
    except UsdProblem as problem:
        raise InputError(f"could not read a mesh from {path}: {problem}") from None
    return V, F


def _reader_reason(exc: Exception) -> str:
    """One line for an exception of trimesh's readers; numpy's out-of-bounds index said as such."""
    import re

    text = str(exc).strip()
    if not text:
        return type(exc).__name__
    bounds = re.fullmatch(r"index (-?\d+) is out of bounds for axis 0 with size (\d+)", text.splitlines()[0])
    if isinstance(exc, IndexError) and bounds:
        index, count = bounds.groups()
        if abs(int(index)) >= 2**62:  # numpy clipped a number too large for 64 bits
            return f"face indices out of range: a face index is beyond 64 bits, with {count} vertices"
        counted = "counted back from the last" if index.startswith("-") else "counted from 0"
        return f"face indices out of range: a face refers to vertex index {index} ({counted}) of {count} vertices"
    return text.splitlines()[0]


def mesh_arrays(V, F=None) -> tuple:
    """The model's ``(V, F)``, given as two arrays or as one ``trimesh.Trimesh`` in ``V``.

    Parameters
    ----------
    V : (n, 3) array, ``wp.array``, or trimesh.Trimesh
    F : (m, 3) array or ``wp.array``; None when ``V`` is a mesh

    Returns
    -------
    V, F
        As given, or the mesh's ``vertices`` (n, 3) float64 and ``faces`` (m, 3).

    Raises
    ------
    InputError
        ``F`` missing beside arrays, or given beside a mesh; a file path instead of a mesh.
    """
    if isinstance(V, (str, os.PathLike)):
        raise InputError(f"V is a path: read the file first, with warpcage.load_mesh('{os.fspath(V)}')")
    is_mesh = hasattr(V, "vertices") and hasattr(V, "faces")  # trimesh.Trimesh, or alike
    if is_mesh and F is None:
        return np.asarray(V.vertices, dtype=np.float64), np.asarray(V.faces)
    if is_mesh or hasattr(F, "vertices"):
        raise InputError("pass either a trimesh.Trimesh alone, or V (n, 3) and F (m, 3) arrays")
    if F is None:
        raise InputError(f"F is missing: pass V (n, 3) and F (m, 3) arrays, or a trimesh.Trimesh "
                         f"(got {type(V).__name__} alone)")
    return V, F


def numeric_array(A, name: str, dtype=None) -> np.ndarray:
    """``np.asarray(A, dtype)``, or :class:`InputError` when ``A`` is not an array of numbers.

    Parameters
    ----------
    A : array-like
    name : str
        What ``A`` is, for the message (``"V"``, ``"F"``).
    dtype : numpy dtype, optional
    """
    try:
        array = np.asarray(A, dtype=dtype)
    except (TypeError, ValueError):
        kind = type(A).__name__
        raise InputError(f"{name} must be an array of numbers (got a {kind} that numpy cannot read as one)") from None
    if array.dtype.kind not in "iuf":
        raise InputError(f"{name} must be an array of numbers; got dtype {array.dtype}")
    return array


def check_arrays(V, F) -> tuple[np.ndarray, np.ndarray]:
    """Validate user arrays and return them as float64 ``(n, 3)`` and int64 ``(m, 3)``.

    Raises
    ------
    InputError
        Not numbers, wrong shapes, no faces, non-finite coordinates, out-of-range or negative indices.
    """
    V = numeric_array(V, "V", np.float64)
    F = numeric_array(F, "F")
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise InputError(f"V must be an (n, 3) array of vertex positions, got shape {V.shape}")
    if F.size == 0:
        raise InputError("the mesh has no faces")
    if F.ndim != 2 or F.shape[1] != 3:
        raise InputError(f"F must be an (m, 3) array of triangle indices, got shape {F.shape}")
    if not np.issubdtype(F.dtype, np.integer):
        if not np.all(np.isfinite(F)) or np.any(F != np.round(F)):
            raise InputError("face indices must be integers")
    F = F.astype(np.int64)
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        raise InputError(f"{int(bad.sum())} vertices have non-finite (NaN or infinite) coordinates")
    if F.min() < 0 or F.max() >= len(V):
        raise InputError(
            f"face indices out of range: found {int(F.min())}..{int(F.max())} with {len(V)} vertices"
        )
    largest = float(np.abs(V).max())
    if largest > MAX_COORDINATE:
        raise InputError(f"coordinates up to {largest:.3g} in size: beyond {MAX_COORDINATE:g} the float64 "
                         "arithmetic of the checks overflows; scale the model down")
    return V, F


def clean_mesh(V, F) -> tuple[np.ndarray, np.ndarray, CleanupRecord]:
    """Merge duplicate vertices, drop degenerate and duplicate faces, orient closed inputs outward.

    Parameters
    ----------
    V : (n, 3) array
    F : (m, 3) int array

    Returns
    -------
    V : (n', 3) float64 array, only referenced vertices
    F : (m', 3) int64 array
    record : CleanupRecord

    Raises
    ------
    InputError
        For invalid arrays, or when nothing with a non-zero area is left.
    """
    V, F = check_arrays(V, F)
    record = CleanupRecord(input_vertices=len(V), input_faces=len(F))

    # Exact duplicates only: welding by a tolerance would change the geometry we must enclose.
    V, inverse = sorted_distinct_rows(V)
    record.merged_vertices = record.input_vertices - len(V)
    F = inverse[F]

    diag = bbox_diagonal(V)
    if diag == 0.0:
        raise InputError("all vertices coincide: the mesh has no extent")
    # Faces with a repeated vertex go first; the closedness test and the orientation below see
    # zero-area faces still in place, so that removing those cannot turn a closed input "open".
    topo_degenerate = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    F = F[~topo_degenerate]

    # Duplicate faces: same vertex set, whatever the orientation. Keep the first. The closedness
    # test runs beside it, on a second core (numpy's sorts release the GIL), and is redone only
    # where duplicates went.
    with _beside(is_closed, F, len(F) >= PARALLEL_FACES) as closed_as_given:
        first, _ = distinct_rows(np.sort(F, axis=1))
    record.duplicate_faces = len(F) - len(first)
    if len(first) < len(F):
        F = F[first]
    closed = bool(len(F)) and (closed_as_given() if record.duplicate_faces == 0 else is_closed(F))
    corner = V[F[:, 0]]
    normal = face_cross(V, F)  # twice the area, for volume and area both
    volume = float(np.einsum("ij,ij->", corner, normal)) / 6.0 if closed else 0.0  # a . (b - a) x (c - a) = a . b x c
    if volume < 0.0:
        F = F[:, ::-1].copy()
        record.reoriented, volume = True, -volume

    area2 = np.sqrt(np.einsum("ij,ij->i", normal, normal))
    zero_area = area2 <= 1e-14 * diag * diag
    record.degenerate_faces = int(topo_degenerate.sum() + zero_area.sum())
    if zero_area.any():
        F = F[~zero_area]
    if len(F) == 0:
        raise InputError("every face is degenerate (zero area)")

    V, F, record.unreferenced_vertices = _drop_unreferenced(V, F)
    record.closed = is_closed(F) if zero_area.any() else closed  # renumbering keeps closedness
    record.volume = volume if record.closed and not zero_area.any() else signed_volume(V, F) if record.closed else 0.0
    record.area = 0.5 * float(area2[~zero_area].sum())
    record.flat = is_planar(V)  # flat sheets get a thin shell from the envelope start
    return V, F, record


PARALLEL_FACES = 200_000  # from this many faces the clean-up runs its closedness test on a second thread


@contextmanager
def _beside(fn, arg, parallel: bool):
    """Run ``fn(arg)`` on another thread while the block runs (when ``parallel`` and there are two
    cores), else when its result is asked for; yields the function that gives the result."""
    from .launch import cpu_threads

    if not (parallel and cpu_threads() > 1):
        yield lambda: fn(arg)
        return
    with ThreadPoolExecutor(1) as pool:
        future = pool.submit(fn, arg)
        yield future.result


def closed_cage(V, F) -> tuple[np.ndarray, np.ndarray]:
    """Check a coarse mesh given as the initial cage: closed, consistently oriented; made outward.

    Unlike :func:`clean_mesh` it removes nothing but unreferenced vertices: dropping a sliver face
    would open the cage.

    Raises
    ------
    InputError
        Invalid arrays, or a mesh that is not closed and consistently oriented.
    """
    V, F = check_arrays(V, F)
    V, F, _ = _drop_unreferenced(V, F)
    if not is_closed(F):
        raise InputError("the initial cage must be closed, edge-manifold and consistently oriented")
    if signed_volume(V, F) < 0.0:
        F = F[:, ::-1].copy()
    return V, F


def _drop_unreferenced(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    used = np.zeros(len(V), dtype=bool)
    used[F.reshape(-1)] = True
    remap = np.cumsum(used) - 1
    return V[used], remap[F], int((~used).sum())


def is_planar(V: np.ndarray) -> bool:
    """All vertices on one plane (in any orientation), up to 1e-9 of the mesh's extent."""
    centered = V - V.mean(axis=0)
    eigenvalues = np.linalg.eigvalsh(centered.T @ centered)  # squared singular values, ascending
    return bool(np.sqrt(max(eigenvalues[0], 0.0)) <= 1e-9 * np.sqrt(max(eigenvalues[-1], 1e-300)))


def is_closed(F: np.ndarray) -> bool:
    """Every undirected edge has exactly two faces and every directed edge appears once."""
    return is_closed_oriented(F)


def sorted_distinct_rows(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(A, axis=0, return_inverse=True)`` for a float array ``A`` (n, k), about twice
    as fast: one ``lexsort`` of the columns instead of a sort of structured rows.

    Returns
    -------
    unique : (u, k) array, the distinct rows in lexicographic order
    inverse : (n,) int64 array, for each row the index of its equal in ``unique``
    """
    order = np.lexsort(A.T[::-1])  # the first column is the primary key
    rows = A[order]
    starts = np.empty(len(A), dtype=bool)
    starts[:1] = True
    np.any(rows[1:] != rows[:-1], axis=1, out=starts[1:])
    inverse = np.empty(len(A), dtype=np.int64)
    inverse[order] = np.cumsum(starts) - 1
    return rows[starts], inverse


def _row_hash(A: np.ndarray) -> np.ndarray:
    """A 64-bit hash ``(n,)`` of each row's bits: one round of splitmix64 per column."""
    h = np.full(len(A), 0x9E3779B97F4A7C15, dtype=np.uint64)
    for column in A.view(np.uint64).reshape(len(A), -1).T:
        h ^= column
        h *= np.uint64(0xBF58476D1CE4E5B9)
        h ^= h >> np.uint64(31)
    return h


def distinct_rows(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct rows of ``A`` (n, k), 8-byte items, compared bit for bit.

    Returns
    -------
    first : (u,) int64 array
        Ascending index of each distinct row's first occurrence.
    inverse : (n,) int64 array
        For each row, the position in ``first`` of its equal.

    Rows are grouped by a 64-bit hash, one sort, and the grouping is then checked row by row;
    ``np.unique(axis=0)``, several times slower, is used only if two different rows share a hash.
    """
    A = np.ascontiguousarray(A)
    n = len(A)
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    h = _row_hash(A)
    order = np.argsort(h, kind="stable")  # stable: a group's first member is its smallest index
    h = h[order]
    starts = np.empty(n, dtype=bool)
    starts[0] = True
    np.not_equal(h[1:], h[:-1], out=starts[1:])
    group = np.cumsum(starts) - 1
    leaders = order[starts]
    if len(leaders) < n and not np.array_equal(A[order], A[leaders[group]]):
        _, leaders, group_of = np.unique(A, axis=0, return_index=True, return_inverse=True)
        order, group = np.arange(n), group_of.reshape(-1)
    by_index = np.argsort(leaders)
    renumber = np.empty(len(leaders), dtype=np.int64)
    renumber[by_index] = np.arange(len(leaders))
    inverse = np.empty(n, dtype=np.int64)
    inverse[order] = renumber[group]
    return leaders[by_index].astype(np.int64), inverse


def save_mesh(path: str | os.PathLike, V, F, *, units_from: str | os.PathLike | None = None) -> None:
    """Write ``(V, F)`` atomically, format chosen by the extension (.obj, .ply, .stl, .off, and
    .usda, .usdc, .usd as one ``UsdGeom.Mesh`` when usd-core is installed).

    ``units_from``: a USD file whose up axis and meters per unit a USD output copies (the model's,
    say); other files, or None, author neither.

    The mesh goes to a temporary file in the target folder, which is then renamed over ``path``:
    a failure never leaves a partial file, and never clobbers an existing one.

    Raises
    ------
    InputError
        Unknown extension, or the folder does not exist or is not writable.
    """
    import trimesh

    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in WRITE_FORMATS:
        raise InputError(f"unknown output format '{ext}': use one of {', '.join(WRITE_FORMATS)}")
    check_output_path(path)
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)

    def encode() -> bytes:
        if ext in USD_FORMATS:
            return _usd_bytes(V, F, ext, units_from)
        if ext == ".ply":
            return _ply_bytes(V, F)  # trimesh's PLY writer rounds vertices to float32
        # digits=17 keeps OBJ/OFF coordinates exact, so the written cage is the verified one.
        kwargs = {"digits": 17} if ext in (".obj", ".off") else {}
        return _as_bytes(trimesh.Trimesh(V, F, process=False).export(file_type=ext[1:], **kwargs))

    atomic_write(path, encode)


def _usd_bytes(V: np.ndarray, F: np.ndarray, ext: str, units_from) -> bytes:
    from .usd import UsdProblem, stage_units, usd_bytes

    try:
        is_usd = units_from is not None and os.path.splitext(os.fspath(units_from))[1].lower() in USD_FORMATS
        return usd_bytes(V, F, stage_units(units_from) if is_usd else None, ext)
    except UsdProblem as problem:
        raise InputError(str(problem)) from None


def atomic_write(path: str | os.PathLike, encode) -> None:
    """Write ``encode()``'s bytes to ``path`` through a temporary file in the same folder, renamed
    over ``path`` once complete; on any failure nothing is left and an existing file is unchanged.
    The file gets the usual permissions (0666 less the umask), not the temporary file's 0600."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".warpcage-", suffix=os.path.splitext(path)[1], dir=folder)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(encode())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def check_output_path(path: str | os.PathLike, input_path: str | os.PathLike | None = None) -> None:
    """Fail early, before any work, if the cage cannot be written at ``path``.

    Raises
    ------
    InputError
        Unknown extension, or any reason of :func:`check_writable`.
    """
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in WRITE_FORMATS:
        raise InputError(f"unknown output format '{ext or path}': use one of {', '.join(WRITE_FORMATS)}")
    if ext in USD_FORMATS:
        from .usd import UsdProblem, require

        try:
            require()
        except UsdProblem as problem:
            raise InputError(str(problem)) from None
    check_writable(path, [] if input_path is None else [input_path])


def check_writable(path: str | os.PathLike, inputs=(), what: str = "output") -> None:
    """Fail early if a file cannot be written at ``path`` by :func:`atomic_write`.

    A temporary file is made and removed in the target folder: that is the only test that also
    catches folders such as ``/proc`` or read-only mounts, where permissions say yes.

    Parameters
    ----------
    path : str or PathLike
    inputs : sequence of paths
        Files this run reads; ``path`` must not be one of them.
    what : str
        The file's role in messages (``"output"``, ``"report"``).

    Raises
    ------
    InputError
        A directory at ``path``, a missing or unwritable folder, or ``path`` equal to an input.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise InputError(f"{what} path is a directory: {path}")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise InputError(f"{what} folder does not exist: {folder}")
    for source in inputs:
        if os.path.exists(path) and os.path.exists(source) and os.path.samefile(path, os.fspath(source)):
            raise InputError(f"{what} path is the input file {source}: refusing to overwrite it")
    try:
        fd, probe = tempfile.mkstemp(prefix=".warpcage-", dir=folder)
    except OSError as exc:
        raise InputError(f"{what} folder is not writable: {folder} ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)


def _ply_bytes(V: np.ndarray, F: np.ndarray) -> bytes:
    """Binary little-endian PLY with float64 vertices, so that coordinates are written exactly."""
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by warpcage\n"
        f"element vertex {len(V)}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    faces = np.zeros(len(F), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    faces["n"] = 3
    faces["v"] = F
    return header + np.ascontiguousarray(V, dtype="<f8").tobytes() + faces.tobytes()


def _as_bytes(data) -> bytes:
    return data.encode("utf-8") if isinstance(data, str) else bytes(data)
