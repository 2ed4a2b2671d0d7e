"""Solver speed: colored XPBD with finite-difference gradients against a hand-written sweep.

Scene (issue 3): an N x N cloth of structural and shear distance constraints, two corners
pinned, positions perturbed by 10% of the spacing, 20 sweeps of projection (alpha = 0).

Three implementations run in this one process on the same starting positions:

* **analytic**: the reference -- a hand-written numpy colored Gauss-Seidel sweep with the
  analytic distance gradient (8 colors from the grid layout, everything pre-gathered);
* **solver**: ``cl.Solver(scene, gradient=..., scheme=...).project(20)`` through the public
  API only.  ``project`` also evaluates the residual after every sweep (its return value),
  which the reference does not; the "sweeps only" column times the same sweeps without it;
* **naive**: the seed's approach literally -- a Python loop over the constraints with forward
  differences of the same error function, timed over one sweep and scaled to 20.

Targets: colored central-FD ``project`` <= 3x the analytic reference at 64 and 256 with the
final residual within 1.5x of it, and >= 100x faster than the naive loop.

    python benchmarks/bench_solver.py [--sizes 64 256] [--dims 2 3] [--sweeps 20] [--repeats 5]
"""

from __future__ import annotations

import argparse
import platform
import time
import tracemalloc

import numpy as np

import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=2)
def distance(a, b, rest):
    return ops.norm(a - b) - rest


# --------------------------------------------------------------------------- the scene


def cloth_edges(N: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Structural and shear edges of an N x N grid, each split into its 4 natural colors."""
    idx = np.arange(N * N).reshape(N, N)
    structural = (
        [  # horizontal by parity of the column, vertical by parity of the row
            np.stack([idx[:, :-1][:, p::2].ravel(), idx[:, 1:][:, p::2].ravel()], 1) for p in (0, 1)
        ]
        + [np.stack([idx[:-1][p::2].ravel(), idx[1:][p::2].ravel()], 1) for p in (0, 1)]
    )
    shear = [np.stack([idx[: N - 1, : N - 1][p::2].ravel(), idx[1:, 1:][p::2].ravel()], 1) for p in (0, 1)] + [
        np.stack([idx[: N - 1, 1:][p::2].ravel(), idx[1:, : N - 1][p::2].ravel()], 1) for p in (0, 1)
    ]
    return structural, shear


def in_row_order(edges: np.ndarray) -> np.ndarray:
    """The edges sorted by their first particle, then their second: how a loop over the grid
    adds them, each sharing a particle with the one before (serial Gauss-Seidel then projects
    them one at a time; in color order it projects a whole color at once)."""
    return edges[np.lexsort((edges[:, 1], edges[:, 0]))]


def cloth(N: int, seed: int = 0, dim: int = 2, rows: bool = False) -> tuple[cl.Scene, list[np.ndarray], np.ndarray]:
    """The benchmark scene through the public API, the 8 color classes for the reference and
    the rest pose (a flat sheet; in 3D it lies in the z = 0 plane and is perturbed off it).
    The edges are added color by color, or with ``rows`` in row order (:func:`in_row_order`)."""
    jj, ii = np.meshgrid(np.arange(N), np.arange(N))
    x = np.stack([jj.ravel(), -ii.ravel()] + [np.zeros(N * N)] * (dim - 2), 1) / (N - 1.0)
    inv_mass = np.ones(N * N)
    inv_mass[[0, N - 1]] = 0.0  # two top corners pinned
    structural, shear = cloth_edges(N)
    scene = cl.Scene(x, inv_mass)
    order = in_row_order if rows else (lambda edges: edges)
    scene.add(distance, order(np.concatenate(structural)))  # rest lengths solved from the pose
    scene.add(distance, order(np.concatenate(shear)))
    rng = np.random.default_rng(seed)
    scene.positions += rng.normal(scale=0.1 / (N - 1), size=x.shape) * (inv_mass[:, None] > 0)
    return scene, structural + shear, x


# --------------------------------------------------------------------------- implementations


class Analytic:
    """Hand-written colored PBD sweep of distance constraints with the analytic gradient."""

    def __init__(self, x0: np.ndarray, inv_mass: np.ndarray, colors: list[np.ndarray], rest_of):
        self.colors = []
        for e in colors:
            i, j = e[:, 0].copy(), e[:, 1].copy()
            wi, wj = inv_mass[i][:, None], inv_mass[j][:, None]
            self.colors.append((i, j, rest_of(x0, e), wi, wj, (wi + wj)[:, 0]))

    def sweep(self, x: np.ndarray) -> None:
        for i, j, rest, wi, wj, wsum in self.colors:
            xi, xj = x[i], x[j]
            delta = xi - xj
            length = np.sqrt(np.einsum("kd,kd->k", delta, delta))
            with np.errstate(all="ignore"):
                s = (length - rest) / (wsum * length)
            s[~np.isfinite(s)] = 0.0
            delta *= s[:, None]
            x[i] = xi - wi * delta
            x[j] = xj + wj * delta

    def residual(self, x: np.ndarray) -> float:
        return max(float(np.max(np.abs(np.linalg.norm(x[i] - x[j], axis=1) - rest))) for i, j, rest, *_ in self.colors)


def naive_sweep(x: np.ndarray, inv_mass: np.ndarray, edges: np.ndarray, rest: np.ndarray, h: float = 1e-7) -> None:
    """The seed's loop: per constraint, error then one forward difference per component."""
    d = x.shape[1]
    for (a, b), r in zip(edges.tolist(), rest.tolist()):
        A, B = x[a], x[b]
        err = float(distance(A, B, rest=r))
        grad_a, grad_b = np.zeros(d), np.zeros(d)
        for c in range(d):
            step = np.zeros(d)
            step[c] = h
            grad_a[c] = (float(distance(A + step, B, rest=r)) - err) / h
            grad_b[c] = (float(distance(A, B + step, rest=r)) - err) / h
        wa, wb = inv_mass[a], inv_mass[b]
        denom = wa * grad_a @ grad_a + wb * grad_b @ grad_b
        if denom > 0:
            s = err / denom
            x[a] = A - wa * s * grad_a
            x[b] = B - wb * s * grad_b


# --------------------------------------------------------------------------- timing


def race(runs: dict, repeats: int) -> dict:
    """Best wall time and last result of each run, the runs interleaved round-robin so that
    a machine busy with other work slows them all alike."""
    best = {name: (float("inf"), None) for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            t0 = time.perf_counter()
            out = run()
            t = time.perf_counter() - t0
            best[name] = (min(best[name][0], t), out)
    return best


def bench(N: int, dim: int, sweeps: int, repeats: int, naive: bool) -> None:
    scene, colors, grid = cloth(N, dim=dim)
    x0 = scene.positions.copy()
    n_con = sum(len(g) for g in scene.groups)
    print(f"\n## {N}x{N} cloth, {dim}D: {scene.n} particles, {n_con} distance constraints, {sweeps} sweeps")

    rest_of = lambda x, e: np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1)  # noqa: E731
    ref = Analytic(grid, scene.inv_mass, colors, rest_of)

    def run_ref():
        x = x0.copy()
        for _ in range(sweeps):
            ref.sweep(x)
        return ref.residual(x)

    def projection(solver, n_sweeps=sweeps):
        def run():
            scene.positions[...] = x0
            return solver.project(iterations=n_sweeps)[-1]

        return run

    central = cl.Solver(scene, gradient="central", scheme="colored")

    def sweeps_only():
        scene.positions[...] = x0
        backend = central.backend
        backend.refresh(scene.inv_mass, 1.0)
        for _ in range(sweeps):
            backend.sweep(scene.positions)
        return backend.residual(scene.positions)

    runs = {
        "analytic numpy colored (ref)": run_ref,
        "solver colored central": projection(central),
        "  (sweeps only, no residual)": sweeps_only,
        "solver colored forward": projection(cl.Solver(scene, gradient="forward")),
        "solver colored symbolic": projection(cl.Solver(scene, gradient="symbolic")),
        "solver jacobi central": projection(cl.Solver(scene, scheme="jacobi")),
    }
    results = race(runs, repeats)
    # serial Gauss-Seidel projects each run of consecutive edges that share no particle at
    # once: color by color that is a whole color, in row order one edge (a Python call each)
    serial = cl.Solver(scene, scheme="gauss-seidel")
    results["solver gauss-seidel, color order"] = race({"gs": projection(serial)}, repeats)["gs"]
    if N <= 64:  # one sweep, scaled
        row_scene = cloth(N, dim=dim, rows=True)[0]
        row_serial = cl.Solver(row_scene, scheme="gauss-seidel")

        def one_row_order_sweep():
            row_scene.positions[...] = x0
            return row_serial.project(iterations=1)[-1]

        t, _ = race({"gs": one_row_order_sweep}, 1)["gs"]
        results["solver gauss-seidel, row order (1 sweep x20)"] = (t * sweeps, float("nan"))
    t_ref, r_ref = results["analytic numpy colored (ref)"]
    print(f"{'implementation':46s} {'seconds':>9s} {'x analytic':>10s} {'residual':>10s} {'x res':>6s}")
    for name, (t, res) in results.items():
        print(f"{name:46s} {t:9.4f} {t / t_ref:10.2f} {res:10.3e} {res / r_ref:6.2f}")
    t_fd = results["solver colored central"][0]

    # memory: three times the sweeps must not allocate more than the first time
    scene.positions[...] = x0
    tracemalloc.start()
    central.project(iterations=sweeps)
    first = tracemalloc.get_traced_memory()[1]
    tracemalloc.reset_peak()
    central.project(iterations=sweeps * 3)
    again = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(
        f"peak traced memory: {first / 2**20:.1f} MiB for {sweeps} sweeps, "
        f"{again / 2**20:.1f} MiB for {3 * sweeps} (no per-sweep growth)"
    )

    if naive:
        edges = np.concatenate(colors)
        rest = rest_of(grid, edges)
        x = x0.copy()
        t0 = time.perf_counter()
        naive_sweep(x, scene.inv_mass, edges, rest)
        t_naive = (time.perf_counter() - t0) * sweeps
        print(
            f"{'naive Python loop, forward (1 sweep x20)':34s} {t_naive:9.2f} {t_naive / t_ref:10.1f}"
            f"   solver colored central is {t_naive / t_fd:.0f}x faster"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 256])
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--sweeps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-naive", action="store_true", help="skip the slow Python-loop baseline")
    args = ap.parse_args()
    print(f"# bench_solver: {platform.machine()}, numpy {np.__version__}, python {platform.python_version()}")
    for dim in args.dims:
        for N in args.sizes:  # the naive loop once per size, in the first dimension
            bench(N, dim, args.sweeps, args.repeats, naive=not args.no_naive and dim == args.dims[0])


if __name__ == "__main__":
    main()
