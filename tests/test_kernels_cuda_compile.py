"""Every kernel module compiles for CUDA (sm_90, the H100) through NVRTC, without a GPU.

CI has no GPU, so kernels never run on CUDA there; compiling them ahead of time still catches code
that only the CUDA code generator rejects. New files in ``warpcage.kernels`` are found by pkgutil.
"""

from __future__ import annotations

import importlib
import pkgutil

import pytest
import warp as wp

import warpcage.kernels

ARCH = 90  # the H100

KERNEL_MODULES = sorted(info.name for info in pkgutil.iter_modules(warpcage.kernels.__path__))


def test_kernel_modules_are_found():
    assert {"intersect", "offset", "winding"} <= set(KERNEL_MODULES)


@pytest.mark.parametrize("name", KERNEL_MODULES)
def test_kernel_module_compiles_for_cuda(name, tmp_path):
    if ARCH not in wp.get_cuda_supported_archs():
        pytest.skip(f"NVRTC cannot compile for sm_{ARCH} here (this Warp build has no CUDA support)")
    module = importlib.import_module(f"{warpcage.kernels.__name__}.{name}")
    kernels = [v for v in vars(module).values() if isinstance(v, wp.Kernel) and v.module.name == module.__name__]
    if not kernels:
        pytest.skip(f"{name} holds no kernel (its structs and functions compile with the modules that use them)")
    artifacts = wp.compile_aot_module(module, arch=ARCH, use_ptx=True, module_dir=tmp_path)
    assert artifacts and all(path.is_file() and path.stat().st_size > 0 for path in artifacts)
    assert all(path.suffix == ".ptx" for path in artifacts)
