"""The wording of what users are told: verification's problems, the deform and size errors, unreadable files."""

from __future__ import annotations

import numpy as np
import pytest

import warpcage
from synthetic import icosphere
from conftest import TEST_DEVICE
from warpcage.cli import main
from warpcage.verify_files import verify_files


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A small sphere (the model) and a larger one around it (a valid cage), as PLY files."""
    folder = tmp_path_factory.mktemp("messages")
    model, cage = folder / "model.ply", folder / "cage.ply"
    warpcage.save_mesh(model, *icosphere(2, radius=0.5))
    warpcage.save_mesh(cage, *icosphere(1, radius=1.0))
    return folder, model, cage


def _problems(folder, model, V, F) -> list[str]:
    path = folder / "broken.ply"
    warpcage.save_mesh(path, V, F)
    return verify_files(model, path, TEST_DEVICE).problems()


def test_an_open_cage_or_a_flipped_face_is_not_called_inward(files):
    folder, model, _ = files
    V, F = icosphere(1, radius=1.0)
    opened = _problems(folder, model, V, F[1:])
    assert any("open edges" in p for p in opened) and not any("inward" in p for p in opened), opened
    flipped = F.copy()
    flipped[0] = flipped[0, ::-1]
    turned = _problems(folder, model, V, flipped)
    assert any("inconsistently oriented" in p for p in turned) and not any("inward" in p for p in turned), turned
    inside_out = _problems(folder, model, V, F[:, ::-1].copy())
    assert "faces oriented inward (the cage encloses a negative volume)" in inside_out, inside_out


def test_deform_on_the_command_line_names_its_own_option(files, tmp_path, capsys):
    folder, _, cage = files
    big = tmp_path / "big.ply"
    warpcage.save_mesh(big, *icosphere(2, radius=2.0))
    out = str(tmp_path / "out.ply")
    assert main(["deform", str(big), str(cage), str(cage), "-o", out, "--device", TEST_DEVICE]) == 2
    err = capsys.readouterr().err
    assert "--allow-outside" in err and "outside='allow'" not in err, err


def test_a_deformed_cage_with_other_faces_says_what_differs(files, tmp_path, capsys):
    folder, model, cage = files
    V, F = icosphere(1, radius=1.0)
    renumbered = tmp_path / "renumbered.ply"
    warpcage.save_mesh(renumbered, V, np.roll(F, 1, axis=1))  # same counts, other faces
    assert main(["deform", str(model), str(cage), str(renumbered), "-o", str(tmp_path / "out.ply")]) == 2
    err = capsys.readouterr().err
    assert "face 0 of the deformed cage is" in err and f"both have {len(V)} vertices" in err, err
    fewer = tmp_path / "fewer.ply"
    warpcage.save_mesh(fewer, V, F[:-2])
    assert main(["deform", str(model), str(cage), str(fewer), "-o", str(tmp_path / "out.ply")]) == 2
    err = capsys.readouterr().err
    assert f"the deformed cage has {len(F) - 2} faces, the cage {len(F)}" in err, err


@pytest.mark.parametrize("text, found", [("hello world\nnot a mesh\n", "and no faces"),
                                         ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", "and no faces")])
def test_text_without_faces_is_not_called_a_point_cloud(tmp_path, text, found):
    path = tmp_path / "junk.obj"
    path.write_text(text)
    with pytest.raises(warpcage.InputError, match="holds no triangle mesh") as info:
        warpcage.load_mesh(path)
    assert found in str(info.value) and "point cloud" not in str(info.value)


@pytest.mark.parametrize("size", ["0", "3", "-5"])
def test_cage_sizes_below_4_are_refused_in_one_wording(tmp_path, capsys, size):
    for option in ("--vertices", "--faces"):
        with pytest.raises(SystemExit) as info:
            main(["generate", "-o", str(tmp_path / "cage.obj"), option, size])
        assert info.value.code == 2
        assert f"{option}: must be at least 4; got {size}" in capsys.readouterr().err
