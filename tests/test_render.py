"""Tests of the PNG writer (:mod:`warpcage.render.png`) and of ``warpcage render MODEL CAGE -o PICTURE.png``."""

from __future__ import annotations

import os
import struct
import zlib

import numpy as np
import pytest
import trimesh

from commands import run_command
import warpcage.render.png
from snapshots import folder_snapshot
from synthetic import box, icosphere, perturbed_sphere
from warpcage import cli
from warpcage.render import png_bytes, write_png

WHITE = (255, 255, 255)


def read_png(data: bytes) -> np.ndarray:
    """Decode an 8-bit RGB or RGBA PNG (any row filter), checking its structure and every CRC.

    Returns
    -------
    (h, w, 3) or (h, w, 4) uint8 array
    """
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG signature"
    pos, chunks = 8, []
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length:pos + 12 + length])
        assert crc == zlib.crc32(kind + body) & 0xFFFFFFFF, f"bad CRC in {kind}"
        chunks.append((kind, body))
        pos += 12 + length
    assert pos == len(data)
    assert chunks[0][0] == b"IHDR" and chunks[-1] == (b"IEND", b"")
    width, height, depth, color, compression, filtering, interlace = struct.unpack(">IIBBBBB", chunks[0][1])
    assert depth == 8 and color in (2, 6) and (compression, filtering, interlace) == (0, 0, 0)
    channels = 3 if color == 2 else 4
    raw = zlib.decompress(b"".join(body for kind, body in chunks if kind == b"IDAT"))
    stride = width * channels
    assert len(raw) == height * (1 + stride)
    out = np.zeros((height, stride), dtype=np.int64)
    for r in range(height):
        kind, row = raw[r * (1 + stride)], np.frombuffer(raw, np.uint8, stride, r * (1 + stride) + 1).astype(np.int64)
        prior = out[r - 1] if r else np.zeros(stride, dtype=np.int64)
        for i in range(stride):
            a = out[r, i - channels] if i >= channels else 0
            b, c = prior[i], (prior[i - channels] if i >= channels else 0)
            p = a + b - c
            if abs(p - a) <= abs(p - b) and abs(p - a) <= abs(p - c):
                paeth = a
            else:
                paeth = b if abs(p - b) <= abs(p - c) else c
            out[r, i] = (row[i] + (0, a, b, (a + b) // 2, paeth)[kind]) % 256
    return out.astype(np.uint8).reshape(height, width, channels)


# ---------------------------------------------------------------------------------------------
# PNG writer


@pytest.mark.parametrize("channels", [3, 4])
def test_png_round_trip_is_exact(channels):
    image = np.random.default_rng(channels).integers(0, 256, size=(7, 11, channels), dtype=np.uint8)
    np.testing.assert_array_equal(read_png(png_bytes(image)), image)


def test_png_of_floats_rounds_to_8_bits():
    image = np.random.default_rng(5).uniform(-0.2, 1.2, size=(4, 6, 3))
    expected = np.round(np.clip(image, 0, 1) * 255).astype(np.uint8)
    np.testing.assert_array_equal(read_png(png_bytes(image)), expected)


@pytest.mark.parametrize("shape", [(4, 6), (4, 6, 2), (0, 6, 3), (4, 6, 5)])
def test_png_rejects_other_shapes(shape):
    with pytest.raises(ValueError, match="picture"):
        png_bytes(np.zeros(shape))


@pytest.mark.parametrize("existing", [False, True], ids=["new", "existing"])
def test_write_png_is_atomic(tmp_path, monkeypatch, existing):
    path = tmp_path / "picture.png"
    if existing:
        path.write_bytes(b"previous picture")
    before = folder_snapshot(tmp_path)

    def broken(image):
        raise RuntimeError("encoder failed")

    monkeypatch.setattr(warpcage.render.png, "png_bytes", broken)
    with pytest.raises(RuntimeError):
        write_png(path, np.zeros((2, 2, 3)))
    assert folder_snapshot(tmp_path) == before


# ---------------------------------------------------------------------------------------------
# warpcage render


def _write_mesh(path, V, F) -> str:
    trimesh.Trimesh(V, F, process=False).export(path)
    return str(path)


@pytest.fixture
def files(tmp_path) -> tuple[str, str]:
    """A blob and a coarse sphere around it, as mesh files."""
    model = _write_mesh(tmp_path / "model.ply", *perturbed_sphere(1, subdivisions=2))
    cage = _write_mesh(tmp_path / "cage.obj", *icosphere(1, radius=1.4))
    return model, cage


def run_render(capsys, *argv: str) -> tuple[int, str, str]:
    """Run ``warpcage render ARGV`` in this process; the exit code and what it printed."""
    return run_command(capsys, "render", *argv)


def test_render_writes_a_png_of_the_asked_size(capsys, tmp_path, files):
    picture = tmp_path / "picture.png"
    code, out, err = run_render(capsys, *files, "-o", str(picture), "--size", "120x80")
    assert code == cli.EXIT_VALID, err
    assert f"wrote {picture}" in out
    image = read_png(picture.read_bytes())
    assert image.shape[:2] == (80, 120)
    rgb = image[..., :3].reshape(-1, 3)
    assert tuple(image[0, 0, :3]) == WHITE and tuple(image[-1, -1, :3]) == WHITE  # background in the corners
    assert tuple(image[40, 60, :3]) != WHITE  # the model in the middle
    assert (rgb != WHITE).any(axis=1).mean() > 0.2
    assert sorted(os.listdir(tmp_path)) == ["cage.obj", "model.ply", "picture.png"]


def test_render_model_pixels_differ_from_cage_only_pixels(capsys, tmp_path, files):
    """Where the model is, the picture is the model's shade, not the translucent cage over white."""
    model, cage = files
    empty = _write_mesh(tmp_path / "speck.ply", *icosphere(0, radius=1e-3))  # a model too small to see
    with_model, cage_only = tmp_path / "with.png", tmp_path / "cage_only.png"
    assert run_render(capsys, model, cage, "-o", str(with_model), "--size", "90x90")[0] == 0
    assert run_render(capsys, empty, cage, "-o", str(cage_only), "--size", "90x90")[0] == 0
    a, b = read_png(with_model.read_bytes()).astype(int), read_png(cage_only.read_bytes()).astype(int)
    assert np.abs(a[35:55, 35:55] - b[35:55, 35:55]).max() > 40


@pytest.mark.parametrize("view", [["--azim", "60"], ["--elev", "-40"], ["--up", "z"]])
def test_view_options_change_the_picture(capsys, tmp_path, view):
    model = _write_mesh(tmp_path / "model.obj", *box(hi=(3.0, 1.0, 0.5)))
    cage = _write_mesh(tmp_path / "cage.obj", *box(lo=(-0.2, -0.2, -0.2), hi=(3.2, 1.2, 0.7)))
    default, other = tmp_path / "default.png", tmp_path / "other.png"
    assert run_render(capsys, model, cage, "-o", str(default), "--size", "64x48", "-q")[0] == 0
    code, out, err = run_render(capsys, model, cage, "-o", str(other), "--size", "64x48", "-q", *view)
    assert code == 0 and out == "", err
    assert not np.array_equal(read_png(default.read_bytes()), read_png(other.read_bytes()))


def _points_file(d) -> str:
    path = d / "points.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    return str(path)


BAD_RENDERS = [
    pytest.param(lambda d, m, c: [str(d / "missing.ply"), c, "-o", str(d / "p.png")], "not found", id="missing-model"),
    pytest.param(lambda d, m, c: [m, str(d / "missing.obj"), "-o", str(d / "p.png")], "not found", id="missing-cage"),
    pytest.param(lambda d, m, c: [_points_file(d), c, "-o", str(d / "p.png")], "no faces", id="model-points-only"),
    pytest.param(lambda d, m, c: [m, c, "-o", str(d / "p.jpg")], "PNG", id="not-png"),
    pytest.param(lambda d, m, c: [m, c, "-o", str(d / "no" / "p.png")], "does not exist", id="missing-folder"),
    pytest.param(lambda d, m, c: [m, c, "-o", m], "PNG", id="output-is-model"),
    pytest.param(lambda d, m, c: [m, c, "-o", str(d / "p.png"), "--size", "0x10"], "1..4096", id="size-0"),
    pytest.param(lambda d, m, c: [m, c, "-o", str(d / "p.png"), "--size", "5000x10"], "1..4096", id="size-big"),
    pytest.param(lambda d, m, c: [m, c, "-o", str(d / "p.png"), "--size", "640"], "WIDTHxHEIGHT", id="size-one"),
    pytest.param(lambda d, m, c: [m, c, "-o", str(d / "p.png"), "--size=-3x4"], "WIDTHxHEIGHT", id="size-neg"),
    pytest.param(lambda d, m, c: [m, c, "-o", str(d / "p.png"), "--up", "w"], "invalid choice", id="up-unknown"),
    pytest.param(lambda d, m, c: [m, c, "-o", str(d / "p.png"), "--elev", "nan"], "finite", id="elev-nan"),
    pytest.param(lambda d, m, c: [m, c, "-o", str(d / "p.png"), "--azim", "left"], "a number", id="azim-word"),
    pytest.param(lambda d, m, c: [m, _write_mesh(d / "small.obj", *icosphere(1, radius=0.5)), "-o", str(d / "p.png")],
                 "does not enclose the model's bounding box", id="another-models-cage"),
    pytest.param(lambda d, m, c: [m, c], "required", id="no-output"),
    pytest.param(lambda d, m, c: [m, "-o", str(d / "p.png")], "required", id="no-cage"),
]


@pytest.mark.parametrize("make_argv, fragment", BAD_RENDERS)
def test_bad_render_input_exits_2_with_one_line_and_writes_nothing(capsys, tmp_path, files, make_argv, fragment):
    argv = make_argv(tmp_path, *files)
    before = folder_snapshot(tmp_path)
    code, _, err = run_render(capsys, *argv, "-q")
    assert code == cli.EXIT_USAGE, err
    lines = err.strip().splitlines()
    assert "Traceback" not in err
    assert lines[-1].startswith(("warpcage: error: ", "warpcage render: error: ")), err
    assert len(lines) == 1 or lines[0].startswith("usage:"), err
    assert fragment in lines[-1]
    assert folder_snapshot(tmp_path) == before


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux's /proc")
def test_render_to_an_unwritable_folder_exits_2_before_reading(capsys, files, monkeypatch):
    def no_loading(path):
        raise AssertionError("the meshes were read before the output was checked")

    monkeypatch.setattr(warpcage.mesh, "load_mesh", no_loading)
    code, _, err = run_render(capsys, *files, "-o", "/proc/warpcage-picture.png")
    assert code == cli.EXIT_USAGE and "not writable" in err


def test_render_help_lists_its_options(capsys):
    code, out, _ = run_render(capsys, "--help")
    assert code == 0
    for option in ("MODEL", "CAGE", "--output", "--size", "--elev", "--azim", "--up", "--quiet"):
        assert option in out, option
