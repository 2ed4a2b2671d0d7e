"""Shared scenes and helpers of the Warp backend's tests (``tests/solver/warp``).

No ``from __future__ import annotations`` here: Warp reads the annotations of the probe
kernels below, which name the kind passed in (a closure variable only when evaluated)."""

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab.harness.sampling import draw_samples

wp = pytest.importorskip("warp")
from constraint_lab.solver.warp import WarpBackend  # noqa: E402  (needs warp)
from constraint_lab.solver.warp.kinds import vector  # noqa: E402

STDLIB = cl.load(plugins_dir=False, entry_points=False)
WARP_METHODS = list(WarpBackend.GRADIENTS)  # every method of the table the backend has
SWEEPS = 15
TOLERANCE = 1e-9  # max position difference after SWEEPS sweeps, relative to the scene's size
FORWARD_TOLERANCE = 3 * np.finfo(float).eps ** 0.5
"""Forward differences carry the O(sqrt(eps)) rounding noise of the value itself: the two
backends evaluate C with differently rounded formulas (the user's numpy code, the traced
expression), so their forward gradients differ by ~sqrt(eps) relative, and so do the
corrections (docs/backends.md).  Central, Richardson, extrapolated and the exact gradient
meet 1e-9."""
INSTANCES = 6

# every standard constraint in its last declared dim, distance in 2D too, and box in 2D (two
# rows: the smallest dense block solve)
CASES = [(c, c.dims[-1]) for c in STDLIB.values()] + [(STDLIB["distance"], 2), (STDLIB["box"], 2)]

_skip_without_cuda = pytest.mark.skipif(
    not any(d.is_cuda for d in wp.get_devices()), reason="no CUDA device (the same kernels run on the CPU device)"
)


def case_id(case) -> str:
    return f"{case[0].name}-{case[1]}d"


def needs_cuda(test):
    """Marked ``cuda`` (select with ``-m cuda``) and skipped without a CUDA device."""
    return pytest.mark.cuda(_skip_without_cuda(test))


def build_scene(c: cl.Constraint, d: int, seed: int = 3, instances: int = INSTANCES) -> cl.Scene:
    """``instances`` sampled configurations of ``c`` on their own particles (the sampler's
    params), plus as many instances linking neighbouring configurations (sharing particles, so
    the colored scheme has more than one color and Jacobi more than one instance per
    particle), at the harness's perturbed poses; random masses, one pin."""
    s = draw_samples(c, d, instances, seed)
    a = c.arity
    rest = s.rest.reshape(-1, d)
    rng = np.random.default_rng(seed)
    inv_mass = rng.uniform(0.5, 2.0, len(rest))
    inv_mass[0] = 0.0
    scene = cl.Scene(rest, inv_mass=inv_mass)
    own = np.arange(instances * a).reshape(instances, a)
    params = {k: np.asarray(v) for k, v in s.params.items()}
    scene.add(c, own, compliance=np.where(np.arange(instances) % 2, 1e-3, 0.0), **params)
    if a > 1:
        links = np.concatenate([own[:-1, : a - 1], own[1:, :1]], axis=1)  # share particles
        given = {k: params[k][: instances - 1] for k in s.given if np.ndim(params[k])}
        scene.add(c, links, compliance=1e-4, **given)
    scene.positions[...] = s.X.reshape(-1, d)
    return scene


def size_of(scene: cl.Scene) -> float:
    x = scene.positions
    return float(np.max(np.ptp(x, axis=0))) or 1.0


def in_kernel(fn, kind, X: np.ndarray, prm: np.ndarray, out_length: int, *args) -> np.ndarray:
    """``out[i] = fn(x[i], p[i], *args)`` per configuration, in a kernel of the test's own: a
    ``@wp.func`` of the device math on one configuration ``x`` and its params ``p`` (one row
    per instance, in declared order, as the backend packs them); ``args`` scalars."""
    n = X.shape[0]
    Out = vector(out_length, wp.float64)
    if len(args) == 0:

        @wp.kernel(module="unique")
        def probe0(x: wp.array(dtype=kind.Vx), p: wp.array(dtype=kind.Vp), out: wp.array(dtype=Out)):
            i = wp.tid()
            out[i] = Out(fn(x[i], p[i]))

        kernel, extra = probe0, []
    else:

        @wp.kernel(module="unique")
        def probe1(x: wp.array(dtype=kind.Vx), p: wp.array(dtype=kind.Vp), rel: wp.float64, out: wp.array(dtype=Out)):
            i = wp.tid()
            out[i] = Out(fn(x[i], p[i], rel))

        kernel, extra = probe1, [float(args[0])]
    out = wp.zeros(n, dtype=Out, device="cpu")
    inputs = [wp.array(X.reshape(n, -1), dtype=kind.Vx, device="cpu"), wp.array(prm, dtype=kind.Vp, device="cpu")]
    wp.launch(kernel, dim=n, device="cpu", inputs=[*inputs, *extra, out])
    return out.numpy().reshape(n, -1)
