"""The SIMD lanes of the Warp backend's CPU walk give the scalar kernel's bits (the A/B check).

``solver/warp/lanes.py`` projects eight instances of a span at a time in the lanes of clang
vectors, in code translated from the scalar kernel's own Warp source (``solver/warp/translate.py``);
the scalar Warp code takes the rest of a span and every multi-row constraint.  Each
lane must round exactly like the scalar kernel: with ``CONSTRAINT_LAB_WARP_LANES=0`` (the
scalar code alone) every position, multiplier and residual of a projection and of a time step
is the same to the bit, for every standard constraint the lanes can say, every scheme, every
gradient method, on one thread and on a team (whose spans cut the blocks elsewhere), and at the
edges of the kernel's rules (coincident points, pinned instances, an astronomically large
coordinate, the inequality clamp).  The scenes hold enough instances for whole groups of eight
plus a tail in every span (the backend tests' scenes are smaller than one group).
"""

from __future__ import annotations

import re

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.solver import SCHEMES

wp = pytest.importorskip("warp")
pytestmark = pytest.mark.xdist_group("warp")
from warp_cases import CASES, STDLIB, WARP_METHODS, build_scene, case_id  # noqa: E402  (needs warp)

from constraint_lab.solver.cpu_team import THREADS_ENV  # noqa: E402
from constraint_lab.solver.warp import lanes as warp_lanes  # noqa: E402
from constraint_lab.solver.warp import translate  # noqa: E402
from constraint_lab.solver.warp.kinds import kind_of  # noqa: E402
from constraint_lab.solver.warp.programs import span_walk  # noqa: E402

LANE_CASES = [(c, d) for c, d in CASES if c.rows_for(d) == 1]
BLOCK_CASES = [(c, d) for c, d in CASES if c.rows_for(d) > 1]
INSTANCES = 2 * warp_lanes.LANES + 3  # a colored block of 19: two groups and a tail (one thread)
SWEEPS = 6


def run(scene_of, monkeypatch, lanes: bool, threads: int, **settings):
    """Positions, velocities, multipliers and residual history of ``project(SWEEPS)`` then one
    ``step`` of a fresh scene, with the lanes on or off, on ``threads`` threads."""
    monkeypatch.setenv(warp_lanes.LANES_ENV, "1" if lanes else "0")
    monkeypatch.setenv(THREADS_ENV, str(threads))
    scene = scene_of()
    solver = cl.Solver(scene, backend="warp", device="cpu", **settings)
    history = solver.project(SWEEPS)
    lambdas = [lam.copy() for lam in solver.backend.lambdas()]
    after_project = scene.positions.copy()
    solver.step(1e-2)
    return {
        "history": np.array(history),
        "lambdas": lambdas,
        "project": after_project,
        "step": scene.positions.copy(),
        "velocities": scene.velocities.copy(),
    }


def assert_same_bits(a: dict, b: dict) -> None:
    for key in ("history", "project", "step", "velocities"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    for la, lb in zip(a["lambdas"], b["lambdas"], strict=True):
        np.testing.assert_array_equal(la, lb, err_msg="lambdas")


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("method", WARP_METHODS)
@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.parametrize("case", LANE_CASES, ids=case_id)
def test_lanes_give_the_scalar_bits(monkeypatch, case, scheme, method, threads):
    c, d = case
    scene_of = lambda: build_scene(c, d, instances=INSTANCES)  # noqa: E731
    lanes = run(scene_of, monkeypatch, True, threads, scheme=scheme, gradient=method)
    scalar = run(scene_of, monkeypatch, False, threads, scheme=scheme, gradient=method)
    assert_same_bits(lanes, scalar)
    assert not np.array_equal(lanes["project"], scene_of().positions)  # it projected something


@pytest.mark.parametrize("case", LANE_CASES, ids=case_id)
def test_every_one_row_constraint_has_lanes(case):
    """Each method's projection and the residual run in lanes (the walks call them; without
    the switch they do not), and they compile (``LANE_CASES`` above run them)."""
    kind = kind_of(*case)
    for method in WARP_METHODS:
        assert warp_lanes.lane_projection(kind, method) is not None, method
        assert span_walk(kind, method, True).func.__name__ == "walk_in_lanes"
        assert span_walk(kind, method, False).func.__name__ == "walk"
    assert warp_lanes.lane_violation(kind) is not None


@pytest.mark.parametrize("case", BLOCK_CASES, ids=case_id)
def test_vector_valued_rows_stay_scalar(case):
    """A block solve per instance (rows > 1) has no lanes: the scalar kernel projects it."""
    kind = kind_of(*case)
    assert warp_lanes.lane_projection(kind, "central") is None and warp_lanes.lane_violation(kind) is None


@cl.constraint(arity=1)
def faint(a, rest):
    """Barely a function of ``a``: at ``rest = -1e200`` on a point of inverse mass 1e200 the
    multiplier is finite (-1e300) but the exact correction ``-C / g = 1e350`` is not
    (kernel.xpbd_update's last guard skips it)."""
    return 1e-150 * a[..., 0] - rest


def _edge_scene():
    """Instances at the edges of the kernel's rules, 3 x 8 + 5 of each kind: distances with
    coincident points (no length scale: the step falls back to 1; no direction: degenerate),
    both points pinned (degenerate), a coordinate of 1e300, a rest length of 1e10 (the
    perturbed values differ only by rounding: no slope), compliant and rigid; tethers
    (inequality) on the same points, some slack (clamped to no push) and some taut; and
    ``faint`` instances whose exact correction overflows (skipped), on points of their own."""
    stdlib = STDLIB
    rng = np.random.default_rng(11)
    n = 3 * warp_lanes.LANES + 5
    x = rng.normal(size=(4 * n, 3))
    x[1 : 2 * n : 7] = x[0 : 2 * n : 7][: len(x[1 : 2 * n : 7])]  # coincident pairs
    x[20, 0] = 1e300
    inv_mass = rng.uniform(0.5, 2.0, 4 * n)
    inv_mass[[4, 5]] = 0.0  # a pinned instance
    inv_mass[2 * n : 3 * n] = 1e200  # faint's light points
    scene = cl.Scene(x, inv_mass=inv_mass)
    pairs = np.arange(2 * n).reshape(n, 2)
    rest = rng.uniform(0.5, 1.5, n)
    rest[3::5] = 1e10
    scene.add(stdlib["distance"], pairs, rest=rest, compliance=np.where(np.arange(n) % 3, 0.0, 1e-3))
    scene.add(stdlib["tether"], pairs, max_length=rng.uniform(0.2, 3.0, n))
    scene.add(faint, np.arange(2 * n, 3 * n)[:, None], rest=np.where(np.arange(n) % 2, -1e200, 0.5))
    return scene


def test_the_switch_names_itself(monkeypatch):
    monkeypatch.setenv(warp_lanes.LANES_ENV, "yes")
    with pytest.raises(cl.SceneError, match=warp_lanes.LANES_ENV):
        warp_lanes.lanes_enabled()


@cl.constraint(arity=2)
def every_function(a, b, k):
    """Every function the Warp printer speaks, and the steps of their derivatives (sign,
    Heaviside), a Piecewise and a fractional power: each goes through its own lane helper."""
    d = a - b
    r = ops.norm(d)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return (
        ops.sin(r)
        + ops.cos(y) * ops.exp(-r)
        + ops.asin(0.5 * ops.tanh(x))
        + ops.acos(0.5 * ops.tanh(y))
        + ops.atan(z)
        + ops.atan2(y, x)
        + ops.sinh(0.1 * r)
        + ops.cosh(0.1 * z)
        + ops.tan(0.1 * r)
        + ops.log(1.0 + r * r)
        + ops.sqrt(1.0 + r)
        + ops.abs(x)
        + ops.minimum(y, z)
        + ops.maximum(x, 0.1)
        + ops.where(x > 0.0, r, -r)
        + ops.where((y > 0.0) & (z < 0.5), y, 0.5 * z)
        + (1.0 + r * r) ** 1.5
        + (2.0 + x * y) ** (1.0 / 3.0)
        - k
    )


def _every_function_scene():
    rng = np.random.default_rng(5)
    n = 3 * warp_lanes.LANES + 5
    scene = cl.Scene(rng.normal(size=(2 * n, 3)), inv_mass=rng.uniform(0.5, 2.0, 2 * n))
    scene.add(every_function, np.arange(2 * n).reshape(n, 2), k=rng.uniform(1.0, 3.0, n))
    return scene


def test_every_function_of_the_printer_has_a_lane_form():
    snippet = warp_lanes.lane_projection(kind_of(every_function, 3), "central").native_snippet
    assert "L_atan2(" in snippet and "L_where(" in snippet and "L_sqrt(" in snippet


@pytest.mark.parametrize("method", WARP_METHODS)
@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.parametrize("scene_of", [_edge_scene, _every_function_scene], ids=["edges of the rules", "every function"])
def test_hard_scenes_in_lanes_give_the_scalar_bits(monkeypatch, scene_of, scheme, method):
    lanes = run(scene_of, monkeypatch, True, 1, scheme=scheme, gradient=method)
    scalar = run(scene_of, monkeypatch, False, 1, scheme=scheme, gradient=method)
    assert_same_bits(lanes, scalar)


@cl.constraint(arity=2)
def soft(a, b, rest):
    return ops.exp(ops.norm(a - b)) - rest


def test_a_trace_the_lanes_cannot_say_runs_on_the_scalar_kernel(monkeypatch):
    """A function without a lane form (here exp, taken away) leaves the constraint to its
    scalar kernel, quietly: the module has no lanes, and the solver projects as before."""
    monkeypatch.setattr(translate, "_LANEWISE", translate._LANEWISE - {"exp"})
    kind = kind_of(soft, 3)
    assert warp_lanes.lane_projection(kind, "central") is None and warp_lanes.lane_violation(kind) is None
    rng = np.random.default_rng(2)
    scene = cl.Scene(rng.normal(size=(40, 3)))
    scene.add(soft, np.arange(40).reshape(20, 2), rest=np.full(20, 3.0))
    start = scene.positions.copy()
    cl.Solver(scene, backend="warp", device="cpu").project(3)
    assert np.isfinite(scene.positions).all() and not np.array_equal(scene.positions, start)


def _grid(order: str):
    """A 16 x 16 grid of distance springs, added color by color (no two neighbours in a run
    share a particle) or row by row (each edge shares a particle with the one before)."""
    n = 16
    idx = np.arange(n * n).reshape(n, n)
    by_color = [np.stack([idx[:, :-1][:, p::2].ravel(), idx[:, 1:][:, p::2].ravel()], 1) for p in (0, 1)]
    by_color += [np.stack([idx[:-1][p::2].ravel(), idx[1:][p::2].ravel()], 1) for p in (0, 1)]
    edges = np.concatenate(by_color)
    if order == "rows":
        edges = edges[np.lexsort((edges[:, 1], edges[:, 0]))]
    jj, ii = np.meshgrid(np.arange(n), np.arange(n))
    x = np.stack([jj.ravel(), ii.ravel(), np.zeros(n * n)], 1)
    scene = cl.Scene(x + np.random.default_rng(1).normal(scale=0.05, size=x.shape))
    scene.add(marked_distance, edges, rest=np.ones(len(edges)))
    return scene


@cl.constraint(arity=2)
def marked_distance(a, b, rest):
    """The standard distance, a constraint of its own: its kernels are built for this test's
    marked lanes alone (the others' are cached)."""
    return ops.norm(a - b) - rest


MARK = -12345.0


@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.parametrize("order", ["colors", "rows"])
def test_the_lanes_do_run(monkeypatch, scheme, order):
    """The lanes are not only the same bits, they do the work: with every lane-projected
    instance marked (its multiplier stored as MARK), one sweep of a grid marks the instances
    the lanes took.  A color and Jacobi go in lanes whatever the order (Jacobi's instances
    may share particles: none writes a position during the sweep); serial Gauss-Seidel only
    where neighbours in its runs share no particle (added row by row, each edge shares one
    with the one before: the scalar code takes them)."""
    snippet = warp_lanes._snippet
    store = re.compile(r"(\(\(double\*\)b\.lam\.data\)\[.*?\]) = [^;]*;")

    def marked(translation, section, *args):
        text = snippet(translation, section, *args)
        return store.sub(rf"\1 = {MARK!r};", text) if section == "projection" else text

    monkeypatch.setattr(warp_lanes, "_snippet", marked)
    monkeypatch.setenv(THREADS_ENV, "1")
    solver = cl.Solver(_grid(order), backend="warp", device="cpu", scheme=scheme)
    solver.project(1)
    in_lanes = np.mean(np.concatenate(solver.backend.lambdas()).ravel() == MARK)
    if scheme == "gauss-seidel" and order == "rows":
        assert in_lanes < 0.1
    else:
        assert in_lanes > 0.9, f"{in_lanes:.0%} of the instances went through the lanes"


@cl.constraint(arity=2)
def stiff(a, b, rest):
    """A spring that overflows when stretched: exp(50 * 15) is inf in float64."""
    return ops.exp(50 * (ops.norm(a - b) - rest)) - 1


@cl.constraint(arity=2)
def heading(a, b):
    """NaN where the points coincide (the direction of a zero vector)."""
    return ops.normalize(b - a)[..., 0] - 1.0


@pytest.mark.parametrize("lanes", [True, False])
@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_an_overflowed_instance_is_an_infinite_residual_on_warp_and_nan_is_left_out(monkeypatch, scheme, lanes):
    """``device.violation`` counts as ``scene.largest_violation`` does, in the lanes and the
    scalar code: ``C = inf`` (an overflow) is an infinite violation, never left out, while a
    NaN ``C`` (coincident points) is left out -- the history of the numpy backend, sweep by
    sweep, with enough instances of each for whole groups of lanes and a tail."""
    n = INSTANCES
    rng = np.random.default_rng(2)

    def scene_of(overflow: bool) -> cl.Scene:
        a = rng.normal(size=(n, 2))
        stretch = np.where(np.arange(n) == n - 2, 16.0, 1.01) if overflow else np.full(n, 1.01)
        spring = [a, a + np.stack([stretch, np.zeros(n)], axis=-1)]
        b = rng.normal(size=(n, 2))
        coincident = [b, np.where((np.arange(n) % 3 == 0)[:, None], b, b + 1.0)]
        x = np.concatenate([np.stack(spring, 1), np.stack(coincident, 1)]).reshape(-1, 2)
        scene = cl.Scene(x)
        scene.add(stiff, np.arange(2 * n).reshape(n, 2), rest=1.0)
        scene.add(heading, np.arange(2 * n, 4 * n).reshape(n, 2))
        return scene

    monkeypatch.setenv(warp_lanes.LANES_ENV, "1" if lanes else "0")
    for overflow in (True, False):
        state = rng.bit_generator.state
        on_numpy = cl.Solver(scene_of(overflow), scheme=scheme).project(3)
        rng.bit_generator.state = state
        scene = scene_of(overflow)
        on_warp = cl.Solver(scene, scheme=scheme, backend="warp", device="cpu").project(3)
        if overflow:
            assert on_warp == on_numpy == [np.inf] * 3
        else:
            assert np.all(np.isfinite(on_warp)) and scene.nonfinite() == len(range(0, n, 3))
            np.testing.assert_allclose(on_warp, on_numpy, rtol=1e-9)
