"""Gradients of error functions: the method table (:mod:`.methods`), finite differences
(:mod:`.finite`, quotients in :mod:`.quotients`, step rules in :mod:`.steps`) and exact ones
traced with sympy (:mod:`.symbolic`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .finite import value_and_gradient
from .methods import DEFAULT_METHOD, EXACT_METHOD, METHODS, REFERENCE_CANDIDATES, Method, MethodTable
from .steps import length_scale

__all__ = [
    "DEFAULT_METHOD",
    "EXACT_METHOD",
    "METHODS",
    "Method",
    "MethodTable",
    "REFERENCE_CANDIDATES",
    "gradient",
    "length_scale",
    "value_and_gradient",
]


def gradient(
    c, X: np.ndarray, params: Mapping[str, Any], method: str = DEFAULT_METHOD, step: float | None = None
) -> np.ndarray:
    """``dC/dX`` shaped ``(..., rows, arity, d)``, unvalidated (see :func:`value_and_gradient`)."""
    return value_and_gradient(c, X, params, method=method, step=step, with_value=False)[1]
