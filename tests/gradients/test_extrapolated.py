"""``method="extrapolated"``: repeated Richardson extrapolation with a per-coordinate choice of
level, against the 40-digit reference and side by side with numdifftools' default."""

from __future__ import annotations

import numpy as np
import pytest
from analytic import OFFSETS, coordinate_reference, median_relative_error, translated

from constraint_lab.gradients import METHODS
from constraint_lab.harness.sampling import draw_samples

# Constraints of the relative position of their points (a single point against a plane is
# a function of absolute position: see docs/gradients.md, "Limits").
INTERNAL = [("distance", 2), ("distance", 3), ("angle", 2), ("angle", 3), ("area", 3),
            ("volume", 3), ("dihedral", 3), ("tether", 3), ("triangle_collision", 3),
            ("strain_triangle", 3)]


def _poses(c, d, n, offset):
    s = draw_samples(c, d, n, 2026)
    return translated(s.X, offset), s.params


@pytest.mark.parametrize("name,d", INTERNAL)
def test_flat_at_every_offset(stdlib, name, d):
    """Median within 2e-13 of the exact gradient at 0, 1e4 and 1e6 (Richardson's one level
    reaches 3-9e-13, and only near the origin for numdifftools)."""
    c = stdlib[name]
    for offset in OFFSETS:
        X, params = _poses(c, d, 16, offset)
        err = median_relative_error(c.gradient(X, "extrapolated", **params),
                                    coordinate_reference(c, d, X, params))
        assert err < 2e-13, f"{name} {d}D at {offset:g}: {err:.1e}"


def test_evaluations_are_a_third_of_numdifftools():
    """10 per coordinate: 120 for k = 12, against numdifftools' 30 k + 1 = 361."""
    assert METHODS["extrapolated"].evaluations(4, 3) == 120 <= (30 * 12 + 1) // 3


def test_polynomial_is_exact_to_rounding(stdlib):
    """The volume is cubic: one level removes its only truncation term, and the large steps
    the estimate then picks leave only rounding (numdifftools: 2-3e-15)."""
    c = stdlib["volume"]
    X, params = _poses(c, 3, 32, 0.0)
    err = median_relative_error(c.gradient(X, "extrapolated", **params), coordinate_reference(c, 3, X, params))
    assert err < 3e-15


SIDE_BY_SIDE = [("distance", 3), ("angle", 3), ("volume", 3), ("dihedral", 3), ("triangle_collision", 3)]


@pytest.mark.parametrize("name,d", SIDE_BY_SIDE)
def test_side_by_side_with_numdifftools(stdlib, name, d):
    """On the same poses: within 2x numdifftools' default at the origin and no worse 1e4 and
    1e6 from it, with its evaluations counted (ours: a third)."""
    nd = pytest.importorskip("numdifftools")
    c = stdlib[name]
    k = c.arity * d
    for offset in OFFSETS:
        X, params = _poses(c, d, 8, offset)
        ref = coordinate_reference(c, d, X, params)
        calls = [0]
        theirs = np.empty((len(X), k))
        for i in range(len(X)):
            p = {key: np.asarray(v)[i:i + 1] if np.ndim(v) else v for key, v in params.items()}

            def f(x, p=p):
                calls[0] += 1
                return float(np.asarray(c.evaluate(x.reshape(1, c.arity, d), p)).reshape(-1)[0])

            theirs[i] = nd.Gradient(f)(X[i].reshape(-1))
        ours = c.gradient(X, "extrapolated", **params)
        e_ours = median_relative_error(ours, ref)
        e_nd = median_relative_error(theirs.reshape(ours.shape), ref)
        allowed = 2 * e_nd if offset == 0 else e_nd
        assert e_ours <= allowed, f"{name} at {offset:g}: ours {e_ours:.1e}, numdifftools {e_nd:.1e}"
        assert 3 * METHODS["extrapolated"].evaluations(c.arity, d) <= calls[0] / len(X)
