"""The Warp backend's kernels compile for CUDA, on a machine without a GPU.

No machine here has a CUDA device, so the CUDA launches are not run (``needs_cuda`` in
``test_backend.py``); that the same kernels compile for CUDA is checked (:mod:`warp_cuda`:
Warp's bundled NVRTC, to PTX): the kernels a CUDA solver launches -- the block kernel of every
method, the residual kernel, the program that walks a serial batch on one device thread, and
the steps -- for every standard constraint in each of its dimensions.  The SIMD lanes' snippet
is host code (a no-op under ``__CUDA_ARCH__``), so the programs compile with it.
"""

from __future__ import annotations

import pytest

import constraint_lab as cl

wp = pytest.importorskip("warp")
pytestmark = pytest.mark.xdist_group("warp")
from warp_cuda import cuda_kernel_names, nvrtc_arch  # noqa: E402  (needs warp)

from constraint_lab.gradients import EXACT_METHOD  # noqa: E402
from constraint_lab.solver.warp.device import device_methods  # noqa: E402
from constraint_lab.solver.warp.kinds import kind_of  # noqa: E402
from constraint_lab.solver.warp.programs import block_kernel, program_kernel, residual_kernel  # noqa: E402
from constraint_lab.solver.warp.steps import step_kernels  # noqa: E402

ARCH = nvrtc_arch()
pytestmark = [pytestmark, pytest.mark.skipif(ARCH is None, reason="this Warp has no NVRTC to compile for CUDA")]

STDLIB = cl.load(plugins_dir=False, entry_points=False)
CASES = [(name, d) for name, c in sorted(STDLIB.items()) for d in c.dims]


def compiles(kernel) -> bool:
    return kernel.key in cuda_kernel_names(kernel.module.name, ARCH)


@pytest.mark.parametrize("name, d", CASES, ids=[f"{n}-{d}d" for n, d in CASES])
def test_every_constraints_cuda_kernels_compile(name, d):
    """Each standard constraint in each of its dimensions: the block kernel of every method
    and the residual kernel (about 1 s each, once per machine)."""
    kind = kind_of(STDLIB[name], d)
    for method in (*device_methods(), EXACT_METHOD):
        assert compiles(block_kernel(kind, method)), method
    assert compiles(residual_kernel(kind))


@pytest.mark.parametrize("lanes", [True, False])
def test_a_program_compiles_for_cuda(lanes):
    """The program that walks a serial batch on one device thread, lanes and barrier included
    (host code, compiled out), for two constraint types in a chain."""
    kinds = (kind_of(STDLIB["distance"], 3), kind_of(STDLIB["tether"], 3))
    assert compiles(program_kernel(kinds, "central", lanes))


def test_the_steps_compile_for_cuda():
    steps = step_kernels(wp.float64)
    for kernel in vars(steps).values():
        assert compiles(kernel), kernel.key
