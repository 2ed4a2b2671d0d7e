"""Warnings: kinks, non-analytic complex step, ill-conditioned references, non-finite values."""

import pytest

from constraint_lab.harness import report_entry


@pytest.fixture(scope="module")
def entries(cases):
    return {c.name: report_entry(c, 2, samples=12, seed=0) for c in (cases.kinky, cases.conj, cases.ripple, cases.wavy)}


def _has(entry, prefix):
    return [w for w in entry["warnings"] if w.startswith(prefix)]


def test_piecewise_expression_and_flagged_complex_ops_warn(entries):
    e = entries["kinky"]
    assert _has(e, "kink: the exact expression is piecewise (Abs)")
    assert _has(e, "non-analytic ops under complex step (abs)")


def test_kinks_at_sampled_poses_are_found_by_forward_backward_disagreement(stdlib):
    import numpy as np

    import constraint_lab as cl
    from constraint_lab.harness import diagnostics

    c = cl.constraint(arity=2, name="kinked")(lambda a, b: cl.ops.abs(a[..., 0] - b[..., 0]))
    X = np.random.default_rng(0).normal(size=(10, 2, 2))
    X[:4, 1, 0] = X[:4, 0, 0]  # four poses right on the kink
    out = diagnostics.kink_warnings(c, [("test", X)], {}, None)
    assert out == ["kink: forward and backward differences disagree (by more than 0.1 relative) at 4 of 10 test poses"]


def test_a_disagreement_of_exactly_the_tolerance_is_no_kink(monkeypatch):
    """The boundary: a pose warns when forward and backward differences disagree by MORE than
    ``KINK_TOLERANCE`` (smooth functions sit far below it; an exact tie is not a kink)."""
    import numpy as np

    import constraint_lab as cl
    from constraint_lab.harness import diagnostics

    t = diagnostics.KINK_TOLERANCE
    monkeypatch.setattr(
        diagnostics, "_disagreement", lambda fwd, bwd: np.array([t, np.nextafter(t, 1.0), np.nextafter(t, 0.0), 0.0])
    )
    c = cl.constraint(arity=2, name="any")(lambda a, b: a[..., 0] - b[..., 0])
    out = diagnostics.kink_warnings(c, [("test", np.zeros((4, 2, 2)))], {}, None)
    assert out == ["kink: forward and backward differences disagree (by more than 0.1 relative) at 1 of 4 test poses"]


def test_disagreement_is_relative_to_the_mean_norm_and_zero_where_undefined():
    import numpy as np

    from constraint_lab.harness.diagnostics import _disagreement

    fwd = np.array([[[3.0, 4.0]], [[0.0, 0.0]], [[1.0, 0.0]]])
    bwd = np.array([[[3.0, 4.0 - 1.0]], [[0.0, 0.0]], [[-1.0, 0.0]]])
    dis = _disagreement(fwd, bwd)
    # |(0, 1)| / ((5 + sqrt(9 + 9)) / 2); 0/0 -> 0; a symmetric kink |x|: 2 / 1
    np.testing.assert_allclose(dis, [1.0 / (0.5 * (5.0 + np.sqrt(18.0))), 0.0, 2.0], rtol=1e-15)


def test_unflagged_non_analytic_op_makes_complex_step_inconsistent(entries):
    e = entries["conj"]
    assert _has(e, "complex step inconsistent with central differences")
    assert e["gradient"]["complex"]["median_error"] > 0.1


def test_ill_conditioned_reference_is_flagged(entries):
    assert _has(entries["ripple"], "ill-conditioned reference")


def test_smooth_constraint_has_no_warnings_at_the_sampled_poses(entries):
    # (its coincident probes do warn: the FD step is relative to the configuration's size,
    # which collapses there, so the step underflows against the coordinates)
    assert [w for w in entries["wavy"]["warnings"] if not w.startswith("singular configurations")] == []


def test_method_warnings_count_non_finite_values_and_off_orders():
    from constraint_lab.harness import diagnostics

    entry = {"available": True, "nonfinite": 3, "order": 0.4, "expected_order": 1}
    out = diagnostics.method_warnings({"forward": entry}, 64)
    assert out == [
        "non-finite values: the forward gradient is NaN or inf at 3 of 64 sampled poses",
        "forward: observed order 0.40, expected 1: the function may not be smooth at the sampled poses",
    ]
    ok = {"available": True, "nonfinite": 0, "order": 1.1, "expected_order": 1}
    assert diagnostics.method_warnings({"forward": ok}, 64) == []


def test_the_report_names_extrapolation_levels_that_disagree_near_a_kink():
    """The standard angle sampled 0.01 rad from straight (acos's kink inside the extrapolated
    table's steps): the report says the levels disagreed and the small steps were used, and
    the extrapolated error stays at central differences' level instead of 90 %."""
    import numpy as np

    import constraint_lab as cl
    from constraint_lab import ops

    def near_straight(rng, n, d):
        turn = 0.01 * np.where(rng.random(n) < 0.5, -1.0, 1.0)
        X = np.zeros((n, 3, d))
        X[:, 1, 0] = 1.0
        X[:, 2, 0] = 1.0 + np.cos(turn)
        X[:, 2, 1] = np.sin(turn)
        return X @ np.swapaxes(cl.sampling.random_rotation(rng, n, d), 1, 2)

    @cl.constraint(arity=3, sampler=near_straight)
    def bend(a, b, c, rest):
        return rest - ops.acos(ops.dot(ops.normalize(b - a), ops.normalize(c - b)))

    e = report_entry(bend, 2, samples=16, seed=0)
    named = _has(e, "extrapolated: its step levels disagree at 16 of 16 rest poses")
    assert named and "no better than central differences" in named[0]
    assert e["gradient"]["extrapolated"]["max_error"] < 1e-8


def test_an_atan2_bend_without_its_wrap_is_named_a_branch_cut():
    """The new user's bend ``atan2(cross, dot) - rest``: at the near-collinear probes folded
    back, atan2 passes +-pi and C jumps by 2 pi; the report used to name the symptom
    ("central median error 1e+06 although the exact gradient is defined"), now the cause and
    the wrap, as dihedral does."""
    import constraint_lab as cl
    from constraint_lab import ops

    @cl.constraint(arity=3, dims=(2,))
    def bend(a, b, c, rest):
        u, v = b - a, c - b
        return ops.atan2(u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0], ops.dot(u, v)) - rest

    e = report_entry(bend, 2, samples=32, seed=0)
    cut = _has(e, "branch cut: C jumps by 6.28 (2 pi: an angle from atan2 passing +-pi)")
    assert len(cut) == 1 and "near-collinear probes" in cut[0]
    assert "C = atan2(sin(theta - rest), cos(theta - rest))" in cut[0] and "dihedral" in cut[0]
    assert not _has(e, "singular configurations")
    assert e["degenerate"]["near-collinear"]["jumps"]["count"] > 0
    assert e["degenerate"]["near-collinear"]["jumps"]["size"] == pytest.approx(2 * 3.141592653589793, rel=1e-3)


def test_branch_jumps_finds_jumps_of_c_and_not_kinks():
    """A sign flip (C jumps by 1) is found where the step straddles it and said as such at
    sampled poses; kinks are continuous -- |x|, and max(0, x)^2 whose one-sided difference
    shrinks with the step -- and are not jumps."""
    import numpy as np

    import constraint_lab as cl
    from constraint_lab import ops
    from constraint_lab.harness import diagnostics

    rng = np.random.default_rng(4)
    X = rng.normal(size=(10, 2, 2))
    X[:4, 0, 0] = 1e-7 * rng.normal(size=4)  # four poses within the step of the cut at a_x = 0
    flip = cl.constraint(arity=2, name="flip")(lambda a, b: ops.where(a[..., 0] > 0.0, 0.5, -0.5) + 0.0 * b[..., 0])
    jumped, size = diagnostics.branch_jumps(flip, X, {})
    assert jumped.tolist() == [True] * 4 + [False] * 6
    np.testing.assert_allclose(size[:4], 1.0)
    out = diagnostics.kink_warnings(flip, [("perturbed", X)], {}, None)
    assert out[0].startswith("branch cut: C jumps by 1 (a sign flip or a branch of the formula)")
    assert "at 4 of 10 perturbed poses" in out[0] and not any(w.startswith("kink") for w in out)
    for kinked in (
        lambda a, b: ops.abs(a[..., 0]) + b[..., 1],
        lambda a, b: ops.maximum(a[..., 0], 0.0) ** 2 + b[..., 1],
    ):
        c = cl.constraint(arity=2, name="kinked")(kinked)
        assert not diagnostics.branch_jumps(c, X, {})[0].any()
