"""The generated Warp modules compile for CUDA, on a machine without a GPU.

No machine here has a CUDA device, so the CUDA launches are not run (``needs_cuda`` in
``test_warp_backend.py``); that the same module source compiles for CUDA is checked
(:mod:`warp_cuda`: Warp's bundled NVRTC, to PTX).  Program modules are CPU-only (a team of
host threads) and are not compiled for CUDA.
"""

from __future__ import annotations

import pytest

import constraint_lab as cl

wp = pytest.importorskip("warp")
from warp_cuda import cuda_kernel_names, nvrtc_arch  # noqa: E402  (needs warp)

from constraint_lab.gradients import EXACT_METHOD  # noqa: E402
from constraint_lab.solver import warp_backend  # noqa: E402
from constraint_lab.solver.warp_backend import FD_KERNELS  # noqa: E402

ARCH = nvrtc_arch()
pytestmark = pytest.mark.skipif(ARCH is None, reason="this Warp has no NVRTC to compile for CUDA")

STDLIB = cl.load(plugins_dir=False, entry_points=False)
CASES = [(name, d) for name, c in sorted(STDLIB.items()) for d in c.dims]


@pytest.mark.parametrize("name, d", CASES, ids=[f"{n}-{d}d" for n, d in CASES])
def test_every_constraint_module_compiles_for_cuda(name, d):
    """Each standard constraint in each of its dimensions: every method's block and walk
    kernel and the residual kernels are in the PTX (about 2 s a module, once per machine)."""
    module = warp_backend.constraint_module(STDLIB[name], d)
    kernels = cuda_kernel_names(module.__name__, ARCH)
    methods = [*FD_KERNELS, EXACT_METHOD]
    expected = {f"{kind}_{m}" for kind in ("block", "walk") for m in methods} | {"violation", "violation_walk"}
    assert expected <= kernels, sorted(expected - kernels)


def test_the_steps_module_compiles_for_cuda():
    module = warp_backend.load_source(warp_backend.STEP_SOURCE, "steps")
    kernels = {k.key.split(".")[-1] for k in vars(module).values() if isinstance(k, wp.Kernel)}
    assert kernels and kernels <= cuda_kernel_names(module.__name__, ARCH)
