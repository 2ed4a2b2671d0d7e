"""harness/diagnostics.py, one check at a time on inputs built by hand, against the module's
docstrings: the forward/backward disagreement formula, complex step against central where a
method could not run, the conditioning probe's two thresholds, and the sentences of the
reference and singular-probe warnings."""

from __future__ import annotations

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.harness import diagnostics as D


def test_disagreement_is_relative_to_the_mean_size_and_zero_where_undefined():
    fwd = np.array([[2.0, 0.0], [0.0, 0.0], [3.0, 4.0]])
    bwd = np.array([[0.0, 2.0], [0.0, 0.0], [3.0, 4.0]])
    # ||f - b|| / (0.5 (||f|| + ||b||)): 2 sqrt(2) / 2; 0/0 -> 0; equal -> 0
    np.testing.assert_allclose(D._disagreement(fwd, bwd), [np.sqrt(2.0), 0.0, 0.0], rtol=1e-15)
    big = D._disagreement(np.array([[10.0, 0.0]]), np.array([[6.0, 0.0]]))
    assert big[0] == pytest.approx(4.0 / 8.0)


def test_complex_step_that_could_not_run_is_not_compared():
    @cl.constraint(arity=2)
    def plain(a, b):
        return ops.norm(a - b)

    G = np.ones((3, 1, 2, 2))
    assert D.complex_warnings(plain, {"central": G, "complex": None}) == []
    assert D.complex_warnings(plain, {"central": None, "complex": G}) == []
    out = D.complex_warnings(plain, {"central": G, "complex": 2 * G})
    assert len(out) == 1 and out[0].startswith("complex step inconsistent with central differences")
    assert "at 3 of 3 poses" in out[0]


class _Ref:
    """A reference stand-in for the conditioning probe: its gradient's shape is all it reads."""

    def __init__(self, n: int):
        self.grad = np.ones((n, 1, 2, 2))

    def evaluate(self, c, X, params):
        return np.ones((len(X), 1, 2, 2))


@cl.constraint(arity=2)
def _span(a, b):
    return ops.norm(a - b)


def _probe(monkeypatch, near: float, far: float, arity_constraint=_span):
    errors = iter([np.array([near]), np.array([far])])
    monkeypatch.setattr(D, "relative_errors", lambda g, ref: next(errors))
    X = np.array([[[0.0, 0.0], [1.0, 0.5]]])
    return D.translation_warnings(arity_constraint, X, {}, _Ref(1))


def test_the_conditioning_probe_warns_above_both_thresholds_only(monkeypatch):
    e0 = 2.0**-30
    assert D.GROWTH_LIMIT == 100.0 and D.TRANSLATION_FLOOR == 1e-9
    assert _probe(monkeypatch, e0, 100.0 * e0) == []  # growth exactly the limit: no warning
    out = _probe(monkeypatch, e0, 101.0 * e0)
    assert len(out) == 1 and out[0].startswith("conditioning: constraint '_span' loses digits far from the origin")
    assert "grows 1.0e+02x" in out[0]
    assert _probe(monkeypatch, 1e-14, 1e-9) == []  # growth 1e5, but to exactly the floor: rounding
    assert len(_probe(monkeypatch, 1e-14, 2e-9)) == 1
    assert _probe(monkeypatch, 1e-16, 5e-10) == []  # grows, but stays below the floor
    assert _probe(monkeypatch, 5e-7, 1e-6) == []  # above the floor, but grows only 2x
    out = _probe(monkeypatch, 0.0, 1e-6)  # exact near the origin: growth against 1e-16
    assert len(out) == 1 and "grows 1.0e+10x" in out[0]


def test_the_conditioning_probe_skips_a_single_point(monkeypatch):
    @cl.constraint(arity=1)
    def height(p):
        return p[..., 1]

    errors = iter([np.array([1e-12]), np.array([1e-6])])
    monkeypatch.setattr(D, "relative_errors", lambda g, ref: next(errors))
    assert D.translation_warnings(height, np.zeros((1, 1, 2)), {}, _Ref(1)) == []
    # two points, or three, with the same numbers: the probe runs
    assert len(_probe(monkeypatch, 1e-12, 1e-6)) == 1

    @cl.constraint(arity=3)
    def spread(a, b, c):
        return ops.norm(a - b) + ops.norm(c - b)

    errors = iter([np.array([1e-12]), np.array([1e-6])])
    monkeypatch.setattr(D, "relative_errors", lambda g, ref: next(errors))
    X3 = np.array([[[0.0, 0.0], [1.0, 0.5], [2.0, -1.0]]])
    assert len(D.translation_warnings(spread, X3, {}, _Ref(1))) == 1


class _FDRef:
    def __init__(self, grad):
        self.grad, self.symbolic, self.reason, self.label = grad, None, "np.sqrt rejects symbols", "complex step (FD)"


def test_the_reference_warning_counts_poses_not_coordinates():
    grad = np.ones((5, 1, 2, 3))
    grad[2, 0, 1, 1] = np.nan
    out = D.reference_warnings(_FDRef(grad))
    assert (
        out[0]
        == "non-finite values: the reference gradient is NaN or inf at 1 of 5 sampled poses (excluded from the statistics)"
    )
    assert out[1] == "not traceable: np.sqrt rejects symbols; the reference is complex step (FD)"


def _probe_entry(central, nonfinite, formula_singular=False):
    return {
        "coincident": {
            "formula_singular": formula_singular,
            "samples": 8,
            "nonfinite": nonfinite,
            "gradient": {"central": {"median_error": central}},
        }
    }


def test_a_singular_probe_warns_on_non_finite_values_or_a_large_central_error():
    small, large = 1e-9, 2 * D.PROBE_TOLERANCE
    assert D.probe_warnings(_probe_entry(small, {"forward": 0})) == []
    out = D.probe_warnings(_probe_entry(small, {"forward": 2, "central": 0}))
    assert out == [
        "singular configurations (coincident probes): central median error 1.0e-09; "
        "non-finite forward 2/8 although the exact gradient is defined at the singular pose itself"
    ]
    out = D.probe_warnings(_probe_entry(large, {"forward": 0}))
    assert out == [
        "singular configurations (coincident probes): central median error 2.0e-03 "
        "although the exact gradient is defined at the singular pose itself"
    ]
    assert D.probe_warnings(_probe_entry(large, {"forward": 3}, formula_singular=True)) == []  # expected
    out = D.probe_warnings(_probe_entry(D.PROBE_TOLERANCE, {}, formula_singular=None))
    assert out == []  # exactly the tolerance is no warning
    out = D.probe_warnings(_probe_entry(large, {}, formula_singular=None))
    assert out[0].endswith("(no exact gradient to tell whether the formula is singular there)")


def test_the_conditioning_probe_uses_the_first_16_poses_and_their_params(monkeypatch):
    assert D.TRANSLATION_SAMPLES == 16
    seen = []

    def fd(c, X, params, method):
        seen.append((len(X), {k: np.shape(v) for k, v in params.items()}))
        return np.ones((len(X), 1, 2, 2))

    monkeypatch.setattr(D, "fd_gradient", fd)
    monkeypatch.setattr(D, "relative_errors", lambda g, ref: np.full(len(g), 1e-12))
    X = np.random.default_rng(0).normal(size=(20, 2, 2))
    # a per-instance param is cut to the probed poses, a shared (scalar) one kept as it is
    params = {
        "rest": np.ones(20),
        "k": 2.0,
        "normal": np.ones((20, 2)),
        "short": np.ones(18),
        "long": np.ones(25),
    }  # shared params that are not per instance
    assert D.translation_warnings(_span, X, params, _Ref(20)) == []
    cut = {"rest": (16,), "k": (), "normal": (16, 2), "short": (18,), "long": (25,)}
    assert seen == [(16, cut), (16, cut)]


def test_a_function_that_fails_far_out_is_not_the_probes_finding(monkeypatch):
    @cl.constraint(arity=2)
    def near_only(a, b):
        if np.any(np.abs(a) > 1e3):
            raise ValueError("out of range")
        return ops.norm(a - b)

    X = np.random.default_rng(1).normal(size=(4, 2, 2))
    assert D.translation_warnings(near_only, X, {}, _Ref(4)) == []


def test_the_conditioning_probe_moves_the_poses_translation_length_scales_along_one_direction(monkeypatch):
    from constraint_lab.gradients.steps import length_scale

    seen = []

    def fd(c, X, params, method):
        seen.append(X.copy())
        return np.ones((len(X), 1, 2, 3))

    monkeypatch.setattr(D, "fd_gradient", fd)
    monkeypatch.setattr(D, "relative_errors", lambda g, ref: np.full(len(g), 1e-12))
    X = np.random.default_rng(2).normal(size=(3, 2, 3)) * [[[1.0]], [[3.0]], [[0.5]]]
    D.translation_warnings(_span, X, {}, _Ref(3))
    near, far = seen
    np.testing.assert_array_equal(near, X)
    assert D.TRANSLATION == 1e4  # docs/report.md: "moved 1e4 x their length scale"
    assert np.all(D._DIRECTION != 0)  # oblique: every coordinate moves
    u = D._DIRECTION / np.linalg.norm(D._DIRECTION)
    expected = X + (D.TRANSLATION * length_scale(X))[:, None, None] * u
    np.testing.assert_array_equal(far, expected)


def test_an_expected_singularity_does_not_hide_the_next_probe():
    degenerate = {
        **_probe_entry(1.0, {"forward": 3}, formula_singular=True),
        "near-collinear": {
            "formula_singular": False,
            "samples": 8,
            "nonfinite": {},
            "gradient": {"central": {"median_error": 0.5}},
        },
    }
    out = D.probe_warnings(degenerate)
    assert out == [
        "singular configurations (near-collinear probes): central median error 5.0e-01 "
        "although the exact gradient is defined at the singular pose itself"
    ]
    assert D.expected_singularities(degenerate) == ["coincident"]


def test_no_finite_error_near_or_far_is_no_finding(monkeypatch):
    for near, far in ((np.nan, 1e-3), (1e-12, np.nan)):
        errors = iter([np.array([near]), np.array([far])])
        monkeypatch.setattr(D, "relative_errors", lambda g, ref: next(errors))
        assert D.translation_warnings(_span, np.array([[[0.0, 0.0], [1.0, 0.5]]]), {}, _Ref(1)) == []


def test_every_method_is_judged_after_an_unavailable_one():
    gradient = {
        "complex": {"available": False, "reason": "drops the imaginary part"},
        "forward": {"available": True, "nonfinite": 2, "order": 1.0, "expected_order": 1},
        "central": {"available": True, "nonfinite": 0, "order": 1.2, "expected_order": 2},
    }
    assert D.method_warnings(gradient, 8) == [
        "complex: not available (drops the imaginary part)",
        "non-finite values: the forward gradient is NaN or inf at 2 of 8 sampled poses",
        "central: observed order 1.20, expected 2: the function may not be smooth at the sampled poses",
    ]


def test_the_thresholds_are_more_than_not_at(monkeypatch):
    # "by more than COMPLEX_TOLERANCE", "more than ILL_CONDITIONED", "more than ORDER_SLACK away"
    @cl.constraint(arity=2)
    def plain(a, b):
        return ops.norm(a - b)

    G = np.ones((3, 1, 2, 2))
    monkeypatch.setattr(D, "relative_errors", lambda g, ref: np.full(3, D.COMPLEX_TOLERANCE))
    assert D.complex_warnings(plain, {"central": G, "complex": G}) == []

    class Traced:
        grad = grad64 = np.ones((3, 1, 2, 2))
        symbolic = object()

    monkeypatch.setattr(D, "relative_errors", lambda g, ref: np.full(3, D.ILL_CONDITIONED))
    assert D.reference_warnings(Traced()) == []
    monkeypatch.setattr(D, "relative_errors", lambda g, ref: np.full(3, 2 * D.ILL_CONDITIONED))
    assert D.reference_warnings(Traced())[0].startswith("ill-conditioned reference")
    at_slack = {"forward": {"available": True, "nonfinite": 0, "order": 1.5, "expected_order": 1}}
    assert D.ORDER_SLACK == 0.5 and D.method_warnings(at_slack, 8) == []
