"""Step rules for finite differences.

The default relative step of each method is in its entry of :data:`.methods.METHODS`
(with the truncation/rounding balance that gives it).

The step is *relative*: it is multiplied by the configuration's own length scale
(:func:`~constraint_lab.scale.length_scale`, the RMS distance of the points from their centroid), so a
configuration a million units from the origin is differentiated exactly as well as one at the
origin, and one in millimetres as well as one in kilometres.
"""

from __future__ import annotations

import numpy as np

from ..scale import length_scale, length_scale_of_points

EPS = float(np.finfo(np.float64).eps)


def relative_step(default: float, step: float | None = None) -> float:
    """The relative step: the method's ``default``, or ``step`` after checking it."""
    try:
        rel = default if step is None else float(step)
    except (TypeError, ValueError):
        rel = float("nan")
    if not np.isfinite(rel) or rel <= 0:
        raise ValueError(f"step must be a positive finite number, got {step!r}")
    return rel


__all__ = ["EPS", "length_scale", "length_scale_of_points", "relative_step"]
