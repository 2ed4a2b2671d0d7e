"""The kernel's promise "nothing non-finite ever reaches the positions", with each guard
triggered on purpose, and Jacobi's under-relaxation around a pinned hub by hand."""

from __future__ import annotations

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.solver.kernel import xpbd_update

HUGE = 1e250


def scalar_case(C_bad, g_bad, w_bad):
    """Two instances of a 2-point, 1-D constraint: instance 0 crafted to trip a guard,
    instance 1 ordinary (C = 1, gradient (1, -1), unit masses: dlam = -1/2, dx = (-1/2, 1/2))."""
    C = np.array([[C_bad], [1.0]])
    G = np.array([[[[g_bad[0]], [g_bad[1]]]], [[[1.0], [-1.0]]]])  # (k, rows, arity, d)
    wT = np.array([[w_bad[0], 1.0], [w_bad[1], 1.0]])  # (arity * d, k)
    return C, G, wT


@pytest.mark.parametrize(
    "C_bad,g_bad,w_bad,why",
    [
        (np.nan, (1.0, -1.0), (1.0, 1.0), "NaN value"),
        (np.inf, (1.0, -1.0), (1.0, 1.0), "infinite value"),
        (1.0, (np.nan, 1.0), (1.0, 1.0), "NaN gradient"),
        (1.0, (0.0, 0.0), (1.0, 1.0), "zero gradient (coincident points)"),
        (1.0, (1.0, -1.0), (0.0, 0.0), "all particles pinned"),
        (1.0, (1e-160, 0.0), (1.0, 1.0), "gradient norm below DEGENERATE: C/|g| would overflow"),
        # |g|^2 = 9e-302 is below DEGENERATE though dlam = -1e-10 / 9e-302 ~ -1e291 is finite:
        # only the DEGENERATE test stops a jump of |dx| = 3e-151 * 1e291 ~ 3e140
        (1e-10, (3e-151, 0.0), (1.0, 1.0), "a step only the DEGENERATE threshold stops"),
        (1e300, (1e-10, 0.0), (1.0, 1.0), "dlam overflows"),
        # dlam = -C / (w_b g_b^2) = -1e250 is finite, but the light particle's dx = w_a g_a dlam =
        # 1e100 * -1e250 is not: the last guard, after the multiplication
        (HUGE, (1e-200, 1.0), (1e300, 1.0), "the correction overflows"),
    ],
)
@pytest.mark.parametrize("inequality", [False, True])
def test_scalar_guards_skip_only_the_bad_instance(C_bad, g_bad, w_bad, why, inequality):
    C, G, wT = scalar_case(-abs(C_bad) if inequality else C_bad, g_bad, w_bad)
    C[1] = -1.0 if inequality else 1.0  # violated: an inequality projects only while C < 0
    lam = np.zeros((2, 1))
    dx = xpbd_update(C, G, wT, lam, inequality=inequality)
    assert np.isfinite(dx).all() and np.isfinite(lam).all(), why
    assert dx[:, 0].tolist() == [0.0, 0.0] and lam[0, 0] == 0.0, why
    s = -1.0 if inequality else 1.0
    np.testing.assert_allclose(dx[:, 1], [-0.5 * s, 0.5 * s]), why
    assert lam[1, 0] == pytest.approx(-0.5 * s)


@pytest.mark.parametrize(
    "C_bad,g_bad,w_bad,why",
    [
        ((np.nan, 1.0), 1.0, 1.0, "NaN value"),
        ((1.0, np.inf), 1.0, 1.0, "infinite value"),
        ((1.0, 1.0), 0.0, 1.0, "zero Jacobian"),
        ((1.0, 1.0), 1.0, 0.0, "pinned"),
        # rows as good as parallel: the 2x2 system is singular to working precision
        ("parallel", 1.0, 1.0, "singular block system"),
        # A = w g^2 I = I is well conditioned and dlam = -1e300 finite, but dx = w g dlam =
        # 1e10 * -1e300 overflows
        ((1e300, 1e300), 1e-10, 1e20, "the correction overflows"),
    ],
)
def test_vector_guards_skip_only_the_bad_instance(C_bad, g_bad, w_bad, why):
    # one point in 2-D, rows = 2: instance 0 crafted, instance 1 an attachment-like identity
    # Jacobian with C = (1, 2), unit mass: dx = -C, dlam = -C
    G = np.zeros((2, 2, 1, 2))
    G[1, :, 0, :] = np.eye(2)
    if C_bad == "parallel":
        C0 = (1.0, 1.0)
        G[0, 0, 0] = [1.0, 0.0]
        G[0, 1, 0] = [1.0, 1e-9]
    else:
        C0 = C_bad
        G[0, :, 0, :] = g_bad * np.eye(2)
    C = np.array([C0, [1.0, 2.0]])
    wT = np.array([[w_bad, 1.0], [w_bad, 1.0]])
    lam = np.zeros((2, 2))
    dx = xpbd_update(C, G, wT, lam)
    assert np.isfinite(dx).all() and np.isfinite(lam).all(), why
    assert dx[:, 0].tolist() == [0.0, 0.0] and lam[0].tolist() == [0.0, 0.0], why
    np.testing.assert_allclose(dx[:, 1], [-1.0, -2.0])
    np.testing.assert_allclose(lam[1], [-1.0, -2.0])


@cl.constraint(arity=2)
def exploding(a, b, k):
    """Finite at the start pose, but its Newton step is astronomically large or NaN."""
    return ops.exp(k * (a[..., 0] - b[..., 0])) - 1.0


@pytest.mark.parametrize("scheme", tuple(cl.solver.SCHEMES))
def test_overflowing_instances_leave_positions_finite_and_unmoved(scheme):
    # instance 0: exp(800 * 1) = inf (the value overflows); instance 1: exp(700 * 1) ~ 1e304
    # with a gradient ~ 7e306: dlam * |g|^2 overflows; instance 2: an ordinary spring nearby
    x = np.array([[1.0, 0.0], [0.0, 0.0], [3.0, 0.0], [2.0, 0.0], [5.0, 0.0], [4.0, 0.0]])
    scene = cl.Scene(x)
    scene.add(exploding, [[0, 1], [2, 3]], k=np.array([800.0, 700.0]))
    scene.add(exploding, [[4, 5]], k=1.0)
    solver = cl.Solver(scene, scheme=scheme)
    for _ in range(3):
        solver.project(iterations=2)
        assert np.isfinite(scene.positions).all()
    np.testing.assert_array_equal(scene.positions[:4], x[:4])
    # the ordinary one converges: exp(a - b) = 1 at a = b
    assert abs(scene.positions[4, 0] - scene.positions[5, 0]) < 1e-9


def hub(scheme="jacobi", relaxation=1.5, two_types=False):
    """A pinned hub 0 at the origin with three unit links stretched to length 2 (particles
    1-3), and particle 4, also tied to the hub, shared with a satisfied link to particle 5
    (of another constraint type when ``two_types``: the count spans every type)."""
    x = np.array([[0.0, 0.0], [2.0, 0.0], [-2.0, 0.0], [0.0, -2.0], [0.0, 2.0], [0.0, 3.0]])
    scene = cl.Scene(x, inv_mass=[0.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    if two_types:
        scene.add(distance, [[0, 1], [0, 2], [0, 3], [0, 4]], rest=1.0)
        scene.add(other_distance, [[4, 5]], rest=1.0)
    else:
        scene.add(distance, [[0, 1], [0, 2], [0, 3], [0, 4], [4, 5]], rest=1.0)
    return scene, cl.Solver(scene, scheme=scheme, relaxation=relaxation)


@cl.constraint(arity=2)
def distance(a, b, rest):
    return ops.norm(a - b) - rest


@cl.constraint(arity=2)
def other_distance(a, b, rest):
    return ops.norm(b - a) - rest


@pytest.mark.parametrize("two_types", [False, True])
def test_jacobi_counts_only_movable_particles(two_types):
    # Jacobi scales instance j by min(1, relaxation / n_j), n_j the largest number of
    # instances touching one of its *movable* particles.  The pinned hub is touched by four
    # instances but does not move: the leaves 1-3 have n = 1 and take the full Newton step
    # (C = 1, w = 1: dlam = -1, the leaf moves to distance 1).  Particle 4 is touched by two
    # instances: n = 2, scale 0.75, so it moves 0.75 of its step; the link 4-5 is satisfied.
    scene, solver = hub(two_types=two_types)
    solver.project(iterations=1)
    want = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, -1.0], [0.0, 1.25], [0.0, 3.0]])
    np.testing.assert_allclose(scene.positions, want, rtol=1e-9, atol=1e-12)
    # lambda is scaled with the step: x - x_pred = W J^T lambda stays exact
    lam = np.concatenate(solver.lambdas)
    np.testing.assert_allclose(lam, [-1.0, -1.0, -1.0, -0.75, 0.0], rtol=1e-9, atol=1e-12)
    # two sweeps: after the first the leaves are satisfied, so the second leaves them where
    # they are (its sum of corrections starts from zero, nothing of the first is re-applied)
    scene, solver = hub(two_types=two_types)
    solver.project(iterations=2)
    np.testing.assert_allclose(scene.positions[1:4], want[1:4], rtol=1e-9, atol=1e-12)


def test_jacobi_relaxation_below_the_count():
    # relaxation 0.5 under-relaxes even a lone instance: min(1, 0.5 / 1) = 0.5; particle 4
    # (two instances): 0.25
    scene, solver = hub(relaxation=0.5)
    solver.project(iterations=1)
    np.testing.assert_allclose(scene.positions[1], [1.5, 0.0], rtol=1e-9)
    np.testing.assert_allclose(scene.positions[4], [0.0, 1.75], rtol=1e-9)


def test_small_but_regular_gradients_are_projected():
    # |grad C|^2 = 2e-4 (a stiff, small-scale constraint), far above DEGENERATE: a full step
    C = np.array([[1e-4]])
    G = np.array([[[[0.01], [-0.01]]]])
    lam = np.zeros((1, 1))
    dx = xpbd_update(C, G, np.ones((2, 1)), lam)
    np.testing.assert_allclose(dx[:, 0], [-0.005, 0.005], rtol=1e-12)
    assert lam[0, 0] == pytest.approx(-0.5, rel=1e-12)
    # far smaller, but still far above DEGENERATE: |g|^2 = 1e-240, C = 1e-130, dlam = -1e110
    # (dlam / |g|^2 would overflow; only the step itself, -C / g = -1e-10, matters)
    lam = np.zeros((1, 1))
    dx = xpbd_update(np.array([[1e-130]]), np.array([[[[1e-120], [0.0]]]]), np.ones((2, 1)), lam)
    np.testing.assert_allclose(dx[:, 0], [-1e-10, 0.0], rtol=1e-12)
    assert lam[0, 0] == pytest.approx(-1e110, rel=1e-12)
    # the vector block: J = 0.01 I, A = 1e-4 I (det 1e-8, well conditioned for its size)
    Gv = np.zeros((1, 2, 1, 2))
    Gv[0, :, 0, :] = 0.01 * np.eye(2)
    lamv = np.zeros((1, 2))
    dxv = xpbd_update(np.array([[1e-4, 2e-4]]), Gv, np.ones((2, 1)), lamv)
    np.testing.assert_allclose(dxv[:, 0], [-0.01, -0.02], rtol=1e-12)
    np.testing.assert_allclose(lamv[0], [-1.0, -2.0], rtol=1e-12)
    # J = 1e-4 I, A = 1e-8 I: det 1e-16 is small in absolute terms but the block is perfectly
    # conditioned; the singularity test is relative to the block's own scale (its mean
    # diagonal), so this is projected too: dlam = -C / 1e-8, dx = J dlam = -C / 1e-4
    Gv[0, :, 0, :] = 1e-4 * np.eye(2)
    lamv = np.zeros((1, 2))
    dxv = xpbd_update(np.array([[1e-8, 2e-8]]), Gv, np.ones((2, 1)), lamv)
    np.testing.assert_allclose(dxv[:, 0], [-1e-4, -2e-4], rtol=1e-12)
    np.testing.assert_allclose(lamv[0], [-1.0, -2.0], rtol=1e-12)


@pytest.mark.parametrize(
    "g_bad,w_bad,why",
    [
        ((0.0, 0.0), (1.0, 1.0), "zero gradient"),
        ((1.0, -1.0), (0.0, 0.0), "all particles pinned"),
    ],
)
def test_a_skipped_inequality_keeps_the_push_it_had(g_bad, w_bad, why):
    # a satisfied inequality (C = 1) that pushed in an earlier iteration (lam = 0.5): when it
    # is skipped its multiplier is left alone, not released to 0 (-C / 0 = -inf, which the
    # clamp would turn into dlam = -lam if the instance were not masked out first)
    C, G, wT = scalar_case(1.0, g_bad, w_bad)
    lam = np.array([[0.5], [0.0]])
    dx = xpbd_update(C, G, wT, lam, inequality=True)
    assert dx.tolist() == [[0.0, 0.0], [0.0, 0.0]], why
    assert lam[:, 0].tolist() == [0.5, 0.0], why


def test_an_overflowing_correction_is_skipped_in_a_block_of_one():
    # the overflow guard masks instances (columns of the coordinate-major corrections), not
    # coordinates: a block of one instance with two coordinates; dlam = -1e250 is finite but
    # the light particle's dx = 1e300 * 1e-200 * dlam is not
    C = np.array([[HUGE]])
    G = np.array([[[[1e-200], [1.0]]]])
    lam = np.zeros((1, 1))
    dx = xpbd_update(C, G, np.array([[1e300], [1.0]]), lam)
    assert dx.tolist() == [[0.0], [0.0]] and lam.tolist() == [[0.0]]


def test_a_vector_block_with_fewer_rows_than_dimensions():
    # one point in 3-D, two rows (g_0 = e_x, g_1 = e_y), w = 0.5: A = 0.5 I, dlam = -C / 0.5,
    # dx = w J^T dlam = -C on the two constrained axes, nothing on z
    G = np.zeros((1, 2, 1, 3))
    G[0, 0, 0, 0] = G[0, 1, 0, 1] = 1.0
    lam = np.zeros((1, 2))
    dx = xpbd_update(np.array([[1.0, 2.0]]), G, np.full((3, 1), 0.5), lam)
    np.testing.assert_allclose(dx[:, 0], [-1.0, -2.0, 0.0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(lam[0], [-2.0, -4.0], rtol=1e-12)


def test_a_zero_gradient_is_relative_to_c_and_the_length_scale():
    """kernel.zero_gradient: ``|grad C| L <= DEGENERATE_ULPS eps |C|``, the one rule of every
    backend.  At the boundary, one ulp either side; invariant under scaling C, the gradient
    and L together (no absolute floor: a tiny system is projected like a unit one)."""
    from constraint_lab.gradients.steps import EPS
    from constraint_lab.solver.kernel import DEGENERATE_ULPS, zero_gradient

    assert DEGENERATE_ULPS == 4.0
    c = np.array([1.0, 1.0, 1.0])
    g = np.array([4 * EPS, np.nextafter(4 * EPS, 1.0), np.nextafter(4 * EPS, 0.0)])
    assert zero_gradient(g * g, c, np.ones(3)).tolist() == [True, False, True]
    for s in (2.0**-200, 2.0**-60, 1.0, 2.0**60, 2.0**200):  # C and grad C L scaled alike (exactly)
        assert zero_gradient((s * g) ** 2, s * c, np.ones(3)).tolist() == [True, False, True], s
        assert zero_gradient(g**2, s * c, np.full(3, s)).tolist() == [True, False, True], s
    # C = 0: any nonzero gradient is one (its step is 0); no gradient at all is none
    assert zero_gradient(np.array([1e-300, 0.0]), np.zeros(2), np.ones(2)).tolist() == [False, True]


def test_a_rounding_level_gradient_beside_a_rounding_level_c_is_skipped():
    """The complex-step residue at a satisfied energy: |g| = 1e-40 beside C = 1e-17 (rounding)
    is a step of 1e23; the old absolute floor (|g|^2 > 1e-300) let it through."""
    C, G, wT = scalar_case(1e-17, (1e-40, 0.0), (1.0, 1.0))
    lam = np.zeros((2, 1))
    dx = xpbd_update(C, G, wT, lam, length=np.ones(2))
    assert dx[:, 0].tolist() == [0.0, 0.0] and lam[0, 0] == 0.0
    np.testing.assert_allclose(dx[:, 1], [-0.5, 0.5])


def test_a_tiny_system_is_projected_like_a_unit_one():
    """Everything scaled by 1e-160 (C, the gradient's length scale): |g|^2 = 1e-320 was below
    the old absolute floor; relative to C it is a gradient, and the step is the unit system's
    scaled back."""
    C = np.array([[1e-160 * 1e-160]])  # C of a configuration of size 1e-160 (C ~ L^2 |g|)
    G = np.array([[[[1e-160], [-1e-160]]]])
    lam = np.zeros((1, 1))
    dx = xpbd_update(C, G, np.ones((2, 1)), lam, length=np.array([1e-160]))
    np.testing.assert_allclose(dx[:, 0], [-0.5e-160, 0.5e-160], rtol=1e-12)
