"""Tests of :mod:`warpcage.options` and of what ``generate_cage`` accepts: every bad argument is an
``InputError`` with a one-line message, raised before any work."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import trimesh
import warp as wp

import warpcage
import warpcage.pipeline
from synthetic import icosphere, perturbed_sphere
from warpcage.device import resolve_device
from warpcage.mesh import InputError
from warpcage.options import (BY_NAME, DEFAULT_VERTICES, DEFAULTS, OPTIONS, CageOptions, check_options,
                              resolved_options)
from conftest import TEST_DEVICE

CUDA_AVAILABLE = wp.is_cuda_available()


def test_defaults_match_generate_cage(device):
    options = check_options(device=device)
    assert isinstance(options, CageOptions)
    assert options.weights == (0.25, 0.25, 0.25, 0.25)
    assert (options.vertices, options.faces, options.max_steps, options.max_iterations) == (None, None, 16, 200)
    assert (options.max_growth, options.time_limit, options.fallback, options.tighten) == (8.0, None, True, True)
    assert options.device == str(wp.get_device(device))


def test_the_signature_is_the_declaration():
    """``generate_cage`` takes exactly the declared options, in their order, with their defaults."""
    import inspect

    parameters = inspect.signature(warpcage.generate_cage).parameters
    keywords = [p for p in parameters.values() if p.kind is inspect.Parameter.KEYWORD_ONLY]
    assert [p.name for p in keywords] == [option.name for option in OPTIONS]
    assert {p.name: p.default for p in keywords} == dict(DEFAULTS)
    assert list(inspect.signature(warpcage.pipeline.generate_cage).parameters)[:2] == ["V", "F"]


def test_the_declaration_is_whole():
    assert list(BY_NAME) == [option.name for option in OPTIONS] and len(BY_NAME) == len(OPTIONS)
    assert [f for f in CageOptions.__dataclass_fields__] == [option.name for option in OPTIONS]
    for option in OPTIONS:
        assert option.check(option.name, option.default) is not None or option.default is None, option.name
        if option.choices is not None:
            assert option.metavar, option.name  # else argparse would load the choices' module to list them
            assert option.default in option.choices
    from warpcage.starts import STRATEGIES

    assert tuple(BY_NAME["strategy"].choices) == STRATEGIES


def test_unknown_option_is_a_type_error():
    with pytest.raises(TypeError, match="no option max_step"):
        check_options(max_step=3, device=TEST_DEVICE)


def test_report_options_resolve_the_default_size():
    options = check_options(device=TEST_DEVICE)
    report = options.report()
    assert report["vertices"] == DEFAULT_VERTICES and report["faces"] is None
    assert report["weights"] == [0.25, 0.25, 0.25, 0.25]
    assert set(report) == {o.name for o in OPTIONS if o.report}
    assert "device" not in report and "progress" not in report and "initial_cage" not in report
    assert check_options(faces=200, device=TEST_DEVICE).report()["vertices"] is None
    V, F = icosphere(1)
    assert check_options(initial_cage=(V, F), device=TEST_DEVICE).report()["vertices"] is None


def test_resolved_options_are_the_option_set_not_the_words():
    """What --resume compares: the default given explicitly, or a preset spelled out, is the same set."""
    assert resolved_options({}) == resolved_options({"vertices": DEFAULT_VERTICES})
    assert resolved_options({"weights": "tight"}) == resolved_options({"weights": "0.25,0.25,0.25,0.25"})
    assert resolved_options({"max_growth": 8}) == resolved_options({})
    assert resolved_options({"vertices": 90}) != resolved_options({})
    assert resolved_options({"weights": "loose"}) != resolved_options({})
    assert resolved_options({"device": "tpu"}) == resolved_options({})  # the device is not part of it
    with pytest.raises(InputError, match="max_steps must be at least 1"):
        resolved_options({"max_steps": 0})


def test_numpy_scalars_become_python_types():
    options = check_options(vertices=np.int64(300), max_steps=np.int32(4), max_growth=np.float32(2.0),
                            time_limit=np.float64(1.5), tighten=np.bool_(False), weights=np.full(4, 0.25),
                            device=TEST_DEVICE)
    assert type(options.vertices) is int and options.vertices == 300
    assert type(options.max_steps) is int and type(options.max_growth) is float
    assert type(options.time_limit) is float and options.tighten is False
    assert options.weights == (0.25, 0.25, 0.25, 0.25) and all(type(w) is float for w in options.weights)


def test_initial_cage_as_a_mesh_becomes_a_pair():
    V, F = icosphere(1)
    V0, F0 = check_options(initial_cage=trimesh.Trimesh(V, F, process=False), device=TEST_DEVICE).initial_cage
    np.testing.assert_array_equal(V0, V)
    np.testing.assert_array_equal(F0, F)


BAD = [
    pytest.param({"vertices": 300.5}, "vertices must be a whole number", id="vertices-float"),
    pytest.param({"vertices": 300.0}, "vertices must be a whole number", id="vertices-integral-float"),
    pytest.param({"vertices": "300"}, "vertices must be a whole number", id="vertices-str"),
    pytest.param({"vertices": True}, "vertices must be a whole number", id="vertices-bool"),
    pytest.param({"vertices": 3}, "vertices must be at least 4", id="vertices-3"),
    pytest.param({"faces": -8}, "faces must be at least 4", id="faces-negative"),
    pytest.param({"faces": 12.5}, "faces must be a whole number", id="faces-float"),
    pytest.param({"vertices": 100, "faces": 100}, "exactly one", id="both-sizes"),
    pytest.param({"weights": "snug"}, "preset", id="weights-unknown-preset"),
    pytest.param({"weights": (0.5, 0.5, 0.5, 0.5)}, "sum to 1", id="weights-sum"),
    pytest.param({"weights": (0.5, 0.5)}, "four numbers", id="weights-two"),
    pytest.param({"weights": ["a", "b", "c", "d"]}, "weights must be", id="weights-words"),
    pytest.param({"weights": object()}, "weights must be", id="weights-object"),
    pytest.param({"max_steps": 0}, "max_steps must be at least 1", id="max-steps-0"),
    pytest.param({"max_steps": 2.5}, "max_steps must be a whole number", id="max-steps-float"),
    pytest.param({"max_iterations": -1}, "max_iterations must be at least 1", id="max-iterations-negative"),
    pytest.param({"max_growth": 0.5}, "max_growth must be at least 1", id="max-growth-small"),
    pytest.param({"max_growth": float("nan")}, "max_growth must be a finite number", id="max-growth-nan"),
    pytest.param({"time_limit": 0}, "time_limit must be more than 0", id="time-limit-0"),
    pytest.param({"time_limit": float("inf")}, "time_limit must be a finite number", id="time-limit-inf"),
    pytest.param({"time_limit": "10"}, "time_limit must be a finite number", id="time-limit-str"),
    pytest.param({"device": "tpu"}, "unknown or unavailable device 'tpu'", id="device-unknown"),
    pytest.param({"device": 0}, "device must be a name", id="device-int"),
    pytest.param({"fallback": "no"}, "fallback must be True or False", id="fallback-str"),
    pytest.param({"tighten": 1}, "tighten must be True or False", id="tighten-int"),
    pytest.param({"progress": "print"}, "progress must be a function", id="progress-str"),
    pytest.param({"initial_cage": 5}, "initial_cage must be", id="initial-cage-int"),
    pytest.param({"initial_cage": (1, 2, 3)}, "initial_cage must be", id="initial-cage-triple"),
]


@pytest.mark.parametrize("kwargs, fragment", BAD)
def test_every_bad_option_is_one_input_error(kwargs, fragment):
    with pytest.raises(InputError) as info:
        check_options(**{"device": "cpu", **kwargs})
    message = str(info.value)
    assert fragment in message and "\n" not in message and len(message) < 200


@pytest.mark.parametrize("kwargs, fragment", BAD)
def test_generate_cage_checks_options_before_any_work(kwargs, fragment, monkeypatch):
    def no_work(*args, **kw):
        raise AssertionError("the model was cleaned before the options were checked")

    monkeypatch.setattr(warpcage.pipeline, "clean_mesh", no_work)
    V, F = icosphere(2)
    with pytest.raises(InputError, match=fragment):
        warpcage.generate_cage(V, F, **{"device": "cpu", **kwargs})


@pytest.mark.parametrize("args, fragment", [
    pytest.param((icosphere(2)[0][:, :2], icosphere(2)[1]), "V must be an (n, 3) array", id="V-2-columns"),
    pytest.param((icosphere(2)[0],), "F is missing", id="no-F"),
    pytest.param((trimesh.creation.box(), icosphere(2)[1]), "trimesh.Trimesh alone", id="mesh-and-F"),
    pytest.param(("model.ply", icosphere(2)[1]), "warpcage.load_mesh('model.ply')", id="a-path"),
    pytest.param(([[0, 0, "x"]] * 4, icosphere(0)[1][:4] % 4), "array of numbers", id="V-words"),
])
def test_generate_cage_bad_arrays_are_one_input_error(args, fragment):
    with pytest.raises(InputError) as info:
        warpcage.generate_cage(*args, vertices=40, device=TEST_DEVICE)
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_generate_cage_accepts_a_trimesh(device):
    V, F = perturbed_sphere(2, subdivisions=2)
    from_arrays = warpcage.generate_cage(V, F, vertices=40, device=device)
    from_mesh = warpcage.generate_cage(trimesh.Trimesh(V, F, process=False), vertices=40, device=device)
    assert from_mesh.valid and from_arrays.valid
    for a, b in zip(from_mesh.numpy(), from_arrays.numpy()):
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------------------------
# resolve_device


def test_resolve_device_names_and_objects():
    assert resolve_device("cpu") == "cpu"
    assert resolve_device(" CPU ") == "cpu"
    assert resolve_device(wp.get_device("cpu")) == "cpu"
    assert resolve_device(None) == ("cuda:0" if CUDA_AVAILABLE else "cpu")


@pytest.mark.skipif(CUDA_AVAILABLE, reason="CUDA is available here")
@pytest.mark.parametrize("name", ["cuda", "cuda:0"])
def test_resolve_device_without_cuda_says_so_in_one_line(name, capfd):
    capfd.readouterr()
    with pytest.raises(InputError, match="no CUDA driver or GPU found") as info:
        resolve_device(name)
    assert "\n" not in str(info.value)
    out, err = capfd.readouterr()
    assert out == "" and err == ""  # no native CUDA errors from Warp either


def test_warp_start_up_drops_only_the_no_driver_note(tmp_path):
    """What Warp's native start-up writes on stderr is kept, but for the note that there is no CUDA driver."""
    script = (
        "import os, warp as wp\n"
        "from warpcage.device import NO_CUDA_DRIVER_NOTE, init_warp\n"
        "wp.init = lambda: os.write(2, b'first\\nWarp CUDA warning: ' + NO_CUDA_DRIVER_NOTE.encode()"
        " + b'.\\nlast\\n')\n"
        "init_warp()\n"
        "init_warp()\n"  # once only
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stderr == "first\nlast\n"
