"""Isolated projection and the coupled system."""

import numpy as np
import pytest

from constraint_lab.gradients import METHODS
from constraint_lab.harness import convergence as conv
from constraint_lab.harness import sampling
from constraint_lab.harness.reference import compute_reference


def _isolated(c, d, method, n=24):
    s = sampling.draw_samples(c, d, n, seed=0)
    ref = compute_reference(c, d, s.X, s.params)
    return conv.isolated_projection(c, s.X, s.params, method, ref.grad)


def test_exact_gradient_converges_quadratically_on_an_isolated_constraint(stdlib):
    out = _isolated(stdlib["angle"], 3, "symbolic")
    assert out["converged"] == 1.0
    assert out["order"] == pytest.approx(2.0, abs=0.2)
    assert out["final_residual"] < 1e-14
    h = out["history"]
    assert len(h) == conv.MAX_ITERATIONS + 1 and h[0] > 1e-3


@pytest.mark.parametrize("method", METHODS.fd)
def test_fd_converges_within_two_iterations_of_exact(stdlib, method):
    exact = _isolated(stdlib["dihedral"], 3, "symbolic")
    fd = _isolated(stdlib["dihedral"], 3, method)
    assert fd["converged"] == 1.0
    assert abs(fd["iterations"] - exact["iterations"]) <= 2


def test_distance_projection_is_exact_in_one_step(stdlib):
    out = _isolated(stdlib["distance"], 2, "symbolic")
    assert out["iterations"] == 1.0
    assert out["order"] is None  # nothing left to measure an order on


def test_a_poor_gradient_converges_linearly(stdlib):
    """Forward differences at a relative step of 0.3 (a ~10% gradient error): the PBD update
    then converges linearly, order near 1, not 2."""
    from constraint_lab.gradients import value_and_gradient

    c = stdlib["angle"]
    s = sampling.draw_samples(c, 2, 16, seed=0)
    X = s.X.copy()
    r = []
    for _ in range(12):
        v, g = value_and_gradient(c, X, s.params, "forward", step=0.3)
        r.append(np.median(np.abs(v[:, 0])))
        X = X + conv.pbd_update(v, g)
    q = [np.log(r[k + 1] / r[k]) / np.log(r[k] / r[k - 1]) for k in range(3, 8)]
    assert np.median(q) == pytest.approx(1.0, abs=0.3)


def test_vector_valued_update_solves_a_linear_block_in_one_step(stdlib):
    out = _isolated(stdlib["attachment"], 3, "central", n=8)
    assert out["iterations"] == 1.0 and out["converged"] == 1.0


def test_update_is_zero_where_the_gradient_vanishes():
    values = np.array([[1.0], [2.0]])
    grad = np.zeros((2, 1, 2, 3))
    grad[1, 0, 0, 0] = 1.0
    dx = conv.pbd_update(values, grad)
    assert np.all(dx[0] == 0.0)
    assert dx[1, 0, 0] == -2.0


def test_coupled_layout_shares_particles_and_rest_satisfies_every_instance(stdlib):
    c = stdlib["triangle_collision"]
    s = sampling.draw_samples(c, 3, 30, seed=0)
    rest, idx, given = conv.coupled_layout(c, s, seed=0)
    assert idx.shape == (conv.COUPLED_INSTANCES, 4)
    assert len(rest) == 4 + (conv.COUPLED_INSTANCES - 1) * 3  # one shared point per instance
    params = c.solve_params(rest[idx], **given)
    assert np.max(np.abs(c.error(rest[idx], **params))) < 1e-9


def test_coupled_layout_resolves_sampler_offsets_of_translated_instances(stdlib):
    c = stdlib["plane"]  # the sampler gives normal and offset; offset must be solved again
    s = sampling.draw_samples(c, 2, 30, seed=0)
    _, _, given = conv.coupled_layout(c, s, seed=0)
    assert set(given) == {"normal"}


def test_coupled_rates_use_the_real_solver(stdlib):
    c = stdlib["distance"]
    s = sampling.draw_samples(c, 3, 30, seed=0)
    out = conv.coupled_rates(c, s, ["central", "symbolic"], seed=0)
    for m in ("central", "symbolic"):
        assert len(out[m]["coupled_history"]) == conv.COUPLED_SWEEPS
        assert 0.0 < out[m]["coupled_rate"] < 1.0
    assert out["central"]["coupled_rate"] == pytest.approx(out["symbolic"]["coupled_rate"], rel=1e-3)


def test_isolated_update_skips_the_near_singular_blocks_the_solver_skips():
    """Two nearly parallel rows: det(J J^T) = 1e-14 is > 0 but below the solver kernel's
    singularity test, so the solver leaves the instance alone -- and so must the report's
    isolated projection (it once solved the block and called it converged)."""
    import constraint_lab as cl
    from constraint_lab import ops

    @cl.constraint(arity=1, rows=2, dims=(2,))
    def nearly_parallel(p, a, b):
        return ops.stack([p[..., 0] - a, p[..., 0] + 1e-7 * p[..., 1] - b], axis=-1)

    scene = cl.Scene([[0.0, 0.0]])
    scene.add(nearly_parallel, [0], a=1e-3, b=2e-3)
    from constraint_lab.errors import RankDeficientWarning

    with pytest.warns(RankDeficientWarning, match="'nearly_parallel'.*rank 1"):  # and says so
        cl.Solver(scene, gradient="symbolic").project(iterations=1)
    assert scene.positions.tolist() == [[0.0, 0.0]]
    values = np.array([[-1e-3, -2e-3]])
    grad = np.array([[[[1.0, 0.0]], [[1.0, 1e-7]]]])
    assert np.all(conv.pbd_update(values, grad) == 0.0)
    # a well-conditioned block of the same size is still solved exactly
    grad[0, 1, 0, 1] = 1.0
    dx = conv.pbd_update(values, grad)
    np.testing.assert_allclose(dx[0, 0], [1e-3, 1e-3], rtol=1e-12)
