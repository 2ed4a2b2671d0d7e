"""What ``value_and_gradient`` promises its callers, at the edges the other gradient tests do
not reach: the block rule of ``CHUNK_BYTES`` (a batch that fits is exactly one call, and no
call's per-point stack is bigger), an empty batch, and non-finite values returned as they are
(the public ``Constraint.gradient`` raises, the solver skips the instance)."""

from __future__ import annotations

import inspect
import warnings

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.gradients import METHODS, finite, value_and_gradient

REAL = [m for m in METHODS.fd if METHODS[m].dtype is not complex]


def counting(calls: list, arity: int = 2):
    """A constraint that records the shape and size of each point array and each param it
    receives, NaN where ``rest`` is (in both parts under complex step)."""

    def record(points, rest, w):
        calls.append((points[0].shape, points[0].nbytes, np.shape(rest), np.shape(w)))

    if arity == 1:

        @cl.constraint(arity=1)
        def counted1(a, rest, w: cl.Vector):
            record([a], rest, w)
            return ops.norm(a + w) * rest - 1.0

        return counted1

    @cl.constraint(arity=2)
    def counted(a, b, rest, w: cl.Vector):
        record([a, b], rest, w)
        return ops.norm(a - b + w) * rest - 1.0

    return counted


@pytest.mark.parametrize("method", REAL)
@pytest.mark.parametrize("arity", [1, 2])
def test_a_batch_that_fits_is_one_call_and_no_call_is_bigger_than_chunk_bytes(method, arity, monkeypatch):
    # with the value asked for, every real method stacks the unperturbed configuration and
    # its m*k perturbed ones: (1 + m*k) * n * d floats per point for a batch of n
    d = 3
    per_instance = (1 + len(METHODS[method].offsets) * arity * d) * d * 8
    chunk = 40 * per_instance + per_instance // 2  # room for 40 instances, not 41
    monkeypatch.setattr(finite, "CHUNK_BYTES", chunk)
    calls: list = []
    c = counting(calls, arity)
    X = np.random.default_rng(3).normal(size=(123, arity, d))
    params = {"rest": 1.0, "w": np.array([0.5, 0.0, -0.5])}
    for n in (1, 39, 40):
        calls.clear()
        value_and_gradient(c, X[:n], params, method)
        assert len(calls) == 1 and calls[0][1] <= chunk, (method, n, calls)
    for n in (41, 80, 81, 123):
        calls.clear()
        C, G = value_and_gradient(c, X[:n], params, method)
        sizes = [call[0][1] for call in calls]
        assert sum(sizes) == n and len(calls) == -(-n // 40), (method, n, sizes)  # as few as fit
        assert all(call[1] <= chunk for call in calls), (method, n, calls)
        assert max(sizes) - min(sizes) < len(sizes), (method, n, sizes)  # equal blocks
        assert C.shape == (n, 1) and G.shape == (n, 1, arity, d)
        # params the same for every instance reach every block as they were given
        assert {call[2:] for call in calls} == {((), (d,))}, (method, n, calls)
    calls.clear()
    value_and_gradient(c, X[:81], {"rest": 1.0, "w": 0.5}, method)  # a scalar for a vector param too
    assert len(calls) == 3 and {call[2:] for call in calls} == {((), ())}
    # a chunk smaller than one instance: one instance per call, never none
    monkeypatch.setattr(finite, "CHUNK_BYTES", per_instance // 2)
    calls.clear()
    _, G = value_and_gradient(c, X[:5], params, method)
    assert [call[0][1] for call in calls] == [1] * 5 and np.isfinite(G).all()


@pytest.mark.parametrize("method", METHODS.fd)
@pytest.mark.parametrize("batch", [(0,), (4, 0)])
def test_an_empty_batch_gives_empty_results(method, batch):
    c = counting([])
    X = np.zeros(batch + (2, 3))
    C, G = value_and_gradient(c, X, {"rest": 1.0, "w": np.zeros(3)}, method)
    assert C.shape == batch + (1,) and G.shape == batch + (1, 2, 3)
    _, G = value_and_gradient(c, X, {"rest": 1.0, "w": np.zeros(3)}, method, with_value=False)
    assert G.shape == batch + (1, 2, 3)


@pytest.mark.parametrize("method", METHODS.fd)
@pytest.mark.parametrize("n", [3, 50])  # one block, and a batch that splits into blocks
def test_non_finite_values_are_returned_not_raised(method, n, monkeypatch):
    monkeypatch.setattr(finite, "CHUNK_BYTES", 4096)  # a few instances per block
    c = counting([])
    X = np.random.default_rng(5).normal(size=(n, 2, 3))
    rest = np.ones(n)
    rest[1] = np.nan  # instance 1 is NaN at every perturbation, the others are fine
    C, G = value_and_gradient(c, X, {"rest": rest, "w": np.zeros(3)}, method)
    assert np.isnan(C[1]).all() and np.isnan(G[1]).all()
    good = np.arange(n) != 1
    assert np.isfinite(C[good]).all() and np.isfinite(G[good]).all()
    with pytest.raises(cl.ConstraintError, match="NaN or inf"):
        c.gradient(X, method, rest=rest, w=np.zeros(3))  # the public gradient decides: it raises


def test_a_piecewise_op_under_complex_step_warns_once_per_new_op_at_the_callers_line():
    @cl.constraint(arity=2)
    def kinked(a, b, also_min):
        d = a[..., 0] - b[..., 0]
        v = ops.abs(d)
        if also_min:  # a shared scalar param: the same for the whole batch
            v = v + ops.minimum(d, 0.0)
        return v

    X = np.random.default_rng(2).normal(size=(6, 2, 3))

    def warned(also_min):
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            line = inspect.currentframe().f_lineno + 1
            value_and_gradient(kinked, X, {"also_min": also_min}, "complex")
        out = [w for w in rec if issubclass(w.category, cl.ComplexStepWarning)]
        assert all((w.filename, w.lineno) == (__file__, line) for w in out)  # the caller's line
        return out

    first = warned(False)
    assert len(first) == 1 and "uses abs under complex step" in str(first[0].message)
    assert warned(False) == []  # abs again: nothing new
    again = warned(True)
    assert len(again) == 1 and "abs, minimum" in str(again[0].message)
    assert warned(True) == [] and finite.nonanalytic_ops(kinked) == {"abs", "minimum"}


@pytest.mark.parametrize("split", [False, True])
def test_the_complex_step_warning_names_the_users_line_through_constraint_gradient(split, monkeypatch):
    """Through the public ``Constraint.gradient``, and for a batch split into blocks, the
    warning still points at the line that asked for the gradient (not into constraint_lab)."""
    if split:
        monkeypatch.setattr(finite, "CHUNK_BYTES", 4096)

    @cl.constraint(arity=2)
    def kinked_public(a, b, rest):
        return ops.abs(a[..., 0] - b[..., 0]) - rest

    X = np.random.default_rng(0).normal(size=(500, 2, 3))
    with warnings.catch_warnings(record=True) as out:
        warnings.simplefilter("always")
        kinked_public.gradient(X, method="complex", rest=0.1)
        line = inspect.currentframe().f_lineno - 1
    assert [(w.filename, w.lineno) for w in out] == [(__file__, line)]
