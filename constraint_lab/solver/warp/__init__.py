"""The Warp backend: the traced error function as compiled kernels, on the CPU or CUDA.

``cl.Solver(scene, backend="warp", device=None)`` (``pip install 'constraint-lab[warp]'``).
One concept per module, in the order a solver uses them:

==============  ==================================================================================
``runtime``     importing Warp quietly, checking the device, Warp's native stderr lines
``cache``       generated sources and Warp's kernel cache: loading, compiler flags, damaged entries
``kinds``       a constraint type in one dimension: its trace as ``@wp.func`` s, its types, structs
``device``      the per-instance math as Warp code (length scale, quotient, FD, XPBD update, ...)
``lanes``       the CPU walks' SIMD lanes, translated from ``device``'s source
``team``        the CPU team's barrier, native code (``native/barrier.h``)
``steps``       prediction, velocities, Jacobi's gather, per coordinate
``programs``    the kernels: a plan's program, CUDA's block and residual kernels
``plan``        the launch plan: which strategy runs the solver plan, on how many threads
``backend``     ``WarpBackend``: device arrays, recorded launches, the backend seam
==============  ==================================================================================

docs/backends.md describes the design and docs/performance.md its figures.
"""

from .backend import WarpBackend

__all__ = ["WarpBackend"]
