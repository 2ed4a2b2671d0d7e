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

from ..ops import dot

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
    return length_scale_of_points(np.moveaxis(X, -2, 0))


def length_scale_of_points(points) -> np.ndarray:
    """:func:`length_scale` from the points stacked first, ``(arity, ..., d)`` (the layout the
    finite differences work in).

    The solver calls this for every color of every sweep on a few thousand instances, where
    numpy's per-call cost is what counts: components are summed explicitly (``ops.dot``),
    and two points -- distance-like constraints, the most common -- take the closed form
    ``|a - b| / 2``.
    """
    P = np.asarray(points)
    if np.iscomplexobj(P):
        P = P.real
    if P.shape[0] == 2:
        diff = P[0] - P[1]
        scale = np.sqrt(dot(diff, diff))
        scale *= 0.5
    else:
        mean = P.mean(axis=0)
        sq = 0.0
        for p in P:
            centred = p - mean
            sq = sq + dot(centred, centred)
        scale = np.sqrt(np.asarray(sq, dtype=float) / P.shape[0])
    good = (scale > 0) & (scale < np.inf)  # not single or coincident points, not NaN input
    if not good.all():
        scale = np.where(good, scale, 1.0)
    return scale


def relative_step(method: str, step: float | None = None) -> float:
    """The relative step: the method's default, or ``step`` after checking it."""
    try:
        rel = DEFAULT_RELATIVE_STEP[method] if step is None else float(step)
    except (TypeError, ValueError):
        rel = float("nan")
    if not np.isfinite(rel) or rel <= 0:
        raise ValueError(f"step must be a positive finite number, got {step!r}")
    return rel
