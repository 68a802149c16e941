"""Start-up: ``import warpcage`` and ``warpcage --version`` load no Warp; the API says nothing unless asked."""

from __future__ import annotations

import subprocess
import tempfile
import sys

from warpcage.data import bundled_model

from conftest import TEST_DEVICE


def _python(code: str) -> subprocess.CompletedProcess:
    # from a folder of its own: the checkout's warpcage/ (without its kernels/, which install beside
    # it) must not shadow the installed package
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                          cwd=tempfile.gettempdir())


def test_import_and_version_load_no_warp():
    done = _python("import sys, warpcage, warpcage.cli\n"
                   "heavy = [m for m in ('warp', 'trimesh', 'pymeshlab', 'warpcage.pipeline', 'warpcage.render')"
                   " if m in sys.modules]\n"
                   "assert not heavy, heavy\n"
                   "print(warpcage.__version__)")
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == __import__("warpcage").__version__


def test_public_names_load_on_use():
    done = _python("import warpcage\n"
                   "from warpcage import CageResult, InputError, bind, deform, generate_cage, load_mesh, save_mesh\n"
                   "import warpcage.deform\n"
                   "assert warpcage.deform is deform and callable(deform)\n"
                   "assert issubclass(InputError, ValueError) and warpcage.Binding and warpcage.device.resolve_device\n"
                   "assert set(warpcage.__all__) <= set(dir(warpcage))")
    assert done.returncode == 0, done.stderr


def test_the_api_is_quiet():
    done = _python("import warpcage\n"
                   f"V, F = warpcage.load_mesh({bundled_model()!r})\n"
                   f"result = warpcage.generate_cage(V, F, vertices=60, device={TEST_DEVICE!r})\n"
                   "assert result.report.final_cage")
    assert done.returncode == 0, done.stderr
    assert done.stdout == "" and done.stderr == "", (done.stdout, done.stderr)


def test_warp_started_by_the_user_keeps_its_messages():
    done = _python("import warp as wp\n"
                   "wp.init()\n"
                   "import warpcage.device\n"
                   "warpcage.device.init_warp()\n"
                   "assert wp.config.log_level == wp.LOG_INFO")
    assert done.returncode == 0, done.stderr
    assert "Warp" in done.stdout + done.stderr  # its banner
