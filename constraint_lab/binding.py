"""Bind the constraint's upper-layer methods to the layers that do their work.

``Constraint.gradient``, ``.symbolic``, ``.nonanalytic`` and ``.codegen`` call delegates
(:mod:`constraint_lab.authoring.delegates`) because ``authoring`` may not import ``gradients``
or ``codegen``, which sit above it.  This module sits at the top of the library, beside the
package's ``__init__`` (which calls :func:`bind_delegates` on ``import constraint_lab``), and
may import every layer: it is the one place that knows who implements what.  The sympy
layers (the trace, codegen) are imported on first use, not here, so ``import constraint_lab``
stays free of sympy.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from .authoring import delegates
from .gradients import DEFAULT_METHOD, gradient
from .gradients.finite import nonanalytic_ops

if TYPE_CHECKING:
    from .authoring.constraint import Constraint


def _gradient(
    c: "Constraint", X: np.ndarray, params: Mapping[str, Any], method: str | None, step: float | None
) -> tuple[str, np.ndarray]:
    method = DEFAULT_METHOD if method is None else method
    return method, gradient(c, X, params, method=method, step=step)


def _symbolic(c: "Constraint", d: int) -> Any:
    from .gradients.symbolic import traced  # sympy loads with the first trace

    return traced(c, d)


def _codegen(c: "Constraint", lang: str, dim: int | None, function: str | None = None) -> str:
    from .codegen import generate  # the printers import sympy

    return generate(c, lang, dim, function=function)


def bind_delegates() -> None:
    """Give every :data:`~constraint_lab.authoring.delegates.DELEGATES` entry its function."""
    delegates.GRADIENT.bind(_gradient)
    delegates.SYMBOLIC.bind(_symbolic)
    delegates.NONANALYTIC.bind(nonanalytic_ops)
    delegates.CODEGEN.bind(_codegen)
