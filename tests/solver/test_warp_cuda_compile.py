"""The generated Warp modules compile for CUDA, on a machine without a GPU.

No machine here has a CUDA device, so the CUDA launches are not run (``needs_cuda`` in
``test_warp_backend.py``).  What can be checked is that the same module source compiles for
CUDA: Warp bundles NVRTC, and ``wp.compile_aot_module`` compiles a module to PTX for a given
architecture without a driver.  A construct that Warp's CPU code generator accepts but its
CUDA one does not (or that NVRTC rejects) fails here, not on a user's GPU.  Program modules
are CPU-only (a team of host threads) and are not compiled for CUDA.
"""

from __future__ import annotations

import pytest

import constraint_lab as cl

wp = pytest.importorskip("warp")
from constraint_lab.solver import warp_backend  # noqa: E402  (needs warp)
from constraint_lab.gradients import EXACT_METHOD  # noqa: E402
from constraint_lab.solver.warp_backend import FD_KERNELS  # noqa: E402


def _nvrtc_arch() -> int | None:
    """An architecture Warp's bundled NVRTC compiles for (the oldest at or above 7.5), or
    None without NVRTC (a Warp built without CUDA)."""
    warp_backend.WarpBackend.check_device("cpu")  # wp.init(), quietly
    runtime = getattr(wp._src.context, "runtime", None)  # Warp 1.x; no public accessor
    archs = sorted(getattr(runtime, "nvrtc_supported_archs", None) or ())
    return next((a for a in archs if a >= 75), archs[-1] if archs else None)


ARCH = _nvrtc_arch()
pytestmark = pytest.mark.skipif(ARCH is None, reason="this Warp has no NVRTC to compile for CUDA")

STDLIB = cl.load(plugins_dir=False, entry_points=False)
CASES = [(name, d) for name, c in sorted(STDLIB.items()) for d in c.dims]


def _entry_names(module) -> set[str]:
    """The kernels of ``module`` compiled to PTX for ``ARCH`` (each PTX entry point
    ``<kernel>_<hash>_cuda_kernel_forward`` by its kernel's name).  Into Warp's kernel cache,
    as a GPU user's first run would: compiled once per machine (about 2 s a module)."""
    paths = wp.compile_aot_module(module.__name__, arch=ARCH, use_ptx=True)
    ptx = [p for p in map(str, paths) if p.endswith(".ptx")]
    assert ptx, paths
    names = set()
    with open(ptx[0]) as fh:
        for line in fh:
            if ".entry" in line:
                entry = line.split(".entry", 1)[1].strip().split("(")[0]
                assert entry.endswith("_cuda_kernel_forward"), entry
                names.add(entry[: -len("_cuda_kernel_forward")].rsplit("_", 1)[0])
    return names


@pytest.mark.parametrize("name, d", CASES, ids=[f"{n}-{d}d" for n, d in CASES])
def test_every_constraint_module_compiles_for_cuda(name, d):
    """Each standard constraint in each of its dimensions: every method's block and walk
    kernel and the residual kernels are in the PTX."""
    module = warp_backend.constraint_module(STDLIB[name], d)
    entries = _entry_names(module)
    methods = [*FD_KERNELS, EXACT_METHOD]
    expected = {f"{kind}_{m}" for kind in ("block", "walk") for m in methods} | {"violation", "violation_walk"}
    assert expected <= entries, sorted(expected - entries)


def test_the_steps_module_compiles_for_cuda():
    module = warp_backend.load_source(warp_backend.STEP_SOURCE, "steps")
    kernels = {k.key.split(".")[-1] for k in vars(module).values() if isinstance(k, wp.Kernel)}
    assert kernels and kernels <= _entry_names(module)
