"""Step rules for finite differences.

A difference quotient has two errors: truncation, which grows with the step ``h``, and
rounding, which grows as ``eps / h``.  Balancing them gives the classic optimal steps
(see ``docs/gradients.md``):

============  ==========================  ===============  ======================
method        default relative step       truncation       best attainable error
============  ==========================  ===============  ======================
forward       ``sqrt(eps)``   ~ 1.5e-8     O(h)             ~ sqrt(eps)   ~ 1e-8
central       ``eps**(1/3)``  ~ 6.1e-6     O(h^2)           ~ eps**(2/3)  ~ 4e-11
richardson    ``eps**(1/5)``  ~ 7.4e-4     O(h^4)           ~ eps**(4/5)  ~ 3e-13
complex       ``1e-20``                    O(h^2), no cancellation        ~ eps
============  ==========================  ===============  ======================

The step is *relative*: it is multiplied by the configuration's own length scale
(:func:`length_scale`, the RMS distance of the points from their centroid), so a
configuration a million units from the origin is differentiated exactly as well as one at the
origin, and one in millimetres as well as one in kilometres.
"""

from __future__ import annotations

import numpy as np

EPS = float(np.finfo(np.float64).eps)

DEFAULT_RELATIVE_STEP: dict[str, float] = {
    "forward": EPS ** 0.5,
    "central": EPS ** (1.0 / 3.0),
    "richardson": EPS ** 0.2,
    "complex": 1e-20,
}

TRUNCATION_ORDER: dict[str, int] = {"forward": 1, "central": 2, "richardson": 4, "complex": 2}

EVALUATIONS_PER_COORDINATE: dict[str, int] = {"forward": 1, "central": 2, "richardson": 4, "complex": 1}


def evaluations(method: str, arity: int, d: int) -> int:
    """Error-function evaluations per gradient (forward also evaluates the base point)."""
    k = arity * d
    return EVALUATIONS_PER_COORDINATE[method] * k + (1 if method == "forward" else 0)


def length_scale(X: np.ndarray) -> np.ndarray:
    """RMS distance of each configuration's points from their centroid, shape ``X.shape[:-2]``.

    A single point (or coincident points) has no size of its own; its scale is 1.
    """
    Xr = X.real if np.iscomplexobj(X) else X
    centred = Xr - Xr.mean(axis=-2, keepdims=True)
    scale = np.sqrt(np.mean(np.sum(centred * centred, axis=-1), axis=-1))
    return np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)


def absolute_step(method: str, X: np.ndarray, step: float | None = None) -> np.ndarray:
    """Per-configuration absolute step: relative step times :func:`length_scale`."""
    rel = DEFAULT_RELATIVE_STEP[method] if step is None else float(step)
    if not np.isfinite(rel) or rel <= 0:
        raise ValueError(f"step must be a positive finite number, got {step!r}")
    return rel * length_scale(X)
