"""A satisfied constraint never moves, under every gradient method (DESIGN.md, "Solver").

The peers' repro: an energy-type constraint at its rest shape (a Green-strain energy of an
unstrained triangle: ``C = 0`` and ``grad C = 0``) under complex step got ``C ~ -7e-41``
from the complex-step value and a gradient of the same order, and their ratio moved a
particle by 0.75 of the triangle's size.  Now complex step takes ``C`` from the real
evaluation, and a gradient at rounding level against ``C`` is no gradient
(``solver.kernel.zero_gradient``), on numpy and on Warp."""

from __future__ import annotations

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.gradients import METHODS
from constraint_lab.harness.sampling import draw_samples


@cl.constraint(arity=3)
def strain_energy(a, b, c, rest_inverse: (2, 2)):
    """Green-strain energy of a triangle, E00^2 + E11^2 + 2 E01^2: zero with a zero gradient
    at its rest shape (the energy form of plugins/strain_triangle.py)."""
    e1, e2 = b - a, c - a
    g00, g01, g11 = ops.dot(e1, e1), ops.dot(e1, e2), ops.dot(e2, e2)
    m00, m01 = rest_inverse[..., 0, 0], rest_inverse[..., 0, 1]
    m10, m11 = rest_inverse[..., 1, 0], rest_inverse[..., 1, 1]
    s00 = m00 * m00 * g00 + 2.0 * m00 * m10 * g01 + m10 * m10 * g11
    s11 = m01 * m01 * g00 + 2.0 * m01 * m11 * g01 + m11 * m11 * g11
    s01 = m00 * m01 * g00 + (m00 * m11 + m10 * m01) * g01 + m10 * m11 * g11
    e00, e11, e01 = 0.5 * (s00 - 1.0), 0.5 * (s11 - 1.0), 0.5 * s01
    return e00 * e00 + e11 * e11 + 2.0 * e01 * e01


def _unstrained(d: int):
    """Triangles at their rest shape in material (grid) coordinates, as the cloth scene
    makes them: C = 0 exactly and grad C = 0.  Positions (3 k, d), indices, rest_inverse."""
    flats = [
        [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
        [[0.25, 0.25], [0.75, 0.25], [0.25, 0.75]],
        [[0.0, 0.0], [1.0, 0.0], [0.5, 0.75]],
        [[2.0, 1.0], [2.0, 1.5], [1.5, 1.0]],
    ]
    x = np.zeros((3 * len(flats), d))
    x[:, :2] = np.concatenate(flats)
    tris = np.arange(3 * len(flats)).reshape(-1, 3)
    e = x[tris, :2]
    Dm = np.stack([e[:, 1] - e[:, 0], e[:, 2] - e[:, 0]], axis=-1)
    return x, tris, np.linalg.inv(Dm)


@pytest.mark.parametrize("compliance", [0.0, 1e-3])
@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("method", list(METHODS))
def test_an_unstrained_energy_never_moves(method, d, compliance):
    x, tris, rest_inverse = _unstrained(d)
    assert np.all(strain_energy.error(x[tris], rest_inverse=rest_inverse) == 0.0)
    scene = cl.Scene(x.copy())
    scene.add(strain_energy, tris, compliance=compliance, rest_inverse=rest_inverse)
    solver = cl.Solver(scene, gradient=method)
    solver.project(iterations=5)
    solver.step(1e-3)  # no gravity: the step only projects and updates velocities
    assert np.array_equal(scene.positions, x), method
    assert np.all(scene.velocities == 0.0), method


def test_the_complex_step_value_is_the_real_evaluation():
    """Bit for bit, and in particular 0 where the function is 0 (Re f(x + ih) was -7e-41)."""
    from constraint_lab.gradients import value_and_gradient

    x, tris, rest_inverse = _unstrained(3)
    X = x[tris]
    C, _ = value_and_gradient(strain_energy, X, {"rest_inverse": rest_inverse}, "complex")
    assert np.array_equal(C[:, 0], strain_energy.error(X, rest_inverse=rest_inverse))
    rng = np.random.default_rng(2)
    X = X + 0.05 * rng.normal(size=X.shape)
    C, _ = value_and_gradient(strain_energy, X, {"rest_inverse": rest_inverse}, "complex")
    assert np.array_equal(C[:, 0], strain_energy.error(X, rest_inverse=rest_inverse))


@pytest.mark.parametrize("method", list(METHODS))
def test_the_standard_library_at_rest_moves_by_rounding_at_most(stdlib, method):
    """Every shipped constraint at the sampled rest poses where it is satisfied (params solved
    there, C = 0 to rounding; a box's sampler also puts points outside): five projections move
    no point by more than 1e-12 of the pose's size."""
    from constraint_lab.gradients.steps import length_scale
    from constraint_lab.solver.scene import instance_violations

    for name, c in stdlib.items():
        for d in c.dims:
            s = draw_samples(c, d, 16, 1)
            L = length_scale(s.rest)
            satisfied = instance_violations(c.kind, c.evaluate(s.rest, s.params)) <= 1e-13 * L
            rest = s.rest[satisfied]
            n = len(rest)
            params = {k: np.asarray(v)[satisfied] if np.ndim(v) else v for k, v in s.params.items()}
            scene = cl.Scene(rest.reshape(-1, d))
            scene.add(c, np.arange(n * c.arity).reshape(n, c.arity), **params)
            cl.Solver(scene, gradient=method).project(iterations=5)
            moved = np.abs(scene.positions.reshape(rest.shape) - rest).max(axis=(1, 2))
            assert n >= 8 and np.all(moved <= 1e-12 * L[satisfied]), (name, d, method, n, moved.max())


def test_on_warp_every_method_it_has_leaves_an_unstrained_energy_alone():
    wp = pytest.importorskip("warp")  # noqa: F841 - the backend needs it
    from constraint_lab.solver.warp import WarpBackend

    x, tris, rest_inverse = _unstrained(3)
    for method in WarpBackend.GRADIENTS:
        for compliance in (0.0, 1e-3):
            scene = cl.Scene(x.copy())
            scene.add(strain_energy, tris, compliance=compliance, rest_inverse=rest_inverse)
            cl.Solver(scene, gradient=method, backend="warp", device="cpu").project(iterations=5)
            assert np.array_equal(scene.positions, x), (method, compliance)


on_warp = pytest.mark.xdist_group("warp")
test_on_warp_every_method_it_has_leaves_an_unstrained_energy_alone = on_warp(
    test_on_warp_every_method_it_has_leaves_an_unstrained_energy_alone
)
