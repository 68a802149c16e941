"""Hostile mesh files: headers that lie about their counts, truncated binaries, huge polygons, bad OBJ
indices, NaN/Inf, binary noise in text formats, empty files and folders.

Each is written here, in code. Reading one is a one-line :class:`InputError` within seconds and a
bounded memory (the counts are checked against the file's length before anything is allocated);
``warpcage generate`` and ``warpcage verify`` answer it with exit code 2, one line on stderr and
nothing written; ``warpcage batch`` records it as the model's error and writes no cage.
"""

from __future__ import annotations

import csv
import os
import resource
import struct
import time
import tracemalloc

import numpy as np
import pytest
import trimesh  # imported before any measure: its import is not the reading's memory

from commands import run_command
from conftest import TEST_DEVICE
from snapshots import folder_snapshot
from synthetic import box
from warpcage.mesh import InputError, clean_mesh, load_mesh, save_mesh

SECONDS = 5.0  # generous bounds: a lying header must be refused at once, not after reading gigabytes
MEGABYTES = 200
HUGE = 2_000_000_000

TET_V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
TET_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def ply_header(fmt: str, vertices: int, faces: int, count_type: str = "uchar") -> bytes:
    return (f"ply\nformat {fmt} 1.0\ncomment hostile\nelement vertex {vertices}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {faces}\n"
            f"property list {count_type} int vertex_indices\nend_header\n").encode()


def binary_ply(V=TET_V, F=TET_F, vertices=None, faces=None) -> bytes:
    """A little-endian binary PLY of float32 vertices and triangles; the counts as claimed."""
    header = ply_header("binary_little_endian", len(V) if vertices is None else vertices,
                        len(F) if faces is None else faces)
    records = np.zeros(len(F), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    records["n"], records["v"] = 3, F
    return header + np.asarray(V, dtype="<f4").tobytes() + records.tobytes()


def ascii_ply(V=TET_V, F=TET_F, vertices=None, faces=None) -> bytes:
    header = ply_header("ascii", len(V) if vertices is None else vertices, len(F) if faces is None else faces)
    body = "".join(f"{x} {y} {z}\n" for x, y, z in V) + "".join(f"3 {a} {b} {c}\n" for a, b, c in F)
    return header + body.encode()


def binary_stl(V=TET_V, F=TET_F, count=None) -> bytes:
    records = np.zeros(len(F), dtype=[("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])
    records["corners"] = np.asarray(V)[F]
    return b"\0" * 80 + struct.pack("<I", len(F) if count is None else count) + records.tobytes()


def obj(V=TET_V, faces=("1 3 2", "1 2 4", "1 4 3", "2 3 4")) -> bytes:
    return ("".join(f"v {x} {y} {z}\n" for x, y, z in V) + "".join(f"f {face}\n" for face in faces)).encode()


def with_vertex(value: float) -> np.ndarray:
    V = TET_V.copy()
    V[1, 0] = value
    return V


def circle(corners: int) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * np.pi, corners, endpoint=False)
    return np.c_[np.cos(t), np.sin(t), np.zeros(corners)]


# name, bytes, a fragment of the message
HOSTILE = [
    ("ascii_vertices.ply", ascii_ply(vertices=HUGE), f"claims {HUGE} vertices and 4 faces (one a line) but the file "
                                                     f"holds 8 lines after the header"),
    ("ascii_faces.ply", ascii_ply(faces=HUGE), f"claims 4 vertices and {HUGE} faces"),
    ("binary_vertices.ply", binary_ply(vertices=HUGE), f"claims {HUGE} vertices ({HUGE} x 12 bytes at least) but "
                                                       f"the file holds 100 bytes after the header"),
    ("binary_faces.ply", binary_ply(faces=HUGE), f"claims {HUGE} faces"),
    ("huge_count.stl", b"\0" * 80 + struct.pack("<I", 4_000_000_000) + b"\x01" * 116,
     "claims 4000000000 triangles (200000000000 bytes) but the file holds 116 bytes after the 84-byte header"),
    ("huge_counts.off", b"OFF\n2000000000 2000000000 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
     f"claims {HUGE} vertices and {HUGE} faces (one a line) but the file holds 4 lines"),
    ("huge_counts_one_line.off", b"OFF 2000000000 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
     f"claims {HUGE} vertices and 1 face (one a line) but the file holds 4 lines"),
    ("cut_in_faces.ply", binary_ply()[:-7], "the header claims 4 faces (4 x 13 bytes, each as the first) but "
                                            "45 bytes are left for them: the file is truncated"),
    ("mixed_corners.ply", ply_header("binary_little_endian", 4, 2) + TET_V.astype("<f4").tobytes()
     + struct.pack("<B3i", 3, 0, 1, 2) + struct.pack("<B4i", 4, 0, 1, 2, 3), "faces of different numbers of corners"),
    ("mixed_corners_quad_first.ply", ply_header("binary_little_endian", 4, 2) + TET_V.astype("<f4").tobytes()
     + struct.pack("<B4i", 4, 0, 1, 2, 3) + struct.pack("<B3i", 3, 0, 1, 2), "faces of different numbers of corners"),
    ("cut_before_faces.ply", binary_ply()[: len(ply_header("binary_little_endian", 4, 4)) + 48],
     "claims 4 faces (4 x 1 bytes at least) but the file holds 0 bytes after the header and the 48 bytes"),
    ("cut_in_vertices.ply", binary_ply()[: len(ply_header("binary_little_endian", 4, 4)) + 30],
     "claims 4 vertices (4 x 12 bytes at least) but the file holds 30 bytes"),
    ("cut_in_header.ply", ply_header("binary_little_endian", 4, 4)[:-12], "no 'end_header' line"),
    ("negative_count.ply", ascii_ply().replace(b"element vertex 4", b"element vertex -4"),
     "an element needs a name and a count, got 'element vertex -4'"),
    ("word_count.ply", ascii_ply().replace(b"element face 4", b"element face many"), "needs a name and a count"),
    ("unknown_type.ply", binary_ply().replace(b"property float x", b"property quad x"), "unknown property"),
    ("property_first.ply", b"ply\nformat ascii 1.0\nproperty float x\nelement vertex 1\nend_header\n0\n",
     "a property before any element"),
    ("endless_header.ply", b"ply\nformat ascii 1.0\n" + b"comment padding\n" * 150_000, "no 'end_header' line in the "
                                                                                       "first 1 MB"),
    ("cut.stl", binary_stl()[:-20], "claims 4 triangles (200 bytes) but the file holds 180 bytes"),
    ("cut_in_header.stl", binary_stl()[:50], "shorter than a binary STL's 84-byte header"),
    ("negative_out_of_range.obj", obj(faces=("1 2 3", "-10 -1 -2")), "face indices out of range"),
    ("positive_out_of_range.obj", obj(faces=("1 2 3", "1 2 99")), "face indices out of range"),
    ("huge_index.obj", obj(faces=("1 2 3", "1 2 99999999999999999999")), "a face index is beyond 64 bits, with 4"),
    ("negative_index.obj", obj(faces=("1 2 3", "-5 1 2")), "vertex index -5 (counted back from the last) of 4"),
    ("index_zero.obj", obj(faces=("1 2 3", "0 1 2")), "line 6: face index 0"),
    ("index_zero_slashes.obj", obj(faces=("1/1 2/1 3/1", "2/1 00/1 3/1")), "face index 0"),
    ("out_of_range.ply", ascii_ply(F=np.array([[0, 1, 2], [0, 1, 7]])), "face indices out of range"),
    ("negative.ply", ascii_ply(F=np.array([[0, 1, 2], [0, 1, -1]])), "face indices out of range"),
    ("nan.obj", obj(with_vertex(np.nan)), "non-finite (NaN or infinite) coordinates"),
    ("inf.obj", obj(with_vertex(-np.inf)), "non-finite"),
    ("nan.ply", binary_ply(with_vertex(np.nan)), "non-finite"),
    ("inf.stl", binary_stl(with_vertex(np.inf)), "3 of 12 vertices have non-finite"),
    ("nan.off", b"OFF\n4 4 0\n0 0 0\nnan 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n", "non-finite"),
    ("noise.obj", np.random.default_rng(0).bytes(4096), "not an OBJ file: it holds binary data"),
    ("noise.off", b"OFF\n" + np.random.default_rng(1).bytes(4096), "not an OFF file: it holds binary data"),
    ("noise.stl", np.random.default_rng(2).bytes(4096), "the binary STL header claims"),
    ("noise.ply", np.random.default_rng(3).bytes(4096), "not a PLY file"),
    ("empty.obj", b"", "input file is empty"),
    ("empty.stl", b"", "input file is empty"),
]


def write_case(folder, name: str, data: bytes) -> str:
    path = os.path.join(folder, name)
    with open(path, "wb") as handle:
        handle.write(data)
    return path


def measured_load(path):
    """``load_mesh(path)`` with its wall time and its peak memory: traced allocations, and the growth
    of the process's peak resident size."""
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    tracemalloc.start()
    tic = time.perf_counter()
    try:
        return load_mesh(path)
    finally:
        seconds = time.perf_counter() - tic
        traced = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
        rss = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_before) / 1024  # KiB on Linux
        assert seconds < SECONDS, f"{path}: {seconds:.1f} s"
        assert traced < MEGABYTES and rss < MEGABYTES, f"{path}: {traced:.0f} MB traced, {rss:.0f} MB more RSS"


@pytest.mark.parametrize("name, data, fragment", HOSTILE, ids=[case[0] for case in HOSTILE])
def test_hostile_file_is_one_line_error(tmp_path, name, data, fragment):
    path = write_case(tmp_path, name, data)
    with pytest.raises(InputError) as info:
        measured_load(path)
    message = str(info.value)
    assert fragment in message and "\n" not in message, message
    assert name in message  # the file is named


def test_directory_is_one_line_error(tmp_path):
    (tmp_path / "model.obj").mkdir()
    with pytest.raises(InputError, match="input is a directory") as info:
        measured_load(tmp_path / "model.obj")
    assert "\n" not in str(info.value)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no named pipes here")
def test_pipe_is_refused_without_reading(tmp_path):
    os.mkfifo(tmp_path / "model.obj")  # opening it for reading would block until a writer comes
    with pytest.raises(InputError, match="not a regular file"):
        measured_load(tmp_path / "model.obj")


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero here")
def test_endless_device_is_refused(capsys, tmp_path):
    code, _, err = run_command(capsys, "generate", "/dev/zero", "-o", str(tmp_path / "cage.obj"), "-q")
    assert code == 2 and "not a regular file" in one_error_line(err)
    assert os.listdir(tmp_path) == []


def one_error_line(err: str) -> str:
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warpcage: error: "), err
    return lines[0]


CLI_CASES = HOSTILE + [("folder.obj", None, "input is a directory")]


@pytest.mark.parametrize("name, data, fragment", CLI_CASES, ids=[case[0] for case in CLI_CASES])
def test_generate_refuses_hostile_file(capsys, tmp_path, name, data, fragment):
    inputs = tmp_path / "in"
    inputs.mkdir()
    path = write_case(inputs, name, data) if data is not None else str(inputs / name)
    if data is None:
        os.mkdir(path)
    out = tmp_path / "out"
    out.mkdir()
    before = folder_snapshot(tmp_path)
    code, stdout, err = run_command(capsys, "generate", path, "-o", str(out / "cage.obj"), "--report",
                                    str(out / "report.json"), "-q", "--device", TEST_DEVICE)
    assert code == 2
    assert fragment in one_error_line(err) and stdout == ""
    assert folder_snapshot(tmp_path) == before  # nothing written, no temporary file left


@pytest.mark.parametrize("role", ["model", "cage"])
@pytest.mark.parametrize("name, data, fragment", CLI_CASES, ids=[case[0] for case in CLI_CASES])
def test_verify_refuses_hostile_file(capsys, tmp_path, role, name, data, fragment):
    good = tmp_path / "box.obj"
    save_mesh(good, *box(lo=(-1.0, -1.0, -1.0), hi=(1.0, 1.0, 1.0)))
    path = write_case(tmp_path, name, data) if data is not None else str(tmp_path / name)
    if data is None:
        os.mkdir(path)
    before = folder_snapshot(tmp_path)
    files = [path, str(good)] if role == "model" else [str(good), path]
    code, stdout, err = run_command(capsys, "verify", *files, "--device", TEST_DEVICE)
    assert code == 2
    assert fragment in one_error_line(err) and stdout == ""
    assert folder_snapshot(tmp_path) == before


def test_batch_records_hostile_files_and_writes_no_cage(capsys, tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    for name, data, _ in HOSTILE:
        write_case(inputs, name, data)
    out = tmp_path / "out"
    code, _, err = run_command(capsys, "batch", str(inputs), "-o", str(out), "--workers", "1", "-q",
                               "--device", TEST_DEVICE, "--timeout-per-model", "60")
    assert "Traceback" not in err
    assert code != 0
    with open(out / "summary.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == len(HOSTILE)
    for row in rows:
        assert row["status"] == "error" and row["error"] and "\n" not in row["error"], row
    errors = " | ".join(row["error"] for row in rows)
    for _, _, fragment in HOSTILE:
        assert fragment in errors, fragment
    written = [name for name in os.listdir(out) if os.path.splitext(name)[1] in (".obj", ".ply", ".stl", ".off")]
    assert written == []


# ---------------------------------------------------------------------------------------------
# what must still load


def fan_area(V: np.ndarray, F: np.ndarray) -> float:
    cross = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    return 0.5 * float(np.linalg.norm(cross, axis=1).sum())


POLYGON = circle(5000)
POLYGON_AREA = 0.5 * 5000 * np.sin(2.0 * np.pi / 5000)  # the regular 5000-gon inscribed in the unit circle
CORNERS = " ".join(str(i) for i in range(5000))
POLYGONS = [
    ("polygon.obj", obj(POLYGON, (" ".join(str(i + 1) for i in range(5000)),))),
    ("polygon.off", f"OFF\n5000 1 0\n{''.join(f'{x} {y} {z}' + chr(10) for x, y, z in POLYGON)}5000 {CORNERS}\n"
     .encode()),
    ("polygon.ply", ply_header("ascii", 5000, 1, "ushort") + "".join(f"{x} {y} {z}\n" for x, y, z in POLYGON).encode()
     + f"5000 {CORNERS}\n".encode()),
    ("polygon_binary.ply", ply_header("binary_little_endian", 5000, 1, "ushort") + POLYGON.astype("<f4").tobytes()
     + struct.pack("<H", 5000) + np.arange(5000, dtype="<i4").tobytes()),
]


@pytest.mark.parametrize("name, data", POLYGONS, ids=[case[0] for case in POLYGONS])
def test_polygon_of_5000_corners_is_fan_triangulated(tmp_path, name, data):
    V, F = measured_load(write_case(tmp_path, name, data))
    assert len(V) == 5000 and F.shape == (4998, 3)
    assert np.all(F[:, 0] == 0)  # a fan from the first corner
    np.testing.assert_allclose(fan_area(V, F), POLYGON_AREA, rtol=1e-6)


def test_prism_with_5000_corner_caps_loads_closed(tmp_path):
    n = 5000
    V = np.vstack([POLYGON, POLYGON + [0.0, 0.0, 1.0]])
    bottom = " ".join(str(i + 1) for i in reversed(range(n)))
    top = " ".join(str(n + i + 1) for i in range(n))
    sides = [f"{i + 1} {(i + 1) % n + 1} {n + (i + 1) % n + 1} {n + i + 1}" for i in range(n)]
    V2, F2 = measured_load(write_case(tmp_path, "prism.obj", obj(V, (bottom, top, *sides))))
    _, _, record = clean_mesh(V2, F2)
    assert record.closed and not record.reoriented
    np.testing.assert_allclose(record.volume, POLYGON_AREA, rtol=1e-6)


def test_latin1_comment_in_obj_loads(tmp_path):
    path = write_case(tmp_path, "latin1.obj", "# modèle créé à Zürich ©\n".encode("latin-1") + obj())
    V, F = measured_load(path)
    np.testing.assert_array_equal(V, TET_V)
    np.testing.assert_array_equal(F, TET_F)


def test_relative_obj_indices_still_load(tmp_path):
    path = write_case(tmp_path, "relative.obj", obj(faces=("-4 -2 -3", "-4 -3 -1", "-4 -1 -2", "-3 -2 -1")))
    V, F = measured_load(path)
    np.testing.assert_array_equal(F, TET_F)


@pytest.mark.parametrize("name, data", [
    ("binary.ply", binary_ply()),
    ("big_endian.ply", ply_header("binary_big_endian", 4, 4) + TET_V.astype(">f4").tobytes()
     + b"".join(struct.pack(">B3i", 3, *face) for face in TET_F)),
    ("crlf.ply", ascii_ply().replace(b"\n", b"\r\n")),
    ("quads.ply", ply_header("binary_little_endian", 8, 6) + box()[0].astype("<f4").tobytes()
     + b"".join(struct.pack("<B4i", 4, *quad) for quad in [[0, 1, 2, 3]] * 6)),
    ("binary.stl", binary_stl()),
    ("solid_header.stl", b"solid but binary".ljust(80, b" ") + binary_stl()[80:]),
    ("ascii.stl", trimesh.Trimesh(TET_V, TET_F, process=False).export(file_type="stl_ascii").encode()),
    ("zeros.obj", b"v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"),
    ("one_line.off", b"OFF 4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"),
    ("tet.off", b"# comment\nOFF\n# more\n4 4 6\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3"),
], ids=lambda value: value if isinstance(value, str) else "")
def test_honest_files_pass_the_checks(tmp_path, name, data):
    V, F = measured_load(write_case(tmp_path, name, data))
    assert len(F) in (4, 12) and np.isfinite(V).all()
