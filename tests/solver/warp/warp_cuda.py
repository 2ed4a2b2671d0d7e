"""Compiling generated Warp modules for CUDA on a machine without a GPU (the tests' helper).

Warp bundles NVRTC: ``wp.compile_aot_module`` compiles a module to PTX for an architecture
without a CUDA driver.  The launches cannot run here; the compile can, so a construct that
Warp's CPU path accepts and its CUDA path (or NVRTC) rejects fails in CI, not on a user's GPU.
"""

from __future__ import annotations

import warp as wp

from constraint_lab.solver.warp import WarpBackend

FORWARD_SUFFIX = "_cuda_kernel_forward"


def nvrtc_arch() -> int | None:
    """An architecture Warp's bundled NVRTC compiles for (the oldest from sm_75), or None
    without NVRTC (a Warp built without CUDA)."""
    WarpBackend.check_device("cpu")  # wp.init(), quietly
    runtime = getattr(wp._src.context, "runtime", None)  # Warp 1.x; no public accessor
    archs = sorted(getattr(runtime, "nvrtc_supported_archs", None) or ())
    return next((a for a in archs if a >= 75), archs[-1] if archs else None)


def cuda_kernel_names(module_name: str, arch: int) -> set[str]:
    """The kernels of the Warp module ``module_name`` (a kernel's own, ``kernel.module.name``,
    or an imported Python module's) compiled to PTX for ``arch``
    (each forward PTX entry point ``<kernel>_<hash>_cuda_kernel_forward`` by its kernel's name).  Into
    Warp's kernel cache, as a GPU user's first run would: compiled once per machine."""
    paths = wp.compile_aot_module(module_name, arch=arch, use_ptx=True)
    ptx = [p for p in map(str, paths) if p.endswith(".ptx")]
    assert ptx, paths
    names = set()
    with open(ptx[0]) as fh:
        for line in fh:
            if ".entry" in line:  # <kernel>_<hash>_cuda_kernel_forward (and _backward: a user's module)
                entry = line.split(".entry", 1)[1].strip().split("(")[0]
                if entry.endswith(FORWARD_SUFFIX):
                    names.add(entry[: -len(FORWARD_SUFFIX)].rsplit("_", 1)[0])
    return names
