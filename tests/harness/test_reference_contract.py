"""harness/reference.py against its docstrings and docs/report.md ("The reference gradient"):
the mpmath reference rounded once, the trace cross-check at 1e-8, and for untraceable
constraints the first valid candidate of REFERENCE_CANDIDATES, else the last."""

from __future__ import annotations

import mpmath
import numpy as np
import pytest
from harness_cases import hyp, kinky, npnorm

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.gradients import REFERENCE_CANDIDATES
from constraint_lab.harness import reference as R
from constraint_lab.harness.gradient_error import fd_gradient
from constraint_lab.harness.metrics import relative_errors

N = 8


def poses(seed: int = 0, d: int = 3):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(N, 2, d)), {"rest": np.full(N, 0.5)}


def test_documented_constants_and_labels():
    assert R.DPS == 40 and R.COMPLEX_AGREEMENT == 1e-6 and R.TRACE_AGREEMENT == 1e-8
    assert REFERENCE_CANDIDATES == ("complex", "extrapolated")
    assert R.symbolic_label() == "symbolic (mpmath 40 digits)"
    assert R.fd_label("complex") == "complex step (FD, labeled: not traceable)"
    assert R.fd_label("extrapolated") == "extrapolated (FD, labeled: not traceable)"


def test_the_docstrings_name_the_candidates_of_the_table():
    """The fallback named in the module's and ``best_fd_reference``'s docstrings is the table's
    last candidate (it was Richardson's until extrapolated replaced it)."""
    from constraint_lab.gradients import METHODS

    first, last = (METHODS[m].label for m in (REFERENCE_CANDIDATES[0], REFERENCE_CANDIDATES[-1]))
    assert f"{first}, else\nthe {last} method" in R.__doc__
    assert f"({first}), else the last ({last})" in R.best_fd_reference.__doc__
    assert "Richardson" not in R.__doc__ + R.best_fd_reference.__doc__


def _distance_gradient_mp(X: np.ndarray) -> np.ndarray:
    """(a - b) / |a - b| and its negative, in mpmath at 40 digits from the float64 inputs,
    rounded once."""
    out = np.empty((len(X), 1, 2, X.shape[-1]))
    with mpmath.workdps(40):
        for k, (a, b) in enumerate(X):
            diff = [mpmath.mpf(float(p)) - mpmath.mpf(float(q)) for p, q in zip(a, b)]
            norm = mpmath.sqrt(sum(t * t for t in diff))
            for j, t in enumerate(diff):
                out[k, 0, 0, j] = float(t / norm)
                out[k, 0, 1, j] = float(-t / norm)
    return out


def test_a_traceable_constraint_gets_the_exact_gradient_rounded_once():
    X, params = poses()
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    ref = R.compute_reference(distance, 3, X, params)
    assert (ref.method, ref.label, ref.available, ref.reason) == ("symbolic", R.symbolic_label(), True, None)
    np.testing.assert_array_equal(ref.grad, _distance_gradient_mp(X))
    assert ref.grad64 is not None and ref.grad64.shape == ref.grad.shape
    np.testing.assert_allclose(ref.grad64, ref.grad, rtol=1e-14, atol=1e-15)
    # evaluate: the same kind of reference at other configurations
    Y, _ = poses(seed=1)
    np.testing.assert_array_equal(ref.evaluate(distance, Y, params), _distance_gradient_mp(Y))


@cl.constraint(arity=2)
def cubed(a, b):
    """(a_x - b_x)^3 written expanded: its float64 gradient cancels catastrophically where
    a_x ~ b_x are large, the mpmath one does not."""
    ax, bx = a[..., 0], b[..., 0]
    return ax * ax * ax - 3.0 * ax * ax * bx + 3.0 * ax * bx * bx - bx * bx * bx


def test_the_mpmath_reference_keeps_the_digits_float64_loses():
    X = np.zeros((N, 2, 2))
    X[:, 0, 0] = 100.0 + np.arange(N) * 1e-3  # large enough to cancel, small enough that C
    X[:, 1, 0] = 100.0 - 2e-3  # itself still passes the trace cross-check
    ref = R.compute_reference(cubed, 2, X, {})
    assert ref.method == "symbolic"
    exact = 3.0 * (X[:, 0, 0] - X[:, 1, 0]) ** 2  # b - a is exact here (Sterbenz), so is its square to 1 ulp
    np.testing.assert_allclose(ref.grad[:, 0, 0, 0], exact, rtol=1e-14)
    np.testing.assert_allclose(ref.grad[:, 0, 1, 0], -exact, rtol=1e-14)
    # the same formula in float64 is far off: the reference is not the float64 trace
    assert np.max(np.abs(ref.grad64[:, 0, 0, 0] - exact) / exact) > 1e-8


_OFFSET = {"value": 0.0}


@cl.constraint(arity=2)
def sneaky(a, b, rest):
    """Traces as a distance, but the float64 function adds an offset: a branch fixed at trace
    time, as far as the harness can tell."""
    d = ops.norm(a - b) - rest
    if isinstance(a, np.ndarray) and a.dtype == object:  # being traced
        return d
    return d + _OFFSET["value"]


@pytest.mark.parametrize("offset, trusted", [(0.0, True), (5e-9, True), (2e-8, False), (1.0, False)])
def test_a_trace_that_disagrees_with_the_function_beyond_1e_8_is_not_trusted(offset, trusted):
    X, params = poses()
    X *= 0.2  # |C| < 1 everywhere: the difference is relative to max(1, |C|), so absolute here
    _OFFSET["value"] = offset
    try:
        ref = R.compute_reference(sneaky, 3, X, params)
    finally:
        _OFFSET["value"] = 0.0
    if trusted:
        assert ref.method == "symbolic" and ref.reason is None
    else:
        assert ref.method == "complex" and not ref.available
        assert ref.reason == (
            f"the traced expression disagrees with the float64 function at {N} of {N} "
            "configurations (a branch fixed at trace time?)"
        )
        assert ref.label == R.fd_label("complex") and ref.symbolic is None and ref.grad64 is None


def test_untraceable_and_analytic_takes_complex_step():
    X, params = poses()
    ref = R.compute_reference(hyp, 3, X, params)
    assert (ref.method, ref.available, ref.label) == ("complex", False, R.fd_label("complex"))
    assert isinstance(ref.reason, str) and ref.reason  # why it does not trace
    np.testing.assert_array_equal(ref.grad, fd_gradient(hyp, X, params, "complex"))
    Y, _ = poses(seed=2)
    np.testing.assert_array_equal(ref.evaluate(hyp, Y, params), fd_gradient(hyp, Y, params, "complex"))


def test_a_flagged_piecewise_op_rules_complex_step_out():
    X, params = poses(d=2)
    X[:, 1] += 0.3  # away from the kinks
    method, _ = R.best_fd_reference(kinky, X, params)
    assert method == "extrapolated" and kinky.nonanalytic  # its abs is flagged


def test_complex_step_counts_when_its_difference_from_central_is_at_most_the_agreement(monkeypatch):
    X, params = poses()
    err = float(
        np.nanmedian(relative_errors(fd_gradient(hyp, X, params, "complex"), fd_gradient(hyp, X, params, "central")))
    )
    assert 0 < err < R.COMPLEX_AGREEMENT
    monkeypatch.setattr(R, "COMPLEX_AGREEMENT", err)
    assert R.best_fd_reference(hyp, X, params)[0] == "complex"  # "≤ 1e-6": equality counts
    monkeypatch.setattr(R, "COMPLEX_AGREEMENT", err * (1 - 1e-9))
    assert R.best_fd_reference(hyp, X, params)[0] == "extrapolated"


@cl.constraint(arity=2)
def complex_refuser(a, b, rest):
    """Raises on complex input (a ConstraintError for complex step): the candidate is skipped."""
    if np.iscomplexobj(a):
        raise ValueError("real input only")
    d = a - b
    return np.sqrt(np.sum(d * d, axis=-1)) - rest


@pytest.mark.parametrize("c", [npnorm, complex_refuser], ids=["drops-the-imaginary-part", "does-not-run"])
def test_an_invalid_complex_step_falls_back_to_the_last_candidate(c):
    # npnorm: complex step drops the imaginary part (disagrees with central); complex_refuser:
    # it does not run at all (the candidate is skipped)
    X, params = poses()
    method, grad = R.best_fd_reference(c, X, params)
    assert method == "extrapolated"
    np.testing.assert_array_equal(grad, fd_gradient(c, X, params, "extrapolated"))


def test_a_candidate_with_non_finite_values_is_not_valid():
    @cl.constraint(arity=2)
    def half_nan(a, b, rest):
        d = a - b
        r = np.sqrt(np.sum(d * d, axis=-1)) - rest
        if np.iscomplexobj(r):  # complex step alone sees NaN, at some of the poses
            r = np.where(d[..., 0].real > 0, np.nan, r)
        return r

    X, params = poses()
    assert R.best_fd_reference(half_nan, X, params)[0] == "extrapolated"


# --- the trace cross-check, "in extended precision and in float64, whichever is closer":
# the two evaluations of the trace replaced by offsets of the function's own values


@cl.constraint(arity=2)
def gap(a, b):
    return a[..., 0] - b[..., 0]


def _cross_check(monkeypatch, X, mp_offset: float, f64_offset: float):
    sym = gap.symbolic(X.shape[-1])
    ours = gap.evaluate(X, {}, check=False)
    exact_mp, exact_64 = sym.value_and_gradient_mp, sym.value_and_gradient
    monkeypatch.setattr(sym, "value_and_gradient_mp", lambda X, p, dps: (ours + mp_offset, exact_mp(X, p, dps=dps)[1]))
    monkeypatch.setattr(sym, "value_and_gradient", lambda X, p: (ours + f64_offset, exact_64(X, p)[1]))
    return R.compute_reference(gap, X.shape[-1], X, {})


def _gap_poses(value: float):
    X = np.zeros((N, 2, 2))
    X[:, 1, 0] = 0.25
    X[:, 0, 0] = 0.25 + value  # C = value exactly (Sterbenz, or a power of two)
    X[:, :, 1] = np.arange(N)[:, None]
    return X


@pytest.mark.parametrize("mp_offset, f64_offset", [(0.0, 1.0), (1.0, 0.0)])
def test_the_trace_is_trusted_when_either_evaluation_agrees(monkeypatch, mp_offset, f64_offset):
    # an ill-conditioned function differs from its exact value, not from its own float64
    # trace: one of the two agreeing is enough, whichever it is
    ref = _cross_check(monkeypatch, _gap_poses(0.5), mp_offset, f64_offset)
    assert ref.method == "symbolic" and ref.reason is None


def test_the_trace_is_not_trusted_when_neither_evaluation_agrees(monkeypatch):
    ref = _cross_check(monkeypatch, _gap_poses(0.5), 2e-8, -3e-8)
    assert ref.method != "symbolic" and "disagrees" in ref.reason


def test_the_agreement_is_relative_to_the_value_above_one_and_inclusive(monkeypatch):
    # |C| = 64: 5e-7 off is 7.8e-9 of it (trusted), 8e-7 is 1.25e-8 (not)
    assert _cross_check(monkeypatch, _gap_poses(64.0), 5e-7, 5e-7).method == "symbolic"
    assert _cross_check(monkeypatch, _gap_poses(64.0), 8e-7, 8e-7).method != "symbolic"
    # C = 0: the difference is absolute, and exactly TRACE_AGREEMENT still agrees ("within")
    assert _cross_check(monkeypatch, _gap_poses(0.0), R.TRACE_AGREEMENT, R.TRACE_AGREEMENT).method == "symbolic"
    assert _cross_check(monkeypatch, _gap_poses(0.0), 1.5e-8, 1.5e-8).method != "symbolic"


def test_a_trace_mpmath_cannot_evaluate_falls_back_to_finite_differences(monkeypatch):
    X, params = poses()
    sym = hyp_traceable.symbolic(3)

    def refuse(X, p, dps):
        raise ValueError("no mpmath version of this function")

    monkeypatch.setattr(sym, "value_and_gradient_mp", refuse)
    ref = R.compute_reference(hyp_traceable, 3, X, params)
    assert ref.method == "complex" and not ref.available
    assert ref.reason == (
        "the traced expression cannot be evaluated in mpmath (ValueError: no mpmath version of this function)"
    )


@cl.constraint(arity=2)
def hyp_traceable(a, b, rest):
    return ops.norm(a - b) - rest


# --- "the first of REFERENCE_CANDIDATES that is valid": with a longer candidate list (a
# method table may grow), an invalid candidate is skipped, not the end of the search


def test_an_invalid_candidate_passes_the_turn_to_the_next_one(monkeypatch):
    monkeypatch.setattr(R, "REFERENCE_CANDIDATES", ("complex", "richardson", "extrapolated"))
    X, params = poses()
    assert R.best_fd_reference(complex_refuser, X, params)[0] == "richardson"  # complex does not run
    Y, p2 = poses(d=2)
    Y[:, 1] += 0.3
    assert R.best_fd_reference(kinky, Y, p2)[0] == "richardson"  # complex assumes an analytic function
    assert R.best_fd_reference(npnorm, X, params)[0] == "richardson"  # complex disagrees with central
