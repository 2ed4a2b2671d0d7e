"""The length scale of a configuration: the size its points span.

Finite-difference steps are relative to it (``gradients/steps.py``), solving a param from a
pose starts from it (``authoring/params.py``), and the harness perturbs and measures poses in
it.  It is a module of its own, on the layer of ``ops``, because all of those layers need the
one definition and the lowest of them, ``authoring``, may not import ``gradients``.
"""

from __future__ import annotations

import numpy as np

from .ops import dot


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
        # relative to the first point: differences of nearby coordinates are exact, so
        # coincident points have exactly zero spread (a rounded centroid of three equal
        # numbers is not always that number, and the ulp-sized "scale" left over made a step
        # below the coordinates' resolution) and far from the origin nothing is lost
        rel = P - P[0]
        mean = rel.mean(axis=0)
        sq = 0.0
        for p in rel:
            centred = p - mean
            sq = sq + dot(centred, centred)
        scale = np.sqrt(np.asarray(sq, dtype=float) / P.shape[0])
    good = (scale > 0) & (scale < np.inf)  # not single or coincident points, not NaN input
    if not good.all():
        scale = np.where(good, scale, 1.0)
    return scale
