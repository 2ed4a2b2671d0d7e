"""The conditioning probe: a constraint that loses digits far from the origin is flagged,
naming it, the growth and the remedy; the standard library (written in differences) is not."""

from __future__ import annotations

import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.harness import diagnostics
from constraint_lab.harness.reference import compute_reference
from constraint_lab.harness.sampling import draw_samples


def _bending_sample(rng, n, d):
    """Four points of a hinge stencil and Bergou's Q = K K^T, K's entries summing to 0 (so the
    energy is translation invariant in exact arithmetic)."""
    X = rng.normal(size=(n, 4, d))
    K = rng.normal(size=(n, 4))
    K -= K.mean(axis=1, keepdims=True)
    return X, {"Q": K[:, :, None] * K[:, None, :]}


def _energy(points, Q, rel):
    return 0.5 * sum(Q[..., i, j] * ops.dot(points[i] - rel, points[j] - rel) for i in range(4) for j in range(4))


@cl.constraint(arity=4, dims=(3,), sampler=_bending_sample)
def bending_expanded(a, b, c, d, Q: (4, 4)):
    """Bergou/Bender isometric bending written his way: sum_ij Q_ij x_i . x_j."""
    return _energy((a, b, c, d), Q, 0.0)


@cl.constraint(arity=4, dims=(3,), sampler=_bending_sample)
def bending_differences(a, b, c, d, Q: (4, 4)):
    """The same energy in coordinate differences: sum_ij Q_ij (x_i - a) . (x_j - a)."""
    return _energy((a, b, c, d), Q, a)


def _probe(c, d):
    s = draw_samples(c, d, 16, 0)
    return diagnostics.translation_warnings(c, s.X, s.params, compute_reference(c, d, s.X, s.params))


def test_expanded_form_is_flagged_with_the_remedy():
    (warning,) = _probe(bending_expanded, 3)
    assert warning.startswith("conditioning: constraint 'bending_expanded' loses digits")
    assert "grows" in warning and "write C in coordinate differences such as b - a" in warning
    growth = float(warning.split("grows ")[1].split("x")[0])
    assert growth > 1e4  # central: ~1e-11 at the origin, ~1e-2 moved 1e4 length scales


def test_the_same_energy_in_differences_is_not():
    assert _probe(bending_differences, 3) == []


@pytest.mark.parametrize(
    "name", ["distance", "angle", "area", "volume", "dihedral", "tether", "triangle_collision", "strain_triangle"]
)
def test_standard_library_is_not_flagged(stdlib, name):
    c = stdlib[name]
    for d in c.dims:
        assert _probe(c, d) == [], f"{name} {d}D"


def test_report_carries_the_warning():
    from constraint_lab.harness import report_entry

    e = report_entry(bending_expanded, 3, samples=16, seed=0)
    assert any(w.startswith("conditioning: constraint 'bending_expanded'") for w in e["warnings"])


def test_adaptive_order_is_not_judged():
    """The extrapolated method chooses its level per coordinate: an observed order far from
    its highest (10) is no warning; the same for a fixed-order method is."""
    entry = {"available": True, "nonfinite": 0, "order": 4.0, "expected_order": 10}
    assert diagnostics.method_warnings({"extrapolated": entry}, 16) == []
    assert diagnostics.method_warnings({"central": dict(entry, expected_order=2)}, 16)
