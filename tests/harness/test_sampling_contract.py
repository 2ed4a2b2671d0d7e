"""harness/sampling.py against its docstrings: the random stream of ``(seed, name, d,
stream)``; the default rest-pose sampler's rounds and rejection rule (no two points close, no
three nearly collinear, no four nearly flat, thresholds relative to the length scale, halved
when a round keeps under a quarter); a user's sampler checked and its params kept; missing
params guessed in the documented order; the perturbation; the degenerate probes."""

from __future__ import annotations

import itertools
import zlib

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.errors import StopMeasuring
from constraint_lab.gradients.steps import length_scale
from constraint_lab.harness import sampling as S


def test_documented_constants():
    assert S.PERTURBATION == 0.05 and S.DEGENERATE_OFFSET == 1e-7 and S.DEGENERATE_SAMPLES == 8
    assert (S._MIN_SEPARATION, S._MIN_TRIANGLE, S._MIN_TETRAHEDRON) == (0.3, 0.08, 0.05)


# ----------------------------------------------------------------------------------- rng_for


def test_the_stream_is_seed_name_dimension_and_stream():
    for seed, name, d, stream in [(0, "distance", 2, 0), (7, "wéird", 3, 12), (3, "a", 1, 2)]:
        want = np.random.default_rng([seed, zlib.crc32(name.encode("utf-8")), d, stream]).normal(size=5)
        np.testing.assert_array_equal(S.rng_for(seed, name, d, stream).normal(size=5), want)
    np.testing.assert_array_equal(S.rng_for(4, "x", 2).normal(size=3), S.rng_for(4, "x", 2, stream=0).normal(size=3))
    np.testing.assert_array_equal(
        S.rng_for(np.int64(4), "x", np.int64(2), 1).normal(size=3), S.rng_for(4, "x", 2, 1).normal(size=3)
    )


# ------------------------------------------------------------------------ Samples, take_params


def test_samples_count_and_defaults():
    X = np.zeros((5, 2, 3))
    a, b = S.Samples(rest=X, X=X, params={}), S.Samples(rest=X, X=X, params={})
    assert a.n == 5 and a.given == () and a.notes == []
    a.notes.append("x")
    assert b.notes == []  # a fresh list each


def test_take_indexes_per_configuration_params_only():
    n = 4
    per = np.arange(8.0).reshape(n, 2)
    params = {
        "per": per,
        "scalar": 2.5,
        "zero_d": np.float64(1.5),
        "other": np.arange(3.0),
        "longer": np.arange(5.0),
        "list": [1.0, 2.0, 3.0, 4.0],
    }
    out = S.take_params(params, [2, 0], n)
    np.testing.assert_array_equal(out["per"], per[[2, 0]])
    assert out["scalar"] is params["scalar"] and out["zero_d"] is params["zero_d"]
    assert out["other"] is params["other"]  # leading axis 3, not n
    assert out["longer"] is params["longer"]  # 5, not n either
    np.testing.assert_array_equal(out["list"], [3.0, 1.0])  # anything array-like of length n
    X = np.zeros((n, 1, 2))
    s = S.Samples(rest=X, X=X, params=params)
    np.testing.assert_array_equal(s.take(slice(1, 3))["per"], per[1:3])
    assert s.take(slice(1, 3))["scalar"] == 2.5


# ---------------------------------------------------------------------------------- _shape_ok


def _reference_shape_ok(X, relax):
    """The docstring's rule written out one configuration at a time."""
    n, arity, d = X.shape
    out = []
    for x in X:
        scale = np.sqrt(np.mean(np.sum((x - x.mean(axis=0)) ** 2, axis=-1)))
        ok = all(np.linalg.norm(x[i] - x[j]) >= relax * 0.3 * scale for i, j in itertools.combinations(range(arity), 2))
        if d >= 2:
            for i, j, k in itertools.combinations(range(arity), 3):
                e1, e2 = x[j] - x[i], x[k] - x[i]
                if d == 2:
                    area2 = abs(e1[0] * e2[1] - e1[1] * e2[0])
                else:
                    area2 = np.linalg.norm(np.cross(e1, e2))
                longest = max(np.linalg.norm(e1), np.linalg.norm(e2), np.linalg.norm(x[k] - x[j]))
                ok = ok and area2 >= relax * 0.08 * longest**2
        if d == 3:
            for q in itertools.combinations(range(arity), 4):
                i, j, k, m = q
                vol6 = abs(np.dot(x[j] - x[i], np.cross(x[k] - x[i], x[m] - x[i])))
                longest = max(np.linalg.norm(x[a] - x[b]) for a, b in itertools.combinations(q, 2))
                ok = ok and vol6 >= relax * 0.05 * longest**3
        out.append(bool(ok))
    return np.array(out)


@pytest.mark.parametrize("arity, d", [(2, 1), (3, 1), (3, 2), (3, 3), (4, 2), (4, 3), (5, 3)])
@pytest.mark.parametrize("relax", [1.0, 0.5, 0.125])
def test_the_rejection_rule_on_random_configurations(arity, d, relax):
    rng = np.random.default_rng(arity * 10 + d)
    X = rng.normal(size=(120, arity, d)) * rng.uniform(0.01, 100.0, size=(120, 1, 1))
    want = _reference_shape_ok(X, relax)
    np.testing.assert_array_equal(S._shape_ok(X, relax), want)
    if arity >= 3 and relax == 1.0:
        assert 0 < want.sum() < len(want)  # the rule decides both ways on these
    np.testing.assert_array_equal(S._shape_ok(X), _reference_shape_ok(X, 1.0))  # relax 1 by default


def _one_bad(x):
    return S._shape_ok(np.asarray(x, dtype=float)[None])[0]


def test_each_test_rejects_on_its_own():
    # a near pair (0.2 of the scale apart) in an otherwise fine 1-D triple
    assert _one_bad([[0.0], [0.1], [2.0]]) == False  # noqa: E712
    assert _one_bad([[0.0], [1.0], [2.0]]) == True  # noqa: E712  (1-D: no collinearity test)
    # a flat triangle: separated points, 2 area / longest^2 = 0.05 < 0.08; and a fat one, 0.5
    assert not _one_bad([[0.0, 0.0], [2.0, 0.0], [1.0, 0.1]])
    assert _one_bad([[0.0, 0.0], [2.0, 0.0], [1.0, 1.0]])
    assert not _one_bad([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 0.0, 0.1]])  # in 3-D too
    assert _one_bad([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 0.0, 1.0]])
    # a triangle whose longest edge is the last pair's (j, k): 2 area = 1, longest^2 = 4.25
    assert _one_bad([[1.0, 1.0], [0.0, 0.0], [2.0, 0.5]])  # 0.235
    # a near-flat tetrahedron (every face fine): 6 vol / longest^3 ~ 0.0177 < 0.05
    flat = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.05]]
    assert not _one_bad(flat)
    assert _one_bad([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    assert _one_bad(np.array(flat)[:, :2].tolist() + [[2.0, 2.0]]) is not None  # 2-D: no volume
    # a 2-D square's four points have no volume test
    assert _one_bad([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])


def test_each_threshold_is_met_at_equality():
    """ "No two points close" is a separation of at least 0.3 scales, and so on: a configuration
    exactly at a threshold is kept (the floats below make each side equal, in the module's own
    arithmetic), and one a little under it is not."""
    # 2 area = 1 * 0.08 against 0.08 * longest^2 = 0.08 * 1
    X = np.array([[[0.0, 0.0], [1.0, 0.0], [0.5, 0.08]]])
    assert S._shape_ok(X)[0] and not S._shape_ok(X * [1.0, 0.99])[0]
    # |x1 - x0| = 0.3 * length scale (1-D: no other test)
    X = np.array([[[0.0], [0.26603405811465713], [2.0]]])
    assert S._shape_ok(X)[0] and not S._shape_ok(X * [[1.0], [0.999], [1.0]])[0]
    # 6 volume = h against 0.05 * longest^3 = 0.05 * (2 + h^2)^1.5
    X = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.14361461492555813]]])
    assert S._shape_ok(X)[0] and not S._shape_ok(X * [1.0, 1.0, 0.999])[0]


def test_relax_scales_every_threshold():
    pair = [[0.0], [0.1], [2.0]]  # separation 0.1 against 0.3 * 0.93 scale
    tri = [[0.0, 0.0], [2.0, 0.0], [1.0, 0.1]]  # 0.05
    tet = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.05]]  # 0.0177
    for x, passes in [(pair, 0.25), (tri, 0.5), (tet, 0.25)]:
        X = np.asarray(x, dtype=float)[None]
        assert not S._shape_ok(X, 1.0)[0] and S._shape_ok(X, passes)[0]


# --------------------------------------------------------------------------- random_rest_poses


def test_a_round_draws_normal_points_about_a_centre_in_the_unit_cube():
    n, arity, d = 10, 2, 3  # two points always pass: the first round's first n are the answer
    X = S.random_rest_poses(np.random.default_rng(5), n, arity, d)
    rng = np.random.default_rng(5)
    batch = rng.normal(size=(4 * n + 8, arity, d)) + rng.uniform(-1.0, 1.0, size=(4 * n + 8, 1, d))
    np.testing.assert_array_equal(X, batch[:n])


def _scripted(monkeypatch, passes):
    """``_shape_ok`` replaced: round r keeps the first ``passes[r]`` configurations."""
    seen = []

    def fake(batch, relax=1.0):
        seen.append((batch.copy(), relax))
        ok = np.zeros(len(batch), dtype=bool)
        ok[: passes[min(len(seen), len(passes)) - 1]] = True
        return ok

    monkeypatch.setattr(S, "_shape_ok", fake)
    return seen


def test_rounds_until_enough_and_halving_under_a_quarter(monkeypatch):
    seen = _scripted(monkeypatch, [0, 1, 2, 2, 3, 50])
    X = S.random_rest_poses(np.random.default_rng(0), 8, 3, 2)
    assert [r for _, r in seen] == [1.0, 0.5, 0.25, 0.25, 0.25]  # 2 = n / 4 is not under
    assert all(b.shape == (40, 3, 2) for b, _ in seen)
    want = np.concatenate([seen[1][0][:1], seen[2][0][:2], seen[3][0][:2], seen[4][0][:3]])
    np.testing.assert_array_equal(X, want)  # the kept ones in order, the first n


def test_a_quarter_is_of_the_count_asked_and_only_under_it_halves(monkeypatch):
    seen = _scripted(monkeypatch, [4, 6, 5, 10])  # n / 4 = 5: under it, above it, at it
    X = S.random_rest_poses(np.random.default_rng(0), 20, 3, 2)
    assert [r for _, r in seen] == [1.0, 0.5, 0.5, 0.5] and len(X) == 20


def test_more_than_enough_stops(monkeypatch):
    seen = _scripted(monkeypatch, [5, 5, 5])
    X = S.random_rest_poses(np.random.default_rng(0), 8, 2, 2)
    assert len(seen) == 2 and len(X) == 8


def test_exactly_enough_stops(monkeypatch):
    seen = _scripted(monkeypatch, [4, 4, 4])
    X = S.random_rest_poses(np.random.default_rng(0), 8, 2, 2)
    assert len(seen) == 2 and len(X) == 8


def test_after_forty_rounds_the_last_round_is_taken(monkeypatch):
    seen = _scripted(monkeypatch, [0])
    X = S.random_rest_poses(np.random.default_rng(0), 6, 3, 3)
    assert len(seen) == 40
    assert seen[-1][1] == 0.5**39
    np.testing.assert_array_equal(X, seen[-1][0][:6])


def test_default_poses_pass_the_rule_they_were_drawn_with():
    X = S.random_rest_poses(np.random.default_rng(1), 50, 4, 3)
    assert X.shape == (50, 4, 3) and np.all(S._shape_ok(X))


# ----------------------------------------------------------------------- a constraint's sampler


def _with_sampler(sampler, arity=2):
    if arity == 2:

        @cl.constraint(arity=2, sampler=sampler)
        def sampled(a, b, rest):
            return ops.norm(a - b) - rest
    else:

        @cl.constraint(arity=1, sampler=sampler)
        def sampled(p, centre: cl.Vector, radius):
            return ops.norm(p - centre) - radius

    return sampled


@pytest.mark.parametrize("exc", [ValueError("boom"), SystemExit(3), ZeroDivisionError("x")])
def test_a_sampler_that_raises_fails_the_entry_naming_it(exc):
    def sampler(rng, n, d):
        raise exc

    c = _with_sampler(sampler)
    with pytest.raises(cl.ConstraintError) as info:
        S.draw_samples(c, 2, 4, 0)
    assert str(info.value) == f"constraint 'sampled': its sampler raised {type(exc).__name__}: {exc}"
    assert info.value.constraint == "sampled" and info.value.__cause__ is exc


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), StopMeasuring()])
def test_stop_signals_pass_through_a_sampler(exc):
    def sampler(rng, n, d):
        raise exc

    with pytest.raises(type(exc)):
        S.draw_samples(_with_sampler(sampler), 2, 4, 0)


def test_the_sampler_gets_the_stream_count_and_dimension():
    calls = []

    def sampler(rng, n, d):
        calls.append((rng.normal(), n, d))
        return np.random.default_rng(0).normal(size=(n, 2, d))

    S.draw_samples(_with_sampler(sampler), 3, 5, 9)
    assert calls == [(S.rng_for(9, "sampled", 3).normal(), 5, 3)]


def test_a_pair_of_points_and_params_is_unpacked():
    def sampler(rng, n, d):
        centre = np.arange(n * d, dtype=float).reshape(n, d)
        return (centre + 2.0)[:, None, :], {"centre": centre}

    s = S.draw_samples(_with_sampler(sampler, arity=1), 2, 4, 0)
    assert s.given == ("centre",) and s.notes == []
    np.testing.assert_array_equal(s.params["centre"], np.arange(8.0).reshape(4, 2))
    np.testing.assert_allclose(s.params["radius"], np.sqrt(8.0), rtol=1e-12)


@pytest.mark.parametrize("dtype", [np.int64, np.uint8, np.float32])
def test_integer_points_are_accepted_as_floats(dtype):
    s = S.draw_samples(_with_sampler(lambda rng, n, d: np.arange(n * 2 * d).reshape(n, 2, d).astype(dtype)), 2, 3, 0)
    assert s.rest.dtype == np.float64
    np.testing.assert_array_equal(s.rest, np.arange(12.0).reshape(3, 2, 2))


@pytest.mark.parametrize(
    "out, described",
    [
        (np.zeros((4, 2, 2), dtype=bool), "bool (4, 2, 2)"),
        (np.zeros((4, 2, 2), dtype=complex), "complex128 (4, 2, 2)"),
        (np.zeros((4, 2, 3)), "float64 (4, 2, 3)"),
        (np.zeros((3, 2, 2)), "float64 (3, 2, 2)"),
        (np.zeros((4, 1, 2)), "float64 (4, 1, 2)"),
        ((np.zeros((4, 2, 2)), np.zeros((4, 2, 2))), "float64 (2, 4, 2, 2)"),  # not (X, dict)
        ((np.zeros((4, 2, 2)),), "float64 (1, 4, 2, 2)"),  # a tuple of one: not a pair
    ],
)
def test_a_wrong_sampler_result_is_described(out, described):
    with pytest.raises(cl.ConstraintError) as info:
        S.draw_samples(_with_sampler(lambda rng, n, d: out), 2, 4, 0)
    assert str(info.value) == (
        f"constraint 'sampled': its sampler returned {described}, expected a "
        "float array shaped (4, 2, 2) (or a pair (X, params))"
    )
    assert info.value.constraint == "sampled"


@pytest.mark.parametrize(
    "out, kind",
    [
        ((np.zeros((4, 2, 2)), {}, np.zeros((4, 2, 2))), "tuple"),  # three, not a pair
        ([np.zeros((4, 2, 2)), np.zeros((3, 2, 2))], "list"),
    ],
)
def test_a_ragged_sampler_result_is_refused_naming_the_constraint(out, kind):
    with pytest.raises(cl.ConstraintError) as info:
        S.draw_samples(_with_sampler(lambda rng, n, d: out), 2, 4, 0)
    assert str(info.value) == (
        f"constraint 'sampled': its sampler returned a {kind} that is not one "
        "array, expected a float array shaped (4, 2, 2) (or a pair (X, params))"
    )
    assert info.value.constraint == "sampled" and isinstance(info.value.__cause__, ValueError)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_sampled_points_are_refused(bad):
    def sampler(rng, n, d):
        X = np.ones((n, 2, d))
        X[-1, -1, -1] = bad
        return X

    with pytest.raises(
        cl.ConstraintError,
        match=r"^constraint 'sampled': its sampler returned NaN or "
        r"inf positions$",
    ) as info:
        S.draw_samples(_with_sampler(sampler), 2, 4, 0)
    assert info.value.constraint == "sampled"


# ----------------------------------------------------------------------------- _default_params


@cl.constraint(arity=2, dims=(2,))
def many(a, b, rest, k, normal: cl.Vector, M: cl.Matrix, optional=3.0):
    return k * (ops.dot(a - b, normal) + M[..., 0, 0]) - rest


def test_surplus_params_are_guessed_vectors_and_matrices_first_then_scalars_last_first():
    rng = np.random.default_rng(2)
    out, note = S._default_params(many, rng, 5, 2, {})
    assert list(out) == ["normal", "M", "k"]  # rest: the one row is left to solve
    ref = np.random.default_rng(2)
    v = ref.normal(size=(5, 2))
    np.testing.assert_array_equal(out["normal"], v / np.linalg.norm(v, axis=-1, keepdims=True))
    np.testing.assert_array_equal(out["M"], np.eye(2) + 0.1 * ref.normal(size=(5, 2, 2)))
    np.testing.assert_array_equal(out["k"], np.ones(5))
    assert note == (
        "params M, k, normal cannot be solved from the pose (1 equation(s)); sampled "
        "with 1.0 for scalars (give a sampler= to choose them)"
    )


def test_other_array_params_are_the_identity_of_their_last_two_axes_plus_noise():
    @cl.constraint(arity=2, dims=(3,))
    def shaped(a, b, rest, A: (2, "d"), T: (2, "d", "d")):
        return ops.norm(a - b) + A[..., 0, 0] + T[..., 0, 0, 0] - rest

    out, _ = S._default_params(shaped, np.random.default_rng(1), 4, 3, {})
    assert list(out) == ["A", "T"]
    ref = np.random.default_rng(1)
    np.testing.assert_array_equal(out["A"], np.eye(2, 3) + 0.1 * ref.normal(size=(4, 2, 3)))
    np.testing.assert_array_equal(out["T"], np.eye(3) + 0.1 * ref.normal(size=(4, 2, 3, 3)))


def test_a_given_param_is_not_guessed():
    out, note = S._default_params(many, np.random.default_rng(0), 3, 2, {"normal": np.ones(2), "M": np.eye(2)})
    assert list(out) == ["k"] and note == (
        "param k cannot be solved from the pose (1 equation(s)); sampled with 1.0 for scalars "
        "(give a sampler= to choose them)"
    )


def test_as_many_unknowns_as_rows_or_none_guess_nothing():
    @cl.constraint(arity=2)
    def nothing(a, b):
        return ops.norm(a - b) - 1.0

    @cl.constraint(arity=2)
    def only_optional(a, b, rest=1.0):
        return ops.norm(a - b) - rest

    @cl.constraint(arity=2, rows=2, dims=(2,))
    def two(a, b, rest: cl.Vector):
        return (a - b) - rest

    for c in (nothing, only_optional, two):
        assert S._default_params(c, np.random.default_rng(0), 4, 2, {}) == ({}, None)
    assert S._default_params(
        many, np.random.default_rng(0), 4, 2, {"k": 1.0, "normal": np.ones(2), "M": np.eye(2)}
    ) == ({}, None)


def test_vectors_that_leave_exactly_the_rows_are_not_noted():
    @cl.constraint(arity=1)
    def halfplane(p, normal: cl.Vector, offset):
        return ops.dot(p, normal) - offset

    out, note = S._default_params(halfplane, np.random.default_rng(0), 4, 3, {})
    assert list(out) == ["normal"] and note is None
    s = S.draw_samples(halfplane, 3, 4, 0)
    assert s.notes == [] and s.given == ("normal",)


def test_too_few_unknowns_are_all_guessed_and_noted():
    @cl.constraint(arity=2, rows=3, dims=(2,))
    def short(a, b, normal: cl.Vector):
        return ops.stack([ops.dot(a - b, normal), a[..., 0], b[..., 0]])

    out, note = S._default_params(short, np.random.default_rng(0), 4, 2, {})
    assert list(out) == ["normal"]
    assert note == (
        "param normal cannot be solved from the pose (3 equation(s)); sampled with "
        "random unit vectors (give a sampler= to choose them)"
    )

    @cl.constraint(arity=2, rows=3, dims=(2,))
    def scaled(a, b, scale, shift):
        return ops.stack([scale * (a - b)[..., 0], shift + a[..., 1], b[..., 0]])

    out, note = S._default_params(scaled, np.random.default_rng(0), 4, 2, {})
    assert list(out) == ["shift", "scale"]  # last declared first
    assert note == (
        "params scale, shift cannot be solved from the pose (3 equation(s)); sampled "
        "with 1.0 for scalars (give a sampler= to choose them)"
    )


# -------------------------------------------------------------------------------- draw_samples


def test_draw_samples_is_rest_then_guesses_then_the_perturbation_from_one_stream():
    n, d = 6, 2
    s = S.draw_samples(many, d, n, 4)
    rng = S.rng_for(4, "many", d)
    rest = S.random_rest_poses(rng, n, 2, d)
    guessed, note = S._default_params(many, rng, n, d, {})
    X = rest + S.PERTURBATION * length_scale(rest)[:, None, None] * rng.normal(size=rest.shape)
    np.testing.assert_array_equal(s.rest, rest)
    np.testing.assert_array_equal(s.X, X)
    assert s.given == ("normal", "M", "k") and s.notes == [note] and s.n == n
    for k in ("normal", "M", "k"):
        np.testing.assert_array_equal(s.params[k], guessed[k])
    assert set(s.params) == {"rest", "k", "normal", "M", "optional"}
    assert np.max(np.abs(many.error(s.rest, **s.params))) < 1e-12  # rest solved: C(rest) = 0
    for v in s.params.values():
        if isinstance(v, np.ndarray):
            assert not v.flags.writeable  # an error function cannot edit them in place


def test_a_samplers_points_are_checked_as_points():
    s = S.draw_samples(_with_sampler(lambda rng, n, d: np.ones((n, 2, d)) * np.arange(2)[None, :, None]), 3, 2, 0)
    np.testing.assert_array_equal(s.rest, np.ones((2, 2, 3)) * np.arange(2)[None, :, None])
    assert not s.rest.flags.writeable or s.rest.dtype == float


# ---------------------------------------------------------------------------- degenerate probes


@pytest.mark.parametrize(
    "arity, d, kinds",
    [
        (1, 2, []),
        (1, 3, []),
        (2, 2, ["coincident"]),
        (2, 3, ["coincident"]),
        (3, 2, ["coincident", "near-collinear"]),
        (3, 3, ["coincident", "near-collinear"]),
        (4, 2, ["coincident", "near-collinear"]),
        (4, 3, ["coincident", "near-collinear", "near-flat"]),
        (5, 3, ["coincident", "near-collinear", "near-flat"]),
        (5, 1, ["coincident", "near-collinear"]),
    ],
)
def test_degenerate_kinds(arity, d, kinds):
    assert S.degenerate_kinds(arity, d) == kinds


@pytest.fixture(scope="module")
def dihedral_samples(stdlib):
    return S.draw_samples(stdlib["dihedral"], 3, 12, 0)


STREAM = {"coincident": 1, "near-collinear": 2, "near-flat": 3}


@pytest.mark.parametrize("kind", ["coincident", "near-collinear", "near-flat"])
def test_a_probe_is_the_singular_pose_plus_relative_noise(dihedral_samples, kind):
    s = dihedral_samples
    X0, params = S.degenerate_probe(kind, s, 5, "probe", offset=0.0)
    X, params1 = S.degenerate_probe(kind, s, 5, "probe")
    rest = s.rest[:8]
    assert X.shape == X0.shape == (8, 4, 3)
    noise = S.rng_for(5, "probe", 3, stream=STREAM[kind]).normal(size=rest.shape)
    np.testing.assert_allclose(
        X - X0, S.DEGENERATE_OFFSET * length_scale(rest)[:, None, None] * noise, rtol=1e-6, atol=1e-15
    )
    X2, _ = S.degenerate_probe(kind, s, 5, "probe", offset=1e-3)
    np.testing.assert_allclose(X2 - X0, 1e4 * (X - X0), rtol=1e-6, atol=1e-15)
    for p in (params, params1):
        np.testing.assert_array_equal(p["rest"], s.params["rest"][:8])


def test_every_kind_has_its_stream_and_an_unknown_kind_is_named(dihedral_samples):
    assert S.DEGENERATE_KINDS == tuple(STREAM)
    with pytest.raises(
        ValueError,
        match=r"^unknown degenerate probe 'near-round' \(one of coincident, "
        r"near-collinear, near-flat\)$",
    ):
        S.degenerate_probe("near-round", dihedral_samples, 5, "probe")


def test_coincident_moves_point_1_onto_point_0(dihedral_samples):
    s = dihedral_samples
    X0, _ = S.degenerate_probe("coincident", s, 5, "probe", offset=0.0)
    rest = s.rest[:8]
    np.testing.assert_array_equal(X0[:, 1], rest[:, 0])
    np.testing.assert_array_equal(X0[:, [0, 2, 3]], rest[:, [0, 2, 3]])


def _singular_pose(kind, s):
    """The probe at offset 0, the rest poses it is built from, their centroids, and the unit
    direction of the probe's stream (drawn after the noise): the line's, or the plane's normal."""
    X0, _ = S.degenerate_probe(kind, s, 5, "probe", offset=0.0)
    rest = s.rest[:8]
    rng = S.rng_for(5, "probe", rest.shape[-1], stream=STREAM[kind])
    rng.normal(size=rest.shape)  # the noise is drawn first
    u = rng.normal(size=(len(rest), 1, rest.shape[-1]))
    return X0, rest, rest.mean(axis=1, keepdims=True), u / np.linalg.norm(u, axis=-1, keepdims=True)


def test_near_collinear_projects_onto_a_random_line_through_the_centroid(dihedral_samples):
    X0, rest, centre, u = _singular_pose("near-collinear", dihedral_samples)
    want = centre + np.sum((rest - centre) * u, axis=-1, keepdims=True) * u
    np.testing.assert_allclose(X0, want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(X0.mean(axis=1, keepdims=True), centre, atol=1e-12)
    sv = np.linalg.svd(X0 - centre, compute_uv=False)
    assert np.all(sv[:, 1] < 1e-12 * sv[:, 0])


def test_near_flat_projects_onto_a_random_plane_through_the_centroid(dihedral_samples):
    X0, rest, centre, nrm = _singular_pose("near-flat", dihedral_samples)
    want = rest - np.sum((rest - centre) * nrm, axis=-1, keepdims=True) * nrm
    np.testing.assert_allclose(X0, want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.sum((X0 - centre) * nrm, axis=-1), 0.0, atol=1e-12)


def test_fewer_samples_than_probes_use_them_all(stdlib):
    s = S.draw_samples(stdlib["angle"], 2, 3, 0)
    X, params = S.degenerate_probe("near-collinear", s, 0, "angle")
    assert X.shape == (3, 3, 2)
    np.testing.assert_array_equal(params["rest"], s.params["rest"])


def test_an_unknown_probe_is_a_value_error(dihedral_samples):
    with pytest.raises(ValueError):
        S.degenerate_probe("sideways", dihedral_samples, 0, "x")
