"""Isolated projection and the coupled system."""

import numpy as np
import pytest

from constraint_lab import ops
from constraint_lab.gradients import METHODS
from constraint_lab.gradients.steps import length_scale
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
        X = X + conv.pbd_update(v, g, length_scale(X))
    q = [np.log(r[k + 1] / r[k]) / np.log(r[k] / r[k - 1]) for k in range(3, 8)]
    assert np.median(q) == pytest.approx(1.0, abs=0.3)


def test_vector_valued_update_solves_a_linear_block_in_one_step(stdlib):
    out = _isolated(stdlib["attachment"], 3, "central", n=8)
    assert out["iterations"] == 1.0 and out["converged"] == 1.0


def test_update_is_zero_where_the_gradient_vanishes():
    values = np.array([[1.0], [2.0]])
    grad = np.zeros((2, 1, 2, 3))
    grad[1, 0, 0, 0] = 1.0
    dx = conv.pbd_update(values, grad, np.ones(2))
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
    assert np.all(conv.pbd_update(values, grad, np.ones(1)) == 0.0)
    # a well-conditioned block of the same size is still solved exactly
    grad[0, 1, 0, 1] = 1.0
    dx = conv.pbd_update(values, grad, np.ones(1))
    np.testing.assert_allclose(dx[0, 0], [1e-3, 1e-3], rtol=1e-12)


def test_the_fixed_budgets_are_the_documented_ones(stdlib):
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "docs" / "report.md").read_text()
    found = re.search(
        r"(\d+) sweep steps, (\d+) isolated iterations, (\d+) coupled instances × (\d+) "
        r"sweeps",
        text,
    )
    assert found, "docs/report.md states the fixed budgets"
    iterations, instances, sweeps = (int(v) for v in found.groups()[1:])
    assert (conv.MAX_ITERATIONS, conv.COUPLED_INSTANCES, conv.COUPLED_SWEEPS) == (iterations, instances, sweeps)
    assert "one tolerance `τ = 1e-10`" in text and conv.TOLERANCE == 1e-10
    # and they are what a run uses: 24 instances, 30 sweeps of history
    c = stdlib["distance"]
    s = sampling.draw_samples(c, 2, 30, seed=0)
    _, idx, _ = conv.coupled_layout(c, s, seed=0)
    assert len(idx) == instances
    out = conv.coupled_rates(c, s, ["symbolic"], seed=0)
    assert len(out["symbolic"]["coupled_history"]) == sweeps


def _gap_isolated(spoil):
    """``gap`` (C = a_x - b_x - rest) at three configurations projected in isolation, the
    reference gradient of the last one changed by ``spoil(g_ref[2])``."""
    import constraint_lab as cl

    @cl.constraint(arity=2)
    def gap(a, b, rest):
        return a[..., 0] - b[..., 0] - rest

    X0 = np.array([[[0.0, 0.0], [1.0, 0.0]]] * 3)
    rest = np.array([1.0, 2.0, 0.5])
    g_ref = gap.gradient(X0, "symbolic", rest=rest)[:, None]
    spoil(g_ref[2])
    return conv.isolated_projection(gap, X0, {"rest": rest}, "symbolic", g_ref)


def test_a_configuration_whose_residual_scale_is_not_finite_is_not_counted_valid():
    # the residual's scale L * |grad C_ref| is infinite for the last configuration: its
    # residuals mean nothing, so it counts in the converged fraction's denominator only
    def infinite(g):
        g[0, 0, 0] = np.inf

    out = _gap_isolated(infinite)
    assert out["converged"] == pytest.approx(2 / 3)
    assert out["history"][0] == pytest.approx(np.median([2.0, 3.0]) / (0.5 * np.sqrt(2.0)))


def test_a_configuration_whose_residual_scale_is_zero_is_not_counted_valid_and_not_warned():
    # a zero reference gradient (or length scale) makes r_k = |C| / 0: the scale is replaced
    # by NaN first, so the configuration is invalid without a division-by-zero warning
    import warnings

    def zero(g):
        g[...] = 0.0

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = _gap_isolated(zero)
    assert out["converged"] == pytest.approx(2 / 3)
    assert out["history"][0] == pytest.approx(np.median([2.0, 3.0]) / (0.5 * np.sqrt(2.0)))


def test_every_coupled_instance_keeps_the_shape_of_its_rest_pose(stdlib):
    # instance j is rest pose j translated (one of its points onto an earlier particle)
    for name, d in (("triangle_collision", 3), ("angle", 2), ("distance", 2), ("attachment", 3)):
        c = stdlib[name]
        s = sampling.draw_samples(c, d, 30, seed=1)
        rest, idx, _ = conv.coupled_layout(c, s, seed=1)
        if c.arity > 1:  # every instance after the first shares exactly one particle
            assert len(rest) == c.arity + (len(idx) - 1) * (c.arity - 1), name
        for j, pose in enumerate(s.rest[: len(idx)]):
            shift = rest[idx[j]] - pose
            np.testing.assert_allclose(
                shift, np.broadcast_to(shift[0], shift.shape), atol=1e-12, err_msg=f"{name} instance {j}"
            )
        assert len(np.unique(idx)) < idx.size  # and instances do share particles


def test_the_coupled_start_is_the_rest_pose_perturbed_by_a_twentieth_of_its_size(stdlib):
    from constraint_lab.gradients.steps import length_scale

    c = stdlib["distance"]
    s = sampling.draw_samples(c, 3, 30, seed=0)
    v = conv.coupled_rates(c, s, ["symbolic"], seed=0)["symbolic"]["coupled_history"]
    L = float(length_scale(s.rest[: conv.COUPLED_INSTANCES]).mean())
    assert 0.0 < v[0] < 0.2 * L  # 0.05 L N(0, 1) per coordinate, after one sweep


@pytest.mark.parametrize("name", ["alpha", "zeta"])  # sorting before and after "numpy"
def test_a_method_the_backend_does_not_have_is_left_out(stdlib, monkeypatch, name):
    from constraint_lab.solver import backends

    class OnlySymbolic(backends.NumpyBackend):
        GRADIENTS = ("symbolic",)

    monkeypatch.setitem(backends.BACKENDS, name, OnlySymbolic)
    c = stdlib["distance"]
    s = sampling.draw_samples(c, 2, 30, seed=0)
    out = conv.coupled_rates(c, s, ["central", "symbolic"], seed=0, backend=name)
    assert list(out) == ["symbolic"]


def test_arity_one_instances_share_every_other_particle_and_keep_the_sampler_params(stdlib):
    c = stdlib["plane"]  # arity 1: instance j reuses a particle when j is odd
    s = sampling.draw_samples(c, 2, 30, seed=0)
    rest, idx, given = conv.coupled_layout(c, s, seed=0)
    m = conv.COUPLED_INSTANCES
    assert len(rest) == m // 2
    fresh = [j for j in range(m) if idx[j, 0] == len(set(idx[:j, 0]))]  # a new particle
    assert fresh == list(range(0, m, 2))
    # the sampler's params of the first m poses, instance by instance
    np.testing.assert_array_equal(given["normal"], np.asarray(s.params["normal"])[:m])


def _two_offsets(rng, n, d):
    """Rest poses with two scalar params given: one is enough to satisfy C at a new pose."""
    p = rng.normal(size=(n, 1, d))
    a = rng.uniform(0.5, 1.5, n)
    return p, {"a": a, "b": -a * p[:, 0, 0]}


def test_as_many_given_scalar_params_are_solved_again_as_c_has_rows():
    import constraint_lab as cl

    @cl.constraint(arity=1, sampler=_two_offsets)
    def line(p, a, b):
        return a * p[..., 0] + b

    s = sampling.draw_samples(line, 2, 30, seed=0)
    assert set(s.given) == {"a", "b"}
    rest, idx, given = conv.coupled_layout(line, s, seed=0)
    assert len(given) == 1  # one row: one of the two solved at the glued pose, the other kept
    params = line.solve_params(rest[idx], **given)
    assert np.max(np.abs(line.error(rest[idx], **params))) < 1e-9


def test_converged_is_at_most_the_tolerance_and_the_final_residual_is_the_last():
    import constraint_lab as cl

    @cl.constraint(arity=2)
    def gap(a, b, rest):
        return a[..., 0] - b[..., 0] - rest

    # L = 1/2 and |g_ref| = 2: the residual is |C| itself, exactly the tolerance at x_0
    X0 = np.array([[[0.0, 0.0], [0.0, 1.0]]])
    g_ref = np.array([[[[2.0, 0.0], [0.0, 0.0]]]])
    out = conv.isolated_projection(gap, X0, {"rest": -conv.TOLERANCE}, "symbolic", g_ref)
    assert out["history"][0] == conv.TOLERANCE
    assert out["iterations"] == 0.0 and out["converged"] == 1.0

    # C = (a_x - b_x)^2 + 1 never reaches 0: Newton wanders, and final_residual is r_20
    @cl.constraint(arity=2)
    def never(a, b):
        return (a[..., 0] - b[..., 0]) ** 2 + 1.0

    X0 = np.array([[[0.3, 0.0], [0.0, 0.0]]])  # u = 0.3: u <- (u^2 - 1) / 2u, cot of a doubling angle
    out = conv.isolated_projection(never, X0, {}, "symbolic", never.gradient(X0, "symbolic")[:, None])
    h = out["history"]
    assert out["final_residual"] == h[conv.MAX_ITERATIONS] and h[-1] != h[-2]


def _point_and_target(rng, n, d):
    p = rng.normal(size=(n, 1, d))
    return p, {"a": p[:, 0, 0].copy(), "w": p[:, 0].copy()}


def test_given_params_are_kept_when_too_few_scalars_could_be_solved_again():
    import constraint_lab as cl

    @cl.constraint(arity=1, rows=2, dims=(2,), sampler=_point_and_target)
    def pinned(p, a, w: cl.Vector):
        return ops.stack([p[..., 0] - a, p[..., 1] - w[..., 1]], axis=-1)

    s = sampling.draw_samples(pinned, 2, 30, seed=0)
    _, _, given = conv.coupled_layout(pinned, s, seed=0)
    assert set(given) == {"a", "w"}  # two rows, one given scalar: nothing is solved again


def test_the_coupled_start_scales_with_the_rest_pose(stdlib):
    # the noise is 0.05 L N(0, 1): the same scene ten times bigger starts ten times farther
    from constraint_lab.harness.sampling import Samples

    c = stdlib["distance"]
    s = sampling.draw_samples(c, 3, 30, seed=0)
    big = Samples(rest=10.0 * s.rest, X=10.0 * s.X, params={"rest": 10.0 * np.asarray(s.params["rest"])}, given=s.given)
    v = conv.coupled_rates(c, s, ["symbolic"], seed=0)["symbolic"]["coupled_history"]
    w = conv.coupled_rates(c, big, ["symbolic"], seed=0)["symbolic"]["coupled_history"]
    assert w[0] == pytest.approx(10.0 * v[0], rel=1e-9)


def test_a_configuration_that_cannot_move_keeps_its_residual_to_the_end():
    import constraint_lab as cl

    @cl.constraint(arity=2)
    def stuck(a, b, rest):
        return 0.0 * a[..., 0] + rest  # no gradient: the update is skipped, C stays

    X0 = np.array([[[0.0, 0.0], [3.0, 0.0]]])  # L = 1.5
    g_ref = np.array([[[[1.0, 0.0], [-1.0, 0.0]]]])
    out = conv.isolated_projection(stuck, X0, {"rest": 0.5}, "central", g_ref)
    want = 0.5 / (1.5 * np.sqrt(2.0))
    assert out["history"] == pytest.approx([want] * (conv.MAX_ITERATIONS + 1), rel=1e-12)
    assert out["final_residual"] == pytest.approx(want, rel=1e-12)


def test_a_coupled_rate_measured_on_rounding_noise_is_flagged_not_reported():
    """The distance in expanded form, sqrt(b.b - 2 a.b + a.a), 1e7 from the origin: C itself
    rounds to ~0.1 there, so the coupled violation starts at its noise and wanders (rates of
    0.99 to 1.02 before: divergence, seemingly).  Now no rate, and the flag; the same system
    near the origin keeps its rate and no flag."""
    import constraint_lab as cl

    def sampler_at(offset):
        def sampler(rng, n, d):
            X = rng.normal(size=(n, 2, d))
            X[:, 1] = X[:, 0] + rng.normal(size=(n, d))
            return X + offset

        return sampler

    for offset, noisy in ((1e7, True), (0.0, False)):

        @cl.constraint(arity=2, sampler=sampler_at(offset), name="expanded")
        def expanded(a, b, rest):
            return ops.sqrt(ops.dot(b, b) - 2.0 * ops.dot(a, b) + ops.dot(a, a)) - rest

        s = sampling.draw_samples(expanded, 3, 24, seed=0)
        out = conv.coupled_rates(expanded, s, ["central", "symbolic"], seed=0)
        for m in ("central", "symbolic"):
            assert out[m]["coupled_at_noise_floor"] is noisy, (offset, m)
            if noisy:
                assert out[m]["coupled_rate"] is None
            else:
                assert 0.0 < out[m]["coupled_rate"] < 1.0


def test_violation_noise_is_the_rounding_of_the_violation_and_leaves_the_scene_alone(stdlib):
    import constraint_lab as cl

    rng = np.random.default_rng(0)
    x = rng.normal(size=(6, 3))
    scene = cl.Scene(x.copy())
    scene.add(stdlib["distance"], [[0, 1], [2, 3], [4, 5]])  # at rest: violation 0
    noise = conv.violation_noise(scene, np.random.default_rng(1))
    assert 0.0 < noise < 1e-14
    assert np.array_equal(scene.positions, x)
    far = cl.Scene(x + 1e8)
    far.add(stdlib["distance"], [[0, 1], [2, 3], [4, 5]])
    assert 1e-9 < conv.violation_noise(far, np.random.default_rng(1)) < 1e-6  # ~ulp(1e8) = 1.5e-8


def test_isolated_projection_keeps_overflowed_configurations_and_counts_nan_ones():
    """Configurations whose C overflows to inf stay in (never converged: an infinite
    residual), ones whose C is NaN are left out and counted; with most of them infinite the
    median is inf, and the JSON writes null beside a true flag."""
    import json

    import constraint_lab as cl
    from constraint_lab.io import dumps_json

    @cl.constraint(arity=2)
    def stiff(a, b, rest):
        return ops.exp(50 * (ops.norm(a - b) - rest)) - 1

    far, near = [[0.0, 0.0], [16.0, 0.0]], [[0.0, 0.0], [1.01, 0.0]]
    X0 = np.array([far, far, far, near, near])
    g_ref = np.ones((5, 1, 2, 2))  # (the residual's scale)
    g_ref[4] = np.nan  # no reference there: that configuration's residual is NaN
    out = conv.isolated_projection(stiff, X0, {"rest": 1.0}, "symbolic", g_ref)
    assert out["nonfinite"] == 1
    assert out["converged"] == pytest.approx(1 / 5)  # the near one with a reference
    assert out["iterations"] == conv.MAX_ITERATIONS and out["final_residual"] == np.inf
    assert out["final_residual_infinite"] is True
    written = json.loads(dumps_json(out))
    assert written["final_residual"] is None and written["final_residual_infinite"] is True


def test_coupled_rates_flag_an_infinite_history_and_count_nan_instances(monkeypatch, stdlib):
    import constraint_lab as cl

    s = sampling.draw_samples(stdlib["distance"], 2, 24, seed=0)
    history = [1.0, np.inf, np.inf]
    monkeypatch.setattr(cl.Solver, "project", lambda self, iterations=None, dt=1.0: list(history))
    monkeypatch.setattr(cl.Scene, "nonfinite", lambda self: 3)
    out = conv.coupled_rates(stdlib["distance"], s, ["central"], seed=0)["central"]
    assert out["coupled_infinite"] is True and out["coupled_nonfinite"] == 3 and out["coupled_history"] == history
    history[1:] = [0.5, 0.25]
    out = conv.coupled_rates(stdlib["distance"], s, ["central"], seed=0)["central"]
    assert out["coupled_infinite"] is False and out["coupled_rate"] == pytest.approx(0.5)
