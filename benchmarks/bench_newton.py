"""Newton's XPBD beside ours: the same cloth stepped by ``newton.solvers.SolverXPBD`` and by
``cl.Solver(..., backend="warp", device="cpu")`` in one process (issue 29, item 5).

Scene as in ``bench_solver.py``: an N x N cloth in 3D of structural and shear distance
constraints, two corners pinned, perturbed by 10% of the spacing.  Both sides get the same
particles (mass 1, the pinned corners mass 0), the same edges in the same order, the same rest
lengths (ours, rounded to Newton's float32), the same starting positions and the same
compliance: Newton's springs have stiffness ``ke`` (``--ke``) and no damping, ours compliance
``1 / ke``.  Newton's springs are solved by Jacobi without relaxation, which diverges on this
cloth when they are nearly rigid (``1 / (ke dt^2)`` about 3 or less); the default ``ke = 450``
gives ``1 / (ke dt^2) = 8`` at ``dt = 1/60``.  The cost per constraint-iteration does not depend
on the stiffness.  Gravity is off on both sides; Newton's particles have radius 0, so it builds
no hash grid and solves no particle contacts.

What is timed, per implementation and round: ``--steps`` public step calls of ``dt`` from the
same start (positions reset, velocities zero), each step one substep of ``--iterations``
constraint iterations; the time divided by constraints x steps x iterations is "ns/c-it".

* **newton SolverXPBD** (float32, one launch per spring, atomic adds; Warp's CPU device runs
  a launch on one thread): ``solver.step(state_in, state_out, None, None, dt)``.  One step
  clones the positions and allocates the per-particle deltas and the multipliers, launches the
  prediction (``integrate_particles``) and the effective inverse masses, then per iteration
  zeroes the deltas, launches ``solve_springs`` (XPBD with compliance ``1 / (ke dt^2)``, the
  damping term, the corrections summed into per-particle deltas by atomic adds: Jacobi) and
  ``apply_particle_deltas`` (positions and velocities, a velocity clamp): 2 + 3 x iterations
  launches per step.
* **ours** (float64, ``CONSTRAINT_LAB_WARP_THREADS=1``): ``solver.step(dt)`` with
  ``iterations=--iterations, substeps=1``: the scene's positions and velocities copied to the
  device, the per-block factors refreshed, one launch (the prediction, the iterations, the
  velocity update) and the positions and velocities copied back, plus the public API's checks.
  Three of them: **colored central** (the default: 8 colors, Gauss-Seidel between colors,
  central differences of the user's error function), **colored symbolic** (the sympy
  gradient), and **jacobi central** (Newton's scheme, with our under-relaxation
  ``min(1, 1.5 / n)`` per instance, ``n`` the most constraints on one of its movable
  particles; Newton's springs have none).

Compile time is excluded (every implementation is built and run once first; the build and
first-run seconds are printed).  Timings are wall-clock medians of ``--repeats`` interleaved
rounds (one run of every implementation per round, so load on a shared machine hits every
column alike); the min-max range is printed beside.  Run it on a quiet machine: the load
average is printed.  Targets (issue 29): our colored central <= 1.0x Newton's time per
constraint-iteration, colored symbolic <= 0.7x.

As a check that both sides solve the same problem, the largest strain ``|l - rest| / rest``
is printed at the start and after each implementation's run: every one must reduce it (the
benchmark says so and exits with status 1 when one does not).

    pip install -e '.[newton]'      # newton's warp-lang floor (1.19 for 1.9) admits ours: one venv
    python benchmarks/bench_newton.py [--sizes 64 128] [--steps 5] [--iterations 10] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

import constraint_lab as cl
from constraint_lab.solver.cpu_team import THREADS_ENV

sys.path.insert(0, str(Path(__file__).parent))
from bench_solver import cloth  # noqa: E402  (the same scene)

wp.config.log_level = wp.LOG_WARNING
# Warp initialized the way the backend does it: on a machine without CUDA its native
# "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver" line is held back
from constraint_lab.solver.warp import WarpBackend  # noqa: E402

WarpBackend.check_device("cpu")

try:
    import newton
except ImportError:  # optional, like JAX in bench_warp.py
    newton = None

OURS = [("colored", "central"), ("colored", "symbolic"), ("jacobi", "central")]
NEWTON = "newton SolverXPBD"


def machine() -> str:
    """CPU model, the cores this process may use, and the load average."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    return f"{model}, {os.cpu_count()} cores ({usable} usable), load average {load}"


def versions() -> str:
    """The versions that decide the timings."""
    return (
        f"Python {platform.python_version()}, numpy {np.__version__}, warp {wp.__version__}, "
        f"newton {newton.__version__}, constraint_lab {cl.__version__}"
    )


def scene_and_edges(N: int, ke: float) -> tuple[cl.Scene, np.ndarray, np.ndarray, np.ndarray]:
    """``bench_solver.cloth(N, dim=3)`` with compliance ``1 / ke`` on every constraint: the
    same particles, edges (in the same order), rest lengths and starting positions.  Returns
    the scene, the rest pose, the edges ``(k, 2)`` and the rest lengths ``(k,)``."""
    rigid, _, x0 = cloth(N, dim=3)
    scene = cl.Scene(x0, rigid.inv_mass)
    for group in rigid.groups:
        scene.add(group.constraint, group.indices, compliance=1.0 / ke, rest=group.params["rest"])
    scene.positions[...] = rigid.positions
    edges = np.concatenate([g.indices for g in scene.groups])
    rest = np.concatenate([g.params["rest"] for g in scene.groups])
    return scene, x0, edges, rest


def max_strain(x: np.ndarray, edges: np.ndarray, rest: np.ndarray) -> float:
    """The largest relative violation ``|l - rest| / rest`` over the edges."""
    length = np.linalg.norm(x[edges[:, 0]] - x[edges[:, 1]], axis=1)
    return float(np.max(np.abs(length - rest) / rest))


class NewtonCloth:
    """The cloth in Newton: particles at the rest pose (radius 0, mass ``1 / inv_mass``, 0 for
    the pinned corners), one spring per edge (stiffness ``ke``, no damping) with our rest
    lengths, gravity off, ``SolverXPBD(iterations=...)`` on the CPU device."""

    def __init__(
        self, scene: cl.Scene, x0: np.ndarray, edges: np.ndarray, rest: np.ndarray, ke: float, iterations: int
    ):
        inv_mass = scene.inv_mass
        mass = np.divide(1.0, inv_mass, out=np.zeros_like(inv_mass), where=inv_mass > 0)
        builder = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))
        n = len(x0)
        builder.add_particles(
            pos=[tuple(p) for p in x0.tolist()], vel=[(0.0, 0.0, 0.0)] * n, mass=mass.tolist(), radius=[0.0] * n
        )
        for i, j in edges.tolist():
            builder.add_spring(i, j, ke=ke, kd=0.0, control=0.0)
        self.model = builder.finalize(device="cpu")
        self.model.spring_rest_length.assign(rest.astype(np.float32))
        self.solver = newton.solvers.SolverXPBD(self.model, iterations=iterations)
        self.states = [self.model.state(), self.model.state()]

    def run(self, start: np.ndarray, steps: int, dt: float) -> np.ndarray:
        """``steps`` steps from ``start`` at rest; the final positions (float64)."""
        a, b = self.states
        a.particle_q.assign(start.astype(np.float32))
        a.particle_qd.zero_()
        for _ in range(steps):
            self.solver.step(a, b, None, None, dt)
            a, b = b, a
        wp.synchronize_device("cpu")
        return a.particle_q.numpy().astype(np.float64)


class Ours:
    """``cl.Solver(scene, gradient, scheme, iterations, substeps=1, backend="warp",
    device="cpu")`` on one CPU thread (no gravity, no damping)."""

    def __init__(self, scene: cl.Scene, scheme: str, gradient: str, iterations: int):
        os.environ[THREADS_ENV] = "1"
        try:
            self.solver = cl.Solver(
                scene, gradient=gradient, scheme=scheme, iterations=iterations, substeps=1, backend="warp", device="cpu"
            )
        finally:
            os.environ.pop(THREADS_ENV, None)
        self.scene = scene
        assert getattr(self.solver.backend, "parties", 1) == 1, "not on one thread"

    def run(self, start: np.ndarray, steps: int, dt: float) -> np.ndarray:
        """``steps`` steps from ``start`` at rest; the final positions."""
        self.scene.positions[...] = start
        self.scene.velocities[...] = 0.0
        for _ in range(steps):
            self.solver.step(dt)
        return self.scene.positions.copy()


def bench(N: int, steps: int, iterations: int, repeats: int, ke: float, dt: float) -> bool:
    """Build, warm and time every implementation on the N x N cloth; print the table.
    Returns whether every implementation reduced the largest strain."""
    scene, x0, edges, rest = scene_and_edges(N, ke)
    start = scene.positions.copy()
    k = len(edges)
    impls: dict = {}
    built: dict[str, float] = {}
    t = time.perf_counter()
    impls[NEWTON] = NewtonCloth(scene, x0, edges, rest, ke, iterations)
    built[NEWTON] = time.perf_counter() - t
    for scheme, gradient in OURS:
        t = time.perf_counter()
        impls[f"warp {scheme} {gradient}"] = Ours(scene, scheme, gradient, iterations)
        built[f"warp {scheme} {gradient}"] = time.perf_counter() - t
    strain: dict[str, float] = {}
    for name, impl in impls.items():  # compiles, first runs
        t = time.perf_counter()
        strain[name] = max_strain(impl.run(start, steps, dt), edges, rest)
        built[name] += time.perf_counter() - t
    times: dict[str, list[float]] = {name: [] for name in impls}
    for _ in range(repeats):  # interleaved rounds: load on a shared machine hits every column
        for name, impl in impls.items():
            t = time.perf_counter()
            impl.run(start, steps, dt)
            times[name].append(time.perf_counter() - t)
    ci = k * steps * iterations
    median = {name: statistics.median(ts) for name, ts in times.items()}
    s0 = max_strain(start, edges, rest)
    print(
        f"\n{N}x{N} cloth, 3D: {k} distance constraints, {steps} steps x {iterations} iterations "
        f"({ci} constraint-iterations), dt {dt:g}, ke {ke:g} (1/(ke dt^2) = {1 / (ke * dt * dt):.3g}), "
        f"max strain at the start {s0:.3f}"
    )
    print(
        "build + first run (compiles): "
        + ", ".join(f"{name} {built[name]:.1f} s" for name in impls)
        + "  (not in the timings)"
    )
    print(f"{'implementation':26s} {'ms':>9s} {'ns/c-it':>8s} {'range':>13s} {'x newton':>9s}  max strain after")
    ok = True
    for name in impls:
        ns = [t / ci * 1e9 for t in times[name]]
        rng = f"{min(ns):.1f}-{max(ns):.1f}"
        ratio = median[name] / median[NEWTON]
        flag = "" if strain[name] < s0 else "  NOT REDUCED: the setup is broken"
        ok = ok and strain[name] < s0
        print(
            f"{name:26s} {median[name] * 1e3:9.2f} {median[name] / ci * 1e9:8.1f} {rng:>13s} {ratio:9.2f}  "
            f"{strain[name]:.3f}{flag}"
        )
    print(
        f"targets (issue 29): warp colored central / newton = {median['warp colored central'] / median[NEWTON]:.2f} "
        f"(<= 1.0), warp colored symbolic / newton = {median['warp colored symbolic'] / median[NEWTON]:.2f} (<= 0.7)"
    )
    return ok


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="*", default=[64, 128])
    ap.add_argument("--steps", type=int, default=5, help="step calls per run (default 5)")
    ap.add_argument("--iterations", type=int, default=10, help="constraint iterations per step (default 10)")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved rounds (default 5)")
    ap.add_argument("--ke", type=float, default=450.0, help="Newton's spring stiffness; ours compliance 1/ke")
    ap.add_argument("--dt", type=float, default=1 / 60, help="step length (default 1/60)")
    args = ap.parse_args()
    if newton is None:
        sys.exit("bench_newton.py needs Newton: pip install newton")
    print(machine())
    print(versions())
    print(
        f"one CPU thread each ({THREADS_ENV}=1 for ours; Warp's CPU device runs Newton's launches on one); "
        f"Newton float32, ours float64; repeats {args.repeats}, medians"
    )
    ok = True
    for N in args.sizes:
        ok = bench(N, args.steps, args.iterations, args.repeats, args.ke, args.dt) and ok
    if not ok:
        sys.exit(1)


if __name__ == "__main__":
    main()
