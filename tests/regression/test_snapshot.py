"""regression/snapshot.py: the value snapshot a baseline keeps (C and the exact gradient at a
few fixed perturbed poses), what it catches (a changed formula that stays accurate) and what
it lets through (the same formula, rounded on another machine; a changed sampler)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.harness.sampling import draw_samples
from constraint_lab.regression import snapshot


@cl.constraint(arity=3, name="bend")
def bend(a, b, c, rest):
    return rest - ops.acos(ops.dot(ops.normalize(b - a), ops.normalize(c - b)))


def _as(name, fn, **kw):
    return cl.constraint(arity=3, name=name, **kw)(fn)


def test_the_snapshot_is_the_harness_perturbed_poses_their_params_c_and_the_exact_gradient():
    snap = snapshot.take(bend, 3, 64, 0)
    s = draw_samples(bend, 3, 64, 0)
    X = np.array(snap["poses"])
    assert X.shape == (snapshot.POSES, 3, 3) and np.array_equal(X, s.X[: snapshot.POSES])  # perturbed, not rest
    assert not np.allclose(X, s.rest[: snapshot.POSES])
    np.testing.assert_array_equal(snap["params"]["rest"], np.asarray(s.params["rest"])[: snapshot.POSES])
    np.testing.assert_array_equal(np.array(snap["values"])[:, 0], bend.error(X, rest=np.array(snap["params"]["rest"])))
    exact = bend.symbolic(3).gradient(X, rest=np.array(snap["params"]["rest"]))
    np.testing.assert_allclose(np.array(snap["gradient"])[:, 0], exact, rtol=1e-13)
    snapshot.validate(snap, 3, "here")  # what a baseline reads back


def test_the_same_formula_passes_and_a_changed_one_that_stays_accurate_fails():
    snap = snapshot.take(bend, 3, 64, 0)
    assert snapshot.compare(bend, 3, snap) == []
    doubled = _as(
        "bend", lambda a, b, c, rest: 2.0 * (rest - ops.acos(ops.dot(ops.normalize(b - a), ops.normalize(c - b))))
    )
    got = snapshot.compare(doubled, 3, snap)
    assert [f.metric for f in got] == ["values.C", "values.gradient"]
    assert got[0].regressed and got[0].note.startswith(
        "the error function's values changed at baseline poses: C moved at 4 of 4 poses"
    )


def test_rounding_within_the_tolerance_passes_and_beyond_it_fails():
    snap = snapshot.take(bend, 3, 64, 0)
    base = np.array(snap["values"])
    grad = np.array(snap["gradient"])
    L = cl.gradients.steps.length_scale(np.array(snap["poses"]))
    allowed = snapshot.VALUE_RTOL * np.abs(base[:, 0]) + snapshot.VALUE_RTOL * L * np.linalg.norm(
        grad.reshape(4, -1), axis=1
    )
    within, beyond = copy.deepcopy(snap), copy.deepcopy(snap)
    within["values"] = (base + 0.5 * allowed[:, None]).tolist()
    beyond["values"] = (base + 2.0 * allowed[:, None]).tolist()
    assert snapshot.compare(bend, 3, within) == []
    assert [f.metric for f in snapshot.compare(bend, 3, beyond)] == ["values.C"]


def test_a_changed_sampler_reads_the_stored_poses_not_new_ones():
    snap = snapshot.take(bend, 3, 64, 0)
    resampled = _as(
        "bend",
        bend.fn,
        sampler=lambda rng, n, d: rng.normal(size=(n, 3, d)) * 5.0,  # another sampler, same formula
    )
    assert snapshot.compare(resampled, 3, snap) == []


def test_a_constraint_that_cannot_be_evaluated_at_the_poses_any_more_says_why():
    snap = snapshot.take(bend, 3, 64, 0)
    four = cl.constraint(arity=4, name="bend")(lambda a, b, c, d, rest: ops.norm(d - a) - rest)
    assert "the baseline's poses have 3 points, the constraint now takes 4" in snapshot.compare(four, 3, snap)[0].note
    renamed = _as("bend", lambda a, b, c, angle: angle - ops.norm(c - a))
    assert "come with params rest, the constraint now takes angle" in snapshot.compare(renamed, 3, snap)[0].note
    rows = cl.constraint(arity=3, name="bend", rows=2)(
        lambda a, b, c, rest: ops.stack([rest - ops.norm(b - a), rest - ops.norm(c - b)])
    )
    assert "returns 2 row(s), the baseline holds 1" in snapshot.compare(rows, 3, snap)[0].note


def test_an_untraceable_constraint_keeps_no_gradient_and_its_floor_is_the_length_scale():
    def branchy(a, b, c, rest):
        d = ops.norm(c - a)
        if bool((d + a[..., 0] > -1e9).all()):  # a Python branch sympy cannot decide: not traceable
            return d - rest
        return rest - d

    c = _as("branchy", branchy)
    snap = snapshot.take(c, 2, 16, 0)
    assert snap["gradient"] is None
    assert snapshot.compare(c, 2, snap) == []


@pytest.mark.parametrize(
    "mutate, words",
    [
        (lambda s: s.update(extra=1), "has unknown key 'extra'"),
        (lambda s: s.pop("values"), "has no 'values'"),
        (lambda s: s.update(poses=[[[0.0, 0.0]] * 3] * 4), "in 3D, got shape (4, 3, 2)"),
        (lambda s: s.update(poses=[[[0.0, 0.0, "x"]] * 3] * 4), "must hold only numbers"),
        (lambda s: s.update(poses=[[[0.0, 0.0, True]] * 3] * 4), "must hold only numbers"),
        (lambda s: s.update(poses=[[[0.0, 0.0, 0.0]] * 3] * 4 + [[[0.0, 0.0]] * 3]), "ragged"),
        (lambda s: s.update(poses=[[[0.0, 0.0, 0.0]] * 3] * 17), "1 to 16 poses"),
        (lambda s: s.update(values=[[1.0]] * 3), "one row per pose (4)"),
        (lambda s: s["params"].update(rest=[1.0] * 5), "one value per pose (4)"),
        (lambda s: s.update(gradient=[[[[0.0] * 3] * 3]] * 3), "snapshot.gradient must be shaped (4, 1, 3, 3)"),
        (lambda s: s.update(params=[1.0]), "must be an object of at most 64 params"),
    ],
)
def test_a_snapshot_is_untrusted_input(mutate, words):
    snap = snapshot.take(bend, 3, 64, 0)
    mutate(snap)
    with pytest.raises(ValueError, match=None) as info:
        snapshot.validate(snap, 3, "constraint 'bend' dim 3")
    assert words in str(info.value) and str(info.value).startswith("constraint 'bend' dim 3:")
