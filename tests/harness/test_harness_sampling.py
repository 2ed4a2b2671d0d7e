"""Seeded sampling: rest poses satisfy C = 0, perturbed ones do not, samplers are honoured,
degenerate probes are degenerate, and streams depend only on (seed, name, d)."""

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab.gradients.steps import length_scale
from constraint_lab.harness import sampling


def test_rest_pose_satisfies_the_constraint_and_perturbation_breaks_it(stdlib):
    c = stdlib["angle"]
    s = sampling.draw_samples(c, 3, 32, seed=1)
    assert s.rest.shape == s.X.shape == (32, 3, 3)
    assert np.max(np.abs(c.error(s.rest, **s.params))) < 1e-12
    assert np.median(np.abs(c.error(s.X, **s.params))) > 1e-3
    rms = np.sqrt(np.mean((s.X - s.rest) ** 2, axis=(1, 2))) / length_scale(s.rest)
    assert 0.5 * sampling.PERTURBATION < np.median(rms) < 2 * sampling.PERTURBATION


def test_default_rest_poses_are_well_shaped(rng):
    X = sampling.random_rest_poses(rng, 200, 4, 3)
    assert X.shape == (200, 4, 3)
    assert np.all(sampling._shape_ok(X))
    # and the filter does reject degenerate ones
    flat = X.copy()
    flat[..., 2] = 0.0
    assert not np.any(sampling._shape_ok(flat))


def test_same_seed_same_samples_and_streams_are_per_constraint(stdlib):
    c = stdlib["distance"]
    a = sampling.draw_samples(c, 2, 16, seed=7)
    b = sampling.draw_samples(c, 2, 16, seed=7)
    other = sampling.draw_samples(c, 2, 16, seed=8)
    np.testing.assert_array_equal(a.X, b.X)
    assert not np.allclose(a.X, other.X)
    assert not np.allclose(sampling.draw_samples(c, 3, 16, seed=7).X[..., :2], a.X)


def test_sampler_params_are_kept_and_missing_ones_solved(cases):
    c = cases.circle
    s = sampling.draw_samples(c, 2, 10, seed=0)
    assert s.given == ("centre",)
    np.testing.assert_allclose(s.params["radius"], 2.0, rtol=1e-12)
    assert s.params["centre"].shape == (10, 2)


def test_a_sampler_returning_the_wrong_shape_is_named():
    @cl.constraint(arity=2, sampler=lambda rng, n, d: np.zeros((n, 3, d)))
    def bad_sampler(a, b, rest):
        return cl.ops.norm(a - b) - rest

    with pytest.raises(cl.ConstraintError, match="bad_sampler.*sampler returned.*expected"):
        sampling.draw_samples(bad_sampler, 2, 4, seed=0)


def test_unsolvable_vector_params_get_random_unit_vectors():
    @cl.constraint(arity=1)
    def halfplane(p, normal: cl.Vector, offset):
        return cl.ops.dot(p, normal) - offset

    s = sampling.draw_samples(halfplane, 3, 8, seed=0)
    np.testing.assert_allclose(np.linalg.norm(s.params["normal"], axis=-1), 1.0)
    assert np.max(np.abs(halfplane.error(s.rest, **s.params))) < 1e-12


@pytest.mark.parametrize("kind", ["coincident", "near-collinear", "near-flat"])
def test_degenerate_probes_are_within_the_offset_of_the_singularity(stdlib, kind):
    c = stdlib["dihedral"]
    s = sampling.draw_samples(c, 3, 16, seed=0)
    X, params = sampling.degenerate_probe(kind, s, seed=0, name=c.name)
    assert X.shape == (sampling.DEGENERATE_SAMPLES, 4, 3)
    L = length_scale(X)
    if kind == "coincident":
        gap = np.linalg.norm(X[:, 0] - X[:, 1], axis=-1) / L
    else:
        centred = X - X.mean(axis=1, keepdims=True)
        sv = np.linalg.svd(centred, compute_uv=False)  # (m, 3)
        gap = sv[:, 1 if kind == "near-collinear" else 2] / L
    assert np.all(gap < 20 * sampling.DEGENERATE_OFFSET)
    assert np.all(gap > 0)


def test_degenerate_kinds_depend_on_arity_and_dim():
    assert sampling.degenerate_kinds(1, 3) == []
    assert sampling.degenerate_kinds(2, 2) == ["coincident"]
    assert sampling.degenerate_kinds(4, 2) == ["coincident", "near-collinear"]
    assert sampling.degenerate_kinds(4, 3) == ["coincident", "near-collinear", "near-flat"]


def test_surplus_scalar_params_are_set_to_one_and_noted():
    @cl.constraint(arity=2)
    def spring(a, b, rest, stiffness):
        return stiffness * (cl.ops.norm(a - b) - rest)

    s = sampling.draw_samples(spring, 2, 6, seed=0)
    np.testing.assert_array_equal(s.params["stiffness"], 1.0)  # the last one is guessed
    assert np.max(np.abs(spring.error(s.rest, **s.params))) < 1e-12  # rest is still solved
    assert s.notes == [
        "param stiffness cannot be solved from the pose (1 equation(s)); sampled "
        "with 1.0 for scalars (give a sampler= to choose them)"
    ]


def test_too_few_params_for_the_rows_are_all_guessed():
    @cl.constraint(arity=2, rows=2, dims=(2,))
    def offset(a, b, scale):
        return scale[..., None] * (a - b)

    s = sampling.draw_samples(offset, 2, 6, seed=0)
    np.testing.assert_array_equal(s.params["scale"], 1.0)
    assert len(s.notes) == 1


def test_many_points_still_sample_quickly(rng):
    X = sampling.random_rest_poses(rng, 64, 9, 3)
    assert X.shape == (64, 9, 3) and np.all(np.isfinite(X))
