"""Green strain of a triangle: zero under rigid motion, the textbook values under stretch and
shear, and an arbitrary material frame given through ``rest_inverse``."""

from __future__ import annotations

import numpy as np
import pytest
from stdlib_cases import random_rotation

REST = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])  # material coordinates (u, v)
M = np.linalg.inv(np.stack([REST[1] - REST[0], REST[2] - REST[0]], axis=-1))  # Dm^-1


def embed(points2d, rng, d):
    X = np.zeros((3, d))
    X[:, :2] = points2d
    return X @ random_rotation(rng, d).T + rng.normal(size=d)


@pytest.mark.parametrize("d", [2, 3])
def test_rigid_motion_has_no_strain(stdlib, d):
    c = stdlib["strain_triangle"]
    rng = np.random.default_rng(0)
    for _ in range(5):
        np.testing.assert_allclose(c.error(embed(REST, rng, d), rest_inverse=M), 0.0, atol=1e-14)


@pytest.mark.parametrize("d", [2, 3])
def test_stretch_and_shear_give_the_green_strain(stdlib, d):
    c = stdlib["strain_triangle"]
    rng = np.random.default_rng(1)
    s, t, gamma = 1.3, 0.8, 0.25
    stretched = REST * [s, t]  # F = diag(s, t): E = diag(s^2 - 1, t^2 - 1)/2
    np.testing.assert_allclose(
        c.error(embed(stretched, rng, d), rest_inverse=M), [(s * s - 1) / 2, (t * t - 1) / 2, 0.0], atol=1e-14
    )
    sheared = REST @ np.array([[1.0, 0.0], [gamma, 1.0]])  # x += gamma y: F = [[1, g], [0, 1]]
    np.testing.assert_allclose(
        c.error(embed(sheared, rng, d), rest_inverse=M), [0.0, gamma**2 / 2, gamma / 2], atol=1e-14
    )


def test_any_material_frame(stdlib):
    """A rest triangle given in a rotated material frame: strain is measured along that frame."""
    c = stdlib["strain_triangle"]
    phi = 0.7
    R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    rest = np.array([[0.2, 0.1], [1.4, 0.3], [0.5, 1.1]])
    Dm = np.stack([rest[1] - rest[0], rest[2] - rest[0]], axis=-1)
    # stretch by 1.5 along the material axis u' = R e_u
    F = R @ np.diag([1.5, 1.0]) @ R.T
    pose = rest @ F.T
    Dm_frame = R.T @ Dm  # rest edges written in the rotated frame
    E = c.error(pose, rest_inverse=np.linalg.inv(Dm_frame))
    np.testing.assert_allclose(E, [(1.5**2 - 1) / 2, 0.0, 0.0], atol=1e-13)
