"""Large batches: the finite differences split a batch bigger than ``CHUNK_BYTES`` into
cache-sized blocks of instances (the path every big solver scene takes).  Splitting must not
change a single bit: the split batch equals the same instances in one block and one by one,
first and last instance and both sides of every block boundary included, with params shared
by every instance and params given per instance."""

from __future__ import annotations

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.gradients import METHODS, finite, value_and_gradient


@cl.constraint(arity=2)
def weighted(a, b, rest, w: cl.Vector):
    """Non-linear in the points and in both params, so a lost or shifted param shows."""
    return ops.dot(w, a - b) * ops.norm(a - b) - rest


def block_size(method: str, arity: int, d: int) -> int:
    """Instances per block, from the documented rule: ``CHUNK_BYTES`` over the stacked
    coordinates per point of one instance."""
    m = METHODS[method]
    stacked = len(m.offsets) * arity * d + 1
    return max(1, finite.CHUNK_BYTES // (stacked * d * np.dtype(m.dtype).itemsize))


def cases(rng, n: int, d: int):
    X = rng.normal(size=(n, 2, d))
    shared = {"rest": 0.25, "w": np.array([0.5, -1.0, 2.0][:d])}
    per_instance = {"rest": rng.uniform(0.1, 1.0, n), "w": rng.normal(size=(n, d))}
    return X, {
        "shared": shared,
        "per-instance": per_instance,
        "mixed": {"rest": per_instance["rest"], "w": shared["w"]},
    }


def one_block(monkeypatch, *args):
    with monkeypatch.context() as mp:
        mp.setattr(finite, "CHUNK_BYTES", 1 << 40)
        return value_and_gradient(*args)


def instance(params: dict, i: int) -> dict:
    return {k: (v[i] if np.ndim(v) and np.shape(v)[0] > 3 else v) for k, v in params.items()}


@pytest.mark.parametrize("method", METHODS.fd)
def test_a_batch_that_splits_is_bit_identical_to_one_block_and_to_one_by_one(method, monkeypatch):
    d = 3
    block = block_size(method, 2, d)
    n = 2 * block + 7  # three blocks, unequal to the nominal size
    X, all_params = cases(np.random.default_rng(7), n, d)
    # the equal-blocks rule: ceil(n / ceil(n / block)) instances per block
    size = -(-n // -(-n // block))
    edges = sorted({0, 1, size - 1, size, size + 1, 2 * size - 1, 2 * size, n - 2, n - 1})
    for label, params in all_params.items():
        C, G = value_and_gradient(weighted, X, params, method)
        C1, G1 = one_block(monkeypatch, weighted, X, params, method)
        np.testing.assert_array_equal(C, C1, err_msg=f"{method} {label}")
        np.testing.assert_array_equal(G, G1, err_msg=f"{method} {label}")
        for i in edges:
            Ci, Gi = value_and_gradient(weighted, X[i], instance(params, i), method)
            np.testing.assert_array_equal(C[i], Ci, err_msg=f"{method} {label} instance {i}")
            np.testing.assert_array_equal(G[i], Gi, err_msg=f"{method} {label} instance {i}")


@pytest.mark.parametrize("method", ["central", "forward"])
def test_many_small_blocks_with_batch_axes_and_broadcast_params(method, monkeypatch, rng):
    # a tiny CHUNK_BYTES: blocks of a handful of instances, a (5, 9) batch flattened across
    # its rows, a param broadcast over the last batch axis, a (d,) param shared by all
    d = 2
    X = rng.normal(size=(5, 9, 2, d))
    params = {"rest": rng.uniform(0.1, 1.0, 9), "w": np.array([1.5, -0.5])}
    C1, G1 = one_block(monkeypatch, weighted, X, params, method)
    stacked = len(METHODS[method].offsets) * 2 * d + 1
    monkeypatch.setattr(finite, "CHUNK_BYTES", 4 * stacked * d * 8)  # 4 instances per block
    C, G = value_and_gradient(weighted, X, params, method)
    assert C.shape == (5, 9, 1) and G.shape == (5, 9, 1, 2, d)
    np.testing.assert_array_equal(C, C1)
    np.testing.assert_array_equal(G, G1)
    for i, j in [(0, 0), (0, 3), (0, 4), (2, 1), (4, 8)]:
        _, Gi = value_and_gradient(weighted, X[i, j], {"rest": params["rest"][j], "w": params["w"]}, method)
        np.testing.assert_array_equal(G[i, j], Gi)


def test_the_split_path_is_taken_and_gives_the_analytic_gradient(rng):
    # independent truth on a batch that splits: w . (a-b) |a-b| has gradient
    # w |a-b| + (w . (a-b)) (a-b)/|a-b| at a (and minus that at b)
    n, d = 3 * block_size("central", 2, 3) + 1, 3
    X, all_params = cases(rng, n, d)
    p = all_params["per-instance"]
    _, G = value_and_gradient(weighted, X, p, "central", with_value=False)
    u = X[:, 0] - X[:, 1]
    r = np.linalg.norm(u, axis=1, keepdims=True)
    ga = p["w"] * r + (np.sum(p["w"] * u, axis=1, keepdims=True)) * u / r
    np.testing.assert_allclose(G[:, 0, 0], ga, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(G[:, 0, 1], -ga, rtol=1e-6, atol=1e-7)


def test_params_that_do_not_broadcast_reach_the_error_function_in_one_call(rng):
    # a per-instance param of the wrong length on a batch that would split: not sliced, but
    # handed over whole, and the error function's own broadcasting error is reported
    n = block_size("central", 2, 3) + 10
    X = rng.normal(size=(n, 2, 3))
    with pytest.raises(cl.ConstraintError, match="constraint 'weighted': the error function raised"):
        value_and_gradient(weighted, X, {"rest": np.ones(n + 1), "w": np.ones(3)}, "central")


@pytest.mark.parametrize("method", METHODS.fd)
def test_with_value_false_skips_the_unperturbed_evaluation_where_the_stencil_allows(method, rng):
    X = rng.normal(size=(20, 2, 3))
    params = {"rest": 0.5, "w": np.array([1.0, 0.0, -1.0])}
    C, G = value_and_gradient(weighted, X, params, method, with_value=True)
    np.testing.assert_allclose(C[:, 0], weighted.error(X, **params), rtol=1e-14)
    C2, G2 = value_and_gradient(weighted, X, params, method, with_value=False)
    np.testing.assert_array_equal(G, G2)
    if METHODS[method].base:  # forward needs f(x) anyway, and returns it
        np.testing.assert_allclose(C2[:, 0], weighted.error(X, **params), rtol=1e-14)
    else:  # complex step too: its value is the real evaluation, made only when asked for
        assert C2 is None


def test_complex_positions_are_refused():
    with pytest.raises(ValueError, match="finite differences need real positions"):
        value_and_gradient(weighted, np.zeros((3, 2, 3), dtype=complex), {"rest": 0.0, "w": np.ones(3)}, "central")
