"""Tests of :mod:`warpcage.mesh`: reading, validation, clean-up and atomic writing of ``(V, F)``."""

from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh

from snapshots import folder_snapshot
from synthetic import box, icosphere, perturbed_sphere, tetrahedron
from warpcage.mesh import (
    InputError,
    check_arrays,
    check_output_path,
    check_writable,
    clean_mesh,
    distinct_rows,
    load_mesh,
    mesh_arrays,
    numeric_array,
    save_mesh,
    signed_volume,
    sorted_distinct_rows,
)

FLOAT32_EPS = float(np.finfo(np.float32).eps)


def face_keys(V: np.ndarray, F: np.ndarray) -> list[tuple]:
    """Faces as sorted, orientation-aware tuples of corner coordinates.

    Each face becomes the tuple of its three corner positions, cyclically rotated so that the
    lexicographically smallest corner comes first; the rotation keeps the orientation, so a flipped
    face gives a different key. Two meshes with the same keys have the same oriented triangles,
    whatever the order of their vertices and faces.

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array

    Returns
    -------
    list of tuple
        One key per face, sorted.
    """
    keys = []
    for face in np.asarray(F):
        corners = [tuple(float(x) for x in V[i]) for i in face]
        start = min(range(3), key=lambda k: corners[k])
        keys.append(tuple(corners[(start + k) % 3] for k in range(3)))
    return sorted(keys)


def triangle_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Areas ``(m,)`` of the triangles ``F`` (m, 3) of ``V`` (n, 3)."""
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)


# ---------------------------------------------------------------------------------------------
# load_mesh


@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "off"])
def test_load_mesh_reads_each_format(tmp_path, ext):
    # dyadic coordinates are exact in every format, float32 STL included
    V, F = box(lo=(-1.0, -2.0, -3.0), hi=(0.5, 0.25, 4.0))
    path = tmp_path / f"box.{ext}"
    trimesh.Trimesh(V, F, process=False).export(path)

    V2, F2 = load_mesh(path)

    assert V2.dtype == np.float64 and V2.ndim == 2 and V2.shape[1] == 3
    assert F2.dtype == np.int64 and F2.shape == (12, 3)
    # same oriented triangles in the same order; STL stores a triangle soup of 36 corners
    np.testing.assert_array_equal(V2[F2], V[F])
    if ext == "stl":
        assert len(V2) == 36
    else:
        assert len(V2) == 8
        np.testing.assert_array_equal(V2, V)
        np.testing.assert_array_equal(F2, F)


def test_load_mesh_accepts_str_paths(tmp_path):
    V, F = tetrahedron()
    path = tmp_path / "tet.off"
    trimesh.Trimesh(V, F, process=False).export(path)
    V2, F2 = load_mesh(str(path))
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)


def test_load_mesh_triangulates_polygons(tmp_path):
    path = tmp_path / "polygons.obj"
    path.write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 1.5 0\nv 0 0 1\n"
        "f 1 2 3 4\n"  # quad: 2 triangles, area 1
        "f 1 2 3 5 4\n"  # planar pentagon: 3 triangles, area 1.25
        "f 1 2 6\n"  # triangle, area 0.5
    )
    V, F = load_mesh(path)
    assert V.shape == (6, 3)
    assert F.shape == (2 + 3 + 1, 3)
    assert set(F[:2].reshape(-1)) <= {0, 1, 2, 3}
    assert set(F[2:5].reshape(-1)) <= {0, 1, 2, 3, 4}
    areas = triangle_areas(V, F)
    assert np.all(areas > 0)
    np.testing.assert_allclose([areas[:2].sum(), areas[2:5].sum(), areas[5]], [1.0, 1.25, 0.5], rtol=1e-12)


def test_load_mesh_resolves_negative_obj_indices(tmp_path):
    # OBJ allows indices relative to the end of the vertex list: -1 is the last vertex read
    path = tmp_path / "relative.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf -4 -2 -3\nf -4 -3 -1\nf -4 -1 -2\nf -3 -2 -1\n")
    V, F = load_mesh(path)
    V_ref, F_ref = tetrahedron()
    np.testing.assert_array_equal(V, V_ref)
    np.testing.assert_array_equal(F, F_ref)


def _write_bytes(path, data: bytes):
    """Write ``data`` at ``path`` and return ``path``."""
    path.write_bytes(data)
    return path


@pytest.mark.parametrize(
    "make, fragment",
    [
        pytest.param(lambda d: d / "missing.ply", "not found", id="missing"),
        pytest.param(lambda d: (d / "folder").mkdir() or d / "folder", "directory", id="directory"),
        pytest.param(lambda d: _write_bytes(d / "empty.obj", b""), "empty", id="empty"),
        pytest.param(lambda d: _write_bytes(d / "noise.ply", np.random.default_rng(0).bytes(4096)),
                     "could not read", id="random-bytes-ply"),
        pytest.param(lambda d: _write_bytes(d / "points.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n"), "no faces",
                     id="points-only"),
        pytest.param(lambda d: _write_bytes(d / "range.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"),
                     "could not read", id="obj-index-out-of-range"),
    ],
)
def test_load_mesh_rejects_bad_files(tmp_path, make, fragment):
    path = make(tmp_path)
    with pytest.raises(InputError, match=fragment) as info:
        load_mesh(path)
    assert "\n" not in str(info.value)


def test_load_mesh_reads_obj_with_latin1_comment(tmp_path):
    path = tmp_path / "latin1.obj"
    path.write_bytes(b"# caf\xe9 model\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    V, F = load_mesh(path)
    assert V.shape == (4, 3) and F.shape == (4, 3)


# ---------------------------------------------------------------------------------------------
# check_arrays


def test_check_arrays_returns_float64_and_int64():
    V, F = tetrahedron()
    V2, F2 = check_arrays(V.astype(np.float32), F.astype(np.int32))
    assert V2.dtype == np.float64 and F2.dtype == np.int64
    np.testing.assert_array_equal(F2, F)
    # integral float indices are accepted
    _, F3 = check_arrays(V, F.astype(np.float64))
    np.testing.assert_array_equal(F3, F)


def _tet_with(V=None, F=None):
    """The tetrahedron's ``(V, F)`` with ``V`` or ``F`` replaced by the given array."""
    V0, F0 = tetrahedron()
    return (V0 if V is None else V), (F0 if F is None else F)


def _nan_vertex():
    """Tetrahedron vertices with one NaN coordinate."""
    V, _ = tetrahedron()
    V[2, 1] = np.nan
    return V


def _inf_vertex():
    """Tetrahedron vertices with one infinite coordinate."""
    V, _ = tetrahedron()
    V[0, 0] = -np.inf
    return V


@pytest.mark.parametrize(
    "arrays, fragment",
    [
        pytest.param(_tet_with(V=_nan_vertex()), "non-finite", id="nan"),
        pytest.param(_tet_with(V=_inf_vertex()), "non-finite", id="inf"),
        pytest.param(_tet_with(F=np.array([[0, 2, 1], [0, 1, 4]])), "out of range", id="index-too-large"),
        pytest.param(_tet_with(F=np.array([[0, 2, 1], [0, 1, -1]])), "out of range", id="negative-index"),
        pytest.param(_tet_with(V=np.zeros((4, 2))), "V must be", id="V-2-columns"),
        pytest.param(_tet_with(V=np.zeros(12)), "V must be", id="V-flat"),
        pytest.param(_tet_with(V=np.zeros((0, 3))), "V must be", id="V-empty"),
        pytest.param(_tet_with(F=np.array([[0, 1, 2, 3]])), "F must be", id="F-4-columns"),
        pytest.param(_tet_with(F=np.array([0, 1, 2, 0, 1, 3])), "F must be", id="F-flat"),
        pytest.param(_tet_with(F=np.zeros((0, 3), dtype=int)), "no faces", id="no-faces"),
        pytest.param(_tet_with(F=np.array([[0.0, 1.0, 2.5]])), "integers", id="F-fractional"),
        pytest.param(_tet_with(F=np.array([[0.0, 1.0, np.nan]])), "integers", id="F-nan"),
        pytest.param(_tet_with(V=[[0, 0, 0], [1, 0], [0, 1, 0], [0, 0, 1]]), "array of numbers", id="V-ragged"),
        pytest.param(_tet_with(V=np.array([["a", "b", "c"]] * 4)), "array of numbers", id="V-strings"),
        pytest.param(_tet_with(V=trimesh.creation.box()), "array of numbers", id="V-a-mesh-beside-F"),
        pytest.param(_tet_with(F=np.ones((4, 3), dtype=bool)), "array of numbers", id="F-bools"),
        pytest.param(_tet_with(F=[[0, 2, 1], [0, 1]]), "array of numbers", id="F-ragged"),
    ],
)
def test_check_arrays_rejects(arrays, fragment):
    with pytest.raises(InputError, match=fragment) as info:
        check_arrays(*arrays)
    assert "\n" not in str(info.value)
    # clean_mesh validates through check_arrays too
    with pytest.raises(InputError, match=fragment):
        clean_mesh(*arrays)


def test_numeric_array_keeps_numbers_and_names_the_argument():
    np.testing.assert_array_equal(numeric_array([[1, 2, 3]], "V", np.float64), [[1.0, 2.0, 3.0]])
    assert numeric_array(np.arange(3, dtype=np.int32), "F").dtype == np.int32
    with pytest.raises(InputError, match="^W must be an array of numbers"):
        numeric_array(object(), "W")


# ---------------------------------------------------------------------------------------------
# mesh_arrays: a trimesh.Trimesh in place of (V, F)


def test_mesh_arrays_takes_a_trimesh_apart():
    mesh = trimesh.Trimesh(*icosphere(1), process=False)
    V, F = mesh_arrays(mesh)
    assert V.dtype == np.float64
    np.testing.assert_array_equal(V, mesh.vertices)
    np.testing.assert_array_equal(F, mesh.faces)


def test_mesh_arrays_passes_arrays_through():
    V, F = tetrahedron()
    V2, F2 = mesh_arrays(V, F)
    assert V2 is V and F2 is F


@pytest.mark.parametrize("args, fragment", [
    pytest.param((tetrahedron()[0],), "F is missing", id="V-alone"),
    pytest.param((trimesh.creation.box(), tetrahedron()[1]), "trimesh.Trimesh alone", id="mesh-and-F"),
    pytest.param((tetrahedron()[0], trimesh.creation.box()), "trimesh.Trimesh alone", id="mesh-as-F"),
    pytest.param((trimesh.Scene([trimesh.creation.box()]),), "F is missing", id="scene"),
])
def test_mesh_arrays_says_what_to_pass(args, fragment):
    with pytest.raises(InputError, match=fragment) as info:
        mesh_arrays(*args)
    assert "\n" not in str(info.value)


# ---------------------------------------------------------------------------------------------
# clean_mesh


def test_clean_mesh_leaves_a_clean_mesh_alone():
    V, F = icosphere(2)
    V2, F2, record = clean_mesh(V, F)
    assert (len(V2), len(F2)) == (len(V), len(F))
    assert record.as_dict() == {
        "input_vertices": len(V), "input_faces": len(F), "merged_vertices": 0,
        "unreferenced_vertices_removed": 0, "degenerate_faces_removed": 0, "duplicate_faces_removed": 0,
        "reoriented": False, "closed": True, "flat": False,
    }
    assert face_keys(V2, F2) == face_keys(V, F)


def test_clean_mesh_counts_each_repair_exactly():
    V, F = box()
    V_in = np.concatenate([
        V,
        V[[0]],  # 8: exact duplicate of vertex 0
        [[5.0, 5.0, 5.0]],  # 9: referenced by no face
        [[0.5, 0.0, 0.0]],  # 10: midpoint of edge 0-1, used only by a zero-area face
    ])
    F_in = np.concatenate([
        [[8, 2, 1]],  # box face [0, 2, 1] through the duplicate vertex
        F[1:],
        [[0, 0, 1]],  # degenerate: repeated index
        [[0, 1, 10]],  # degenerate: collinear corners
        [[8, 0, 3]],  # degenerate once 8 is merged into 0
        [[1, 2, 3]],  # duplicate of box face [1, 2, 3]
        [[3, 2, 1]],  # the same face, reversed: still a duplicate
    ])

    V2, F2, record = clean_mesh(V_in, F_in)

    assert record.input_vertices == 11 and record.input_faces == 17
    assert record.merged_vertices == 1
    assert record.degenerate_faces == 3
    assert record.duplicate_faces == 2
    assert record.unreferenced_vertices == 2  # vertex 9, and vertex 10 once its face is gone
    assert record.reoriented is False
    assert V2.shape == (8, 3) and F2.shape == (12, 3)
    assert face_keys(V2, F2) == face_keys(V, F)  # the box, with its orientation
    assert signed_volume(V2, F2) == pytest.approx(1.0)


def test_clean_mesh_merges_only_exact_duplicates():
    V, F = box()
    V_in = np.concatenate([V, V[[0]] + 1e-12])
    F_in = np.where(F == 0, 8, F)  # the near-duplicate replaces vertex 0 everywhere
    V2, F2, record = clean_mesh(V_in, F_in)
    assert record.merged_vertices == 0
    assert record.unreferenced_vertices == 1  # vertex 0 now appears in no face
    assert len(V2) == 8 and len(F2) == 12


def test_clean_mesh_merges_signed_zeros():
    V, F = box()
    V = V - V[0]  # vertex 0 at the origin
    V_in = np.concatenate([V, -V[[0]]])  # -0.0 in every coordinate: the same position
    F_in = F.copy()
    face = np.flatnonzero((F == 0).any(axis=1))[0]
    F_in[face, F[face] == 0] = 8  # one face uses the -0.0 copy
    V2, F2, record = clean_mesh(V_in, F_in)
    assert record.merged_vertices == 1 and record.unreferenced_vertices == 0
    assert face_keys(V2, F2) == face_keys(V, F)


@pytest.mark.parametrize("seed", range(10))
def test_sorted_distinct_rows_is_numpy_unique(seed):
    rng = np.random.default_rng(seed)
    A = rng.integers(-2, 3, size=(int(rng.integers(1, 80)), 3)).astype(np.float64) * 0.5
    unique, inverse = sorted_distinct_rows(A)
    expected, expected_inverse = np.unique(A, axis=0, return_inverse=True)
    np.testing.assert_array_equal(unique, expected)
    np.testing.assert_array_equal(inverse, expected_inverse.reshape(-1))


@pytest.mark.parametrize("seed", range(20))
def test_distinct_rows_matches_numpy_unique(seed):
    rng = np.random.default_rng(seed)
    A = rng.integers(0, 4, size=(int(rng.integers(1, 80)), 3)).astype(np.float64)
    first, inverse = distinct_rows(A)
    assert len(first) == len(np.unique(A, axis=0))
    assert np.all(np.diff(first) > 0)
    np.testing.assert_array_equal(A[first][inverse], A)
    for row, f in enumerate(first):  # each representative is the row's first occurrence
        assert not (A[:f] == A[f]).all(axis=1).any(), row


def test_distinct_rows_survives_hash_collisions(monkeypatch):
    import warpcage.mesh as mesh

    monkeypatch.setattr(mesh, "_row_hash", lambda A: np.zeros(len(A), dtype=np.uint64))  # all collide
    A = np.array([[3, 1, 2], [0, 0, 0], [3, 1, 2], [5, 5, 5], [0, 0, 0]], dtype=np.int64)
    first, inverse = mesh.distinct_rows(A)
    np.testing.assert_array_equal(first, [0, 1, 3])
    np.testing.assert_array_equal(inverse, [0, 1, 0, 2, 1])


def test_clean_mesh_reorients_an_inside_out_closed_mesh():
    V, F = box(hi=(2.0, 1.0, 1.0))
    inside_out = F[:, ::-1]
    assert signed_volume(V, inside_out) == pytest.approx(-2.0)

    V2, F2, record = clean_mesh(V, inside_out)

    assert record.reoriented is True
    assert signed_volume(V2, F2) == pytest.approx(2.0) == record.volume
    assert face_keys(V2, F2) == face_keys(V, F)


def test_clean_mesh_does_not_reorient_an_outward_mesh():
    V, F = perturbed_sphere(3, subdivisions=2)
    V2, F2, record = clean_mesh(V, F)
    assert record.reoriented is False
    assert signed_volume(V2, F2) == pytest.approx(signed_volume(V, F)) and signed_volume(V2, F2) > 0
    assert record.volume == pytest.approx(signed_volume(V2, F2))
    assert clean_mesh(V, F[1:])[2].volume == 0.0  # an open mesh encloses nothing


def test_clean_mesh_does_not_reorient_an_open_mesh():
    # an open mesh has no inside: its orientation is left as given, even with a negative volume
    V, F = box()
    open_inside_out = F[1:, ::-1]
    V2, F2, record = clean_mesh(V, open_inside_out)
    assert record.reoriented is False
    assert signed_volume(V2, F2) < 0
    assert face_keys(V2, F2) == face_keys(V, open_inside_out)


_SQUARE_F = np.array([[0, 1, 2], [0, 2, 3]])


@pytest.mark.parametrize(
    "V, F, fragment",
    [
        pytest.param(np.ones((4, 3)), _SQUARE_F, "no extent", id="coincident"),
        pytest.param(np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 0, 1]]), np.array([[0, 1, 2], [0, 0, 3]]),
                     "degenerate", id="all-degenerate"),
    ],
)
def test_clean_mesh_rejects_meshes_without_area(V, F, fragment):
    with pytest.raises(InputError, match=fragment):
        clean_mesh(V, F)


@pytest.mark.parametrize(
    "V, F",
    [
        pytest.param(np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]), _SQUARE_F, id="flat-z"),
        pytest.param(np.array([[0.0, 0, 0], [0, 1, 0], [0, 1, 1], [0, 0, 1]]) * 1e-4 + 7.0, _SQUARE_F,
                     id="flat-x-small-offset"),
        pytest.param(np.array([[0.0, 0, 0], [1, 0.5, 0.2], [0.3, 1, 0.7]]), np.array([[0, 1, 2]]),
                     id="single-tilted-triangle"),
    ],
)
def test_clean_mesh_marks_flat_meshes(V, F):
    _, F2, record = clean_mesh(V, F)
    assert record.flat and not record.closed and len(F2) == len(F)


# ---------------------------------------------------------------------------------------------
# save_mesh


@pytest.fixture
def blob():
    """A closed mesh with coordinates that no short decimal represents exactly."""
    V, F = perturbed_sphere(5, subdivisions=2)
    return V * np.pi + 1.0 / 3.0, F


@pytest.mark.parametrize("ext", [".obj", ".off", ".ply"])
def test_save_mesh_round_trip_is_exact(tmp_path, blob, ext):
    V, F = blob
    path = tmp_path / f"cage{ext}"
    save_mesh(path, V, F)
    V2, F2 = load_mesh(path)
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)


def test_save_mesh_stl_round_trip_keeps_triangles(tmp_path, blob):
    V, F = blob
    save_mesh(tmp_path / "cage.stl", V, F)
    V2, F2 = load_mesh(tmp_path / "cage.stl")
    assert F2.shape == F.shape
    # STL is a float32 triangle soup: the same triangles, in order, at float32 precision
    np.testing.assert_allclose(V2[F2], V[F], rtol=FLOAT32_EPS, atol=0)


def test_save_mesh_accepts_upper_case_extension(tmp_path, blob):
    V, F = blob
    save_mesh(tmp_path / "CAGE.OBJ", V, F)
    V2, F2 = load_mesh(tmp_path / "CAGE.OBJ")
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)


def test_save_mesh_replaces_an_existing_file(tmp_path, blob):
    V, F = blob
    path = tmp_path / "cage.obj"
    path.write_text("old\n")
    save_mesh(path, V, F)
    V2, _ = load_mesh(path)
    np.testing.assert_array_equal(V2, V)
    assert sorted(os.listdir(tmp_path)) == ["cage.obj"]


@pytest.mark.parametrize("name, fragment", [("cage.xyz", "unknown output format"), ("cage", "unknown output format"),
                                            ("missing/cage.obj", "does not exist")])
def test_save_mesh_rejects_bad_paths(tmp_path, blob, name, fragment):
    with pytest.raises(InputError, match=fragment):
        save_mesh(tmp_path / name, *blob)
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("error", [RuntimeError("disk full"), KeyboardInterrupt()],
                         ids=["RuntimeError", "KeyboardInterrupt"])
@pytest.mark.parametrize("existing", [False, True], ids=["new", "existing"])
def test_save_mesh_is_atomic_when_export_fails(tmp_path, monkeypatch, blob, error, existing):
    path = tmp_path / "cage.obj"
    if existing:
        path.write_bytes(b"previous cage\n")
    (tmp_path / "other.txt").write_text("untouched\n")
    before = folder_snapshot(tmp_path)

    def failing_export(self, *args, **kwargs):
        raise error

    monkeypatch.setattr(trimesh.Trimesh, "export", failing_export)
    with pytest.raises(type(error)):
        save_mesh(path, *blob)

    assert path.exists() == existing
    # the existing file keeps its bytes, and no temporary file is left beside it
    assert folder_snapshot(tmp_path) == before


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux's /proc")
def test_check_output_path_tries_the_folder_itself():
    """Permissions say /proc is writable for root; only making a file there shows it is not."""
    with pytest.raises(InputError, match="not writable: /proc"):
        check_output_path("/proc/cage.obj")


def test_check_writable_leaves_the_folder_as_it_was(tmp_path):
    (tmp_path / "model.ply").write_bytes(b"model")
    before = folder_snapshot(tmp_path)
    check_writable(tmp_path / "picture.png", [tmp_path / "model.ply"])
    assert folder_snapshot(tmp_path) == before and sorted(os.listdir(tmp_path)) == ["model.ply"]


@pytest.mark.parametrize("name, fragment", [
    pytest.param("model.ply", "picture path is the input file", id="an-input"),
    pytest.param("sub/../model.ply", "picture path is the input file", id="an-input-spelled-otherwise"),
    pytest.param("sub", "picture path is a directory", id="a-directory"),
    pytest.param("missing/picture.png", "picture folder does not exist", id="missing-folder"),
])
def test_check_writable_rejects(tmp_path, name, fragment):
    (tmp_path / "model.ply").write_bytes(b"model")
    (tmp_path / "sub").mkdir()
    with pytest.raises(InputError, match=fragment):
        check_writable(tmp_path / name, [tmp_path / "model.ply"], what="picture")


def test_written_files_get_the_usual_permissions(tmp_path):
    """The temporary file is 0600; the renamed result must be 0666 less the umask, like any file."""
    V, F = box()
    old = os.umask(0o022)
    try:
        save_mesh(tmp_path / "cage.obj", V, F)
    finally:
        os.umask(old)
    assert (os.stat(tmp_path / "cage.obj").st_mode & 0o777) == 0o644
