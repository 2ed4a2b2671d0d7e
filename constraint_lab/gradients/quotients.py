"""How each finite-difference method turns its stacked evaluations into a gradient.

:func:`constraint_lab.gradients.finite.value_and_gradient` evaluates the error function once
on a stack: the unperturbed configuration (when the method needs it, or the value was asked
for), then, for each stencil offset ``o`` of the method (:mod:`.methods`) and each coordinate
``j``, the configuration with ``x_j += o*h``.  A method's *combine* function receives

* ``f0`` -- ``(*batch, rows)``, the unperturbed values, or None when they were not evaluated;
* ``fv`` -- ``(len(offsets), k, *batch, rows)``, the perturbed values;
* ``taken`` -- ``(len(offsets), k, *batch)``, the steps actually taken, ``(x + o*h) - x``
  (exact in floating point), or None for complex offsets;
* ``h`` -- ``(*batch,)``, the absolute step;

and returns ``(value or None, D)`` with ``D`` the ``(k, *batch, rows)`` difference quotients.
A new method is one function here plus one entry in :data:`.methods.METHODS`.
"""

from __future__ import annotations

import numpy as np

from .steps import EPS

NOISE_ULPS = 4.0
"""A difference ``f1 - f0`` within this many ulps of ``f1`` is rounding, not slope."""


def quotient(f1: np.ndarray, f0: np.ndarray, step: np.ndarray) -> np.ndarray:
    """``(f1 - f0) / step``, with 0 where the difference is rounding noise.

    At a kink the slope is undefined and the two sides cancel: ``|a - b|`` at coincident
    points gives central differences of ``1e-22`` over a step of ``1e-5``.  Left as it is, that
    noise is a gradient of ``1e-17`` and the XPBD step ``C / |grad C|^2`` throws the points
    ``1e10`` away; as 0 it is a zero gradient, which the solver skips.  A difference that small
    carries no information about the slope anyway.
    """
    num = f1 - f0
    D = num / step[..., None]
    np.abs(num, out=num)  # in place: this runs in every solver sweep (docs/performance.md)
    floor = np.abs(f1)
    floor *= NOISE_ULPS * EPS
    np.copyto(D, 0.0, where=num <= floor)
    if not step.all():  # no step taken (below the coordinate resolution): stays NaN, reported
        D[step == 0] = np.nan
    return D


def forward(f0, fv, taken, h):
    """``(f(x + h) - f(x)) / h``."""
    return f0, quotient(fv[0], f0, taken[0])


def central(f0, fv, taken, h):
    """``(f(x + h) - f(x - h)) / 2h``."""
    return f0, quotient(fv[0], fv[1], taken[0] - taken[1])


def richardson(f0, fv, taken, h):
    """``(4 D(h/2) - D(h)) / 3`` on central quotients ``D``: cancels their ``h^2`` term."""
    D = quotient(fv[0], fv[1], taken[0] - taken[1])
    half = quotient(fv[2], fv[3], taken[2] - taken[3])
    return f0, (4.0 * half - D) / 3.0


def complex_step(f0, fv, taken, h):
    """``Im f(x + ih) / h``; and ``Re f(x + ih) = f(x) + O(h^2)``, which with ``h ~ 1e-20`` is
    ``f(x)`` to the last bit, so the value costs nothing."""
    return fv[0, 0].real, fv[0].imag / h[..., None]
