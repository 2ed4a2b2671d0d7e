"""The device math against the numpy reference, function by function (solver/warp/device.py).

Where numpy's order of operations is fixed, the device's twin takes it to the bit: the length
scale every FD step is relative to, the finite differences of every method of the table (the
stencil, the step, each method's device combine), extrapolated's choice of Neville entry
where rounding decides it.  Each device function is called from a probe kernel of the test's
own on the configurations numpy differentiates.
"""

import functools

import numpy as np
import pytest

from constraint_lab.gradients import METHODS
from constraint_lab.gradients.finite import value_and_gradient
from constraint_lab.gradients.steps import length_scale
from constraint_lab.harness.sampling import draw_samples

wp = pytest.importorskip("warp")
pytestmark = pytest.mark.xdist_group("warp")
from warp_cases import STDLIB, in_kernel  # noqa: E402  (needs warp)

from constraint_lab.solver.warp.device import device_methods, finite_difference  # noqa: E402
from constraint_lab.solver.warp.device import length_scale as device_scale  # noqa: E402
from constraint_lab.solver.warp.kinds import kind_of  # noqa: E402


@functools.cache
def scale_only(kind):
    """``length_scale(x)`` with the probe's signature (the params unused)."""
    scale_of = device_scale(kind)

    @wp.func
    def probe_scale(x: kind.Vx, p: kind.Vp):
        return scale_of(x)

    return probe_scale


@functools.cache
def differences(kind, method: str):
    """``fd(x, p, C(x), rel)`` of ``method`` with the probe's signature."""
    fd, value = finite_difference(kind, method), kind.value

    @wp.func
    def probe_fd(x: kind.Vx, p: kind.Vp, rel: wp.float64):
        return fd(x, p, value(x, p), rel)

    return probe_fd


@pytest.mark.parametrize("name, d", [("distance", 2), ("distance", 3), ("angle", 3), ("area", 3)])
def test_the_kernel_takes_numpys_length_scale_to_the_bit(name, d):
    """The step of every method is relative to ``device.length_scale``, written operation for
    operation as ``gradients.steps.length_scale_of_points``: the two-point half
    distance, the RMS spread about the centroid relative to the first point for three or
    more, 1 for coincident points -- the same doubles, near the origin and 1e6 from it."""
    c = STDLIB[name]
    kind = kind_of(c, d)
    s = draw_samples(c, d, 32, 7)
    X = s.X.copy()
    X[0] = X[0, :1]  # coincident points: the fallback scale 1
    if c.arity > 2:
        X[1, -1] = X[1, 0]  # two of three coincide: a spread of its own
    for offset in (0.0, 1e6):
        got = in_kernel(scale_only(kind), kind, X + offset, np.zeros((len(X), 1)), 1)
        expected = length_scale(X + offset)
        assert expected[0] == 1.0 and np.all(expected[1:] != 1.0)
        assert np.array_equal(got[:, 0], expected), offset


ROUNDING_DECIDES = [  # a, b (3D), rest: found by replaying numpy's choice with each input changed
    (
        -473.43372742950845,
        -566.0997604013531,
        -726.6343579649696,
        -348.376545839657,
        -89.51183615298653,
        158.68794348972094,
        -6296.389535200857,
    ),
    (
        -470.8187413206689,
        -561.5450640469322,
        -711.5851108044301,
        -357.2200350022471,
        -95.3471941301559,
        163.0793923666999,
        8883.251945363614,
    ),
    (
        -470.426903206159,
        -559.9575155655739,
        -713.453222674677,
        -356.81932060046,
        -92.60188651479936,
        164.7106802206315,
        -5174.7576276210575,
    ),
    (
        143.12400204899666,
        -18.196382601597502,
        168.58848739186692,
        83.69280904123424,
        -91.255120547942,
        28.62965683177667,
        168.69534714018383,
    ),
    (
        2.2442735690358866,
        1.329841399025648,
        -3.701467248429468,
        2.2058866300026456,
        1.3632013774371092,
        1.5567935404320226,
        5.25635312004875,
    ),
    (
        -28849.202631683238,
        -8833.495506961577,
        1099.4301688194998,
        -12165.468718706612,
        -43275.43732764858,
        -21791.966165224665,
        480531.5480908112,
    ),
    (
        11004085.629324056,
        -13065810.059631648,
        -21465486.934051704,
        11315153.569286602,
        -11063318.647031121,
        16751331.146770494,
        -94012523.71269181,
    ),
    (
        11004085.718456795,
        -13065809.782632409,
        -21465486.872914832,
        11315153.356424088,
        -11063318.724055154,
        16751331.079849316,
        175942931.00771654,
    ),
    (
        -1.4939903216713717,
        12.438512719934753,
        -2.213827784805545,
        -6.13674271904029,
        9.935398164979212,
        -0.3491026596923825,
        5.95579167644888,
    ),
]
NEAR_OVERFLOW = (0.0, 0.0, 0.0, 0.95 * 1.27e154, 0.3 * 1.27e154, 0.05 * 1.27e154, 0.9 * 1.27e154)
"""|b - a|^2 overflows one largest step away (+-h) but not at h/2 .. h/16: every value's scale
is inf, no estimate is finite, and numpy keeps its first pick, the finest central quotient."""


def test_extrapolated_picks_numpys_entry_where_the_rounding_term_decides():
    """Where extrapolated's choice of Neville entry turns on its rounding term (``10 ulp * s /
    t``: ``s`` the largest perturbed value, ``t`` the entry's finest step) or on the first pick,
    the kernel and numpy pick the same entry.  Random poses almost never sit that close to a
    tie; these were found by replaying numpy's choice with ``s`` over one value fewer
    (``v0``, ``v1``), ``t`` one level off either way, and the first pick one level coarser:
    each change alters the gradient of at least one of them (three, nine, seven, and the
    near-overflow pose)."""
    c = STDLIB["distance"]
    rows = np.array(ROUNDING_DECIDES + [NEAR_OVERFLOW])
    X, rest = rows[:, :6].reshape(-1, 2, 3), rows[:, 6:]
    with np.errstate(over="ignore", invalid="ignore"):
        _, expected = value_and_gradient(c, X, {"rest": rest[:, 0]}, method="extrapolated", with_value=False)
    kind = kind_of(c, 3)
    got = in_kernel(differences(kind, "extrapolated"), kind, X, rest, kind.N, METHODS["extrapolated"].default_step)
    assert np.all(np.isfinite(expected))
    assert np.array_equal(got, expected.reshape(len(rows), -1))


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("method", device_methods())
def test_fd_gradients_in_the_kernel_are_numpys_to_the_bit(method, d):
    """The device's ``finite_difference(kind, method)`` against ``value_and_gradient(method=...)`` on the same
    poses at 0, 1e4 and 1e6 from the origin, and at rest (``C ~ 0``: the perturbed values are
    then ~|grad| h, far from ``|C|``).  Distance's traced ``C`` rounds like the numpy one, so
    with the same step (the same length scale; for extrapolated rounded to a power of two),
    the same quotients and, for extrapolated, the same level choice the gradients are equal.
    Position comparisons after 15 sweeps cannot see a different step: without extrapolated's
    power-of-two rounding its gradients differ by only ~3e-14."""
    c = STDLIB["distance"]
    kind = kind_of(c, d)
    s = draw_samples(c, d, 64, 5)
    n = s.X.shape[0]
    prm = np.asarray(s.params["rest"], dtype=float).reshape(n, 1)
    at_rest = np.linalg.norm(s.X[:, 0] - s.X[:, 1], axis=-1)[:, None]
    for offset, rest in [(0.0, prm), (1e4, prm), (1e6, prm), (0.0, at_rest)]:
        X = s.X + offset
        got = in_kernel(differences(kind, method), kind, X, rest, kind.N, METHODS[method].default_step)
        _, expected = value_and_gradient(c, X, {"rest": rest[:, 0]}, method=method, with_value=False)
        assert np.array_equal(got, expected.reshape(n, -1)), offset


def test_extrapolated_falls_back_near_a_kink_in_the_kernel_as_numpy_does():
    """A kink closer than the extrapolated table's smallest step (``|a_x - b_x|`` at 0.005 of
    the length scale, inside ``h/16``): the table's levels disagree and numpy takes its
    small-step central quotient there (gradients.quotients.extrapolated); the device's copy
    of the rule does the same, to the bit, and both give the slope +-1 of the kink's side."""
    import constraint_lab as cl
    from constraint_lab import ops
    from constraint_lab.gradients import quotients
    from constraint_lab.gradients.finite import stencil

    @cl.constraint(arity=2, name="kinked_gap")
    def kinked_gap(a, b, rest):
        return ops.abs(a[..., 0] - b[..., 0]) + (a[..., 1] - b[..., 1]) - rest

    rng = np.random.default_rng(7)
    n, d = 32, 3
    a = rng.normal(size=(n, d))
    sign = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    b = a + np.stack([sign * 0.005, np.full(n, 2.0), rng.normal(size=n)], axis=-1)  # L ~ 1
    X = np.stack([a, b], axis=1)
    rest = np.zeros((n, 1))
    _, expected = value_and_gradient(kinked_gap, X, {"rest": rest[:, 0]}, method="extrapolated", with_value=False)
    kind = kind_of(kinked_gap, d)
    got = in_kernel(differences(kind, "extrapolated"), kind, X, rest, kind.N, METHODS["extrapolated"].default_step)
    assert np.array_equal(got, expected.reshape(n, -1))
    # the slope of |a_x - b_x| on the side the pose is on, which the table alone misses
    np.testing.assert_allclose(expected[:, 0, 0, 0], -sign, rtol=1e-8)
    _, fv, taken, _ = stencil(kinked_gap, X, {"rest": rest[:, 0]}, "extrapolated")
    assert quotients.extrapolation_fallbacks(fv, taken)[0].all()  # coordinate a_x of every pose
