"""Gradients of error functions: finite differences (:mod:`.finite`, step rules in
:mod:`.steps`) and exact ones traced with sympy (:mod:`.symbolic`)."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .finite import FD_METHODS, value_and_gradient
from .steps import DEFAULT_RELATIVE_STEP, TRUNCATION_ORDER, evaluations, length_scale

METHODS = FD_METHODS + ("symbolic",)

__all__ = [
    "METHODS", "FD_METHODS", "DEFAULT_RELATIVE_STEP", "TRUNCATION_ORDER", "evaluations",
    "gradient", "length_scale", "value_and_gradient",
]


def gradient(c, X: np.ndarray, params: Mapping[str, Any], method: str = "central",
             step: float | None = None) -> np.ndarray:
    """``dC/dX`` shaped ``(..., rows, arity, d)``, unvalidated (see :func:`value_and_gradient`)."""
    return value_and_gradient(c, X, params, method=method, step=step, with_value=False)[1]
