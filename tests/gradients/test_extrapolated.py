"""``method="extrapolated"``: repeated Richardson extrapolation with a per-coordinate choice of
level, against the 40-digit reference (side by side with numdifftools: test_numdifftools.py)."""

from __future__ import annotations

import pytest
from analytic import OFFSETS, coordinate_reference, median_relative_error, translated

from constraint_lab.gradients import METHODS
from constraint_lab.harness.sampling import draw_samples

# Constraints of the relative position of their points (a single point against a plane is
# a function of absolute position: see docs/gradients.md, "Limits").
INTERNAL = [
    ("distance", 2),
    ("distance", 3),
    ("angle", 2),
    ("angle", 3),
    ("area", 3),
    ("volume", 3),
    ("dihedral", 3),
    ("tether", 3),
    ("triangle_collision", 3),
    ("strain_triangle", 3),
]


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
        err = median_relative_error(c.gradient(X, "extrapolated", **params), coordinate_reference(c, d, X, params))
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
