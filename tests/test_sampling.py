"""``cl.sampling.random_rotation``: rotations, uniform over SO(d) (or O(d)), one fixed draw."""

from __future__ import annotations

import numpy as np
import pytest

import constraint_lab as cl

N = 4000


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("proper", [True, False])
def test_orthogonal_and_proper_when_asked(d, proper):
    R = cl.sampling.random_rotation(np.random.default_rng(3), N, d, proper=proper)
    assert R.shape == (N, d, d)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(d), R.shape), atol=1e-12)
    det = np.linalg.det(R)
    np.testing.assert_allclose(np.abs(det), 1.0, atol=1e-12)
    if proper:
        assert np.all(det > 0)
    else:  # Haar over O(d): both components, about equally often
        assert abs(np.mean(det > 0) - 0.5) < 0.05


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("proper", [True, False])
def test_uniform_moments(d, proper):
    """Haar measure: E[R] = 0 and a turned unit vector has E[u u^T] = I/d.  A plain QR of a
    Gaussian matrix (no sign correction) is biased: its mean entries reach ~0.5."""
    R = cl.sampling.random_rotation(np.random.default_rng(5), N, d, proper=proper)
    sigma = np.sqrt(1.0 / d / N)  # standard error of one mean entry
    assert np.abs(R.mean(axis=0)).max() < 6 * sigma
    u = R[:, :, 0]
    np.testing.assert_allclose(np.einsum("ni,nj->ij", u, u) / N, np.eye(d) / d, atol=0.03)
    q, _ = np.linalg.qr(np.random.default_rng(5).normal(size=(N, d, d)))
    assert np.abs(q.mean(axis=0)).max() > 20 * sigma  # the test can see the bias it guards


def test_draws_exactly_one_gaussian_block():
    """Samplers' random streams (and so the committed baseline) depend on what it draws."""
    a, b = np.random.default_rng(11), np.random.default_rng(11)
    cl.sampling.random_rotation(a, 7, 3)
    b.normal(size=(7, 3, 3))
    assert a.normal() == b.normal()
