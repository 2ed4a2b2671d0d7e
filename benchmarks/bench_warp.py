"""Warp backend speed: the user's error function as compiled kernels against a hand-written one.

Scene as in ``bench_solver.py`` (issue 12): an N x N cloth in 3D of structural and shear
distance constraints, two corners pinned, perturbed by 10% of the spacing, 20 colored sweeps
(alpha = 0), device ``cpu``.  In one process, on the same starting positions:

* **analytic warp (ref)**: a hand-written Warp kernel with the analytic distance gradient,
  one launch per color (the 8 grid colors), float64 -- what a Warp user would write by hand;
* **hand-written central FD warp** and **hand-written XPBD warp**: the same by hand with the
  gradient by central differences in the kernel (the floor of any black-box central
  difference of this function), and with the XPBD multiplier and compliance (the
  bookkeeping the generated kernels do) -- context for the ratios, not targets;
* **warp <scheme> <method>**: ``cl.Solver(scene, backend="warp", device="cpu", ...)`` through
  the public API, ``project(20)`` (which also evaluates the residual after every sweep: one
  more evaluation per instance) and "sweeps" (the same 20 sweeps without the residual);
* **numpy colored central**: the numpy backend, the same two columns;
* with ``--jax`` (``pip install jax``), **jax jit vmap(grad)**: the issue's yardstick, the
  error function in ``jax.numpy`` with JAX's autodiff gradient, the same PBD sweeps in one
  ``jax.jit`` (the team's goal beyond issue 12: the generated kernels at or below it).

Compile time is excluded from the timings (every solver is built and run once first) and
measured separately with ``--compile``: a fresh process with empty kernel caches (first
compile), then another with the caches filled (cached start), each building the solver and
running one projection.

Timings are wall-clock, the minimum over ``--repeats`` interleaved rounds (one run of every
implementation per round); run it on a quiet machine (the load average is printed).  The
Warp rows run on one CPU thread (``CONSTRAINT_LAB_WARP_THREADS=1``, as the references do),
and the colored central and symbolic rows once more with the backend's own team of threads
(``solver.cpu_team``: every core, by the size of the colors).  Targets: colored
central on warp >= 5x faster than numpy's colored central and <= 1.5x the analytic kernel;
symbolic <= 1.2x; serial gauss-seidel on warp <= 3x warp colored.  Memory O(constraints):
the bytes of the Warp arrays a solver holds, per constraint, printed per size (the same at
every size); that a call allocates none is ``test_sweeps_and_steps_allocate_nothing_on_warp``.

    python benchmarks/bench_warp.py [--sizes 64 256] [--sweeps 20] [--repeats 5] [--compile] [--jax]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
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


@wp.kernel
def analytic_color(
    x: wp.array(dtype=wp.vec3d),
    i: wp.array(dtype=wp.int32),
    j: wp.array(dtype=wp.int32),
    rest: wp.array(dtype=wp.float64),
    w: wp.array(dtype=wp.float64),
    offset: int,
):
    """One color of PBD distance constraints, analytic gradient (a - b) / |a - b|."""
    t = offset + wp.tid()
    a = i[t]
    b = j[t]
    d = x[a] - x[b]
    length = wp.length(d)
    s = (length - rest[t]) / ((w[a] + w[b]) * length)
    if wp.isfinite(s):
        x[a] = x[a] - (w[a] * s) * d
        x[b] = x[b] + (w[b] * s) * d


@wp.func
def distance_value(pa: wp.vec3d, pb: wp.vec3d, rest: wp.float64):
    return wp.length(pa - pb) - rest


@wp.kernel
def central_fd_color(
    x: wp.array(dtype=wp.vec3d),
    i: wp.array(dtype=wp.int32),
    j: wp.array(dtype=wp.int32),
    rest: wp.array(dtype=wp.float64),
    w: wp.array(dtype=wp.float64),
    offset: int,
):
    """The same PBD update with the gradient by central differences in the kernel, written by
    hand: the six coordinates perturbed by +-h, h = 6e-6 |a - b| / 2 (the cube-root-of-eps
    step, relative to the configuration's size).  What a Warp user who does not derive the
    gradient writes: the floor for any black-box central difference of this error function."""
    t = offset + wp.tid()
    a = i[t]
    b = j[t]
    pa = x[a]
    pb = x[b]
    r = rest[t]
    c = distance_value(pa, pb, r)
    h = wp.float64(6.0554544523933395e-06) * wp.length(pa - pb) * wp.float64(0.5)
    ga = wp.vec3d()
    gb = wp.vec3d()
    for k in range(3):
        e = wp.vec3d()
        e[k] = h
        ga[k] = (distance_value(pa + e, pb, r) - distance_value(pa - e, pb, r)) / (h + h)
        gb[k] = (distance_value(pa, pb + e, r) - distance_value(pa, pb - e, r)) / (h + h)
    s = c / (w[a] * wp.dot(ga, ga) + w[b] * wp.dot(gb, gb))
    if wp.isfinite(s):
        x[a] = pa - (w[a] * s) * ga
        x[b] = pb - (w[b] * s) * gb


@wp.kernel
def xpbd_color(
    x: wp.array(dtype=wp.vec3d),
    i: wp.array(dtype=wp.int32),
    j: wp.array(dtype=wp.int32),
    rest: wp.array(dtype=wp.float64),
    w: wp.array(dtype=wp.float64),
    compliance: wp.array(dtype=wp.float64),
    lam: wp.array(dtype=wp.float64),
    inv_dt2: wp.float64,
    offset: int,
):
    """XPBD by hand with the analytic gradient (as in Warp's own ``integrator_xpbd`` springs):
    the multiplier, compliance alpha / h^2 and a zero-length guard -- the bookkeeping the
    generated kernels do too, without their degenerate-instance and overflow tests."""
    t = offset + wp.tid()
    a = i[t]
    b = j[t]
    d = x[a] - x[b]
    length = wp.length(d)
    if length > wp.float64(0.0):
        n = d / length
        at = compliance[t] * inv_dt2
        dlam = (-(length - rest[t]) - at * lam[t]) / (w[a] + w[b] + at)
        lam[t] = lam[t] + dlam
        x[a] = x[a] + (w[a] * dlam) * n
        x[b] = x[b] - (w[b] * dlam) * n


class AnalyticWarp:
    """The reference: the hand-written kernel, one recorded launch per color; ``kernel`` one
    of the hand-written kernels above."""

    def __init__(self, x0: np.ndarray, inv_mass: np.ndarray, colors: list[np.ndarray], kernel=analytic_color):
        i = np.concatenate([c[:, 0] for c in colors]).astype(np.int32)
        j = np.concatenate([c[:, 1] for c in colors]).astype(np.int32)
        self.x = wp.zeros(len(x0), dtype=wp.vec3d, device="cpu")
        args = [
            self.x,
            wp.array(i, device="cpu"),
            wp.array(j, device="cpu"),
            wp.array(np.linalg.norm(x0[i] - x0[j], axis=1), dtype=wp.float64, device="cpu"),
            wp.array(inv_mass, dtype=wp.float64, device="cpu"),
        ]
        if kernel is xpbd_color:
            self.lam = wp.zeros(len(i), dtype=wp.float64, device="cpu")
            args += [wp.zeros(len(i), dtype=wp.float64, device="cpu"), self.lam, 1.0]
        offsets = np.cumsum([0] + [len(c) for c in colors])
        self.cmds = [
            wp.launch(
                kernel,
                dim=int(offsets[k + 1] - offsets[k]),
                inputs=[*args, int(offsets[k])],
                device="cpu",
                record_cmd=True,
            )
            for k in range(len(colors))
        ]

    def run(self, start: np.ndarray, sweeps: int) -> np.ndarray:
        self.x.assign(start)
        if hasattr(self, "lam"):
            self.lam.zero_()
        for _ in range(sweeps):
            for cmd in self.cmds:
                cmd.launch()
        wp.synchronize_device("cpu")
        return self.x.numpy()


class JaxColored:
    """The issue's JAX yardstick: the distance error function written in ``jax.numpy``, its
    gradient by ``jax.vmap(jax.grad(...))``, the same PBD update and 8 colors, all sweeps in
    one ``jax.jit`` (float64; XLA's CPU backend may use every core).  Only with ``--jax``
    (``pip install jax``; not a dependency of constraint_lab)."""

    def __init__(self, x0: np.ndarray, inv_mass: np.ndarray, colors: list[np.ndarray], sweeps: int):
        import jax
        import jax.numpy as jnp

        jax.config.update("jax_enable_x64", True)

        def value(a, b, rest):
            return jnp.sqrt(jnp.sum((a - b) ** 2)) - rest

        grad = jax.vmap(jax.grad(value, argnums=(0, 1)))
        batch = jax.vmap(value)
        w = jnp.asarray(inv_mass)
        per_color = [
            (jnp.asarray(c[:, 0]), jnp.asarray(c[:, 1]), jnp.asarray(np.linalg.norm(x0[c[:, 0]] - x0[c[:, 1]], axis=1)))
            for c in colors
        ]

        def sweep(_, x):
            for i, j, rest in per_color:
                a, b = x[i], x[j]
                ga, gb = grad(a, b, rest)
                wa, wb = w[i], w[j]
                denom = wa * jnp.sum(ga * ga, axis=1) + wb * jnp.sum(gb * gb, axis=1)
                s = jnp.where(denom > 0, batch(a, b, rest) / jnp.where(denom > 0, denom, 1.0), 0.0)
                x = x.at[i].add(-(wa * s)[:, None] * ga).at[j].add(-(wb * s)[:, None] * gb)
            return x

        self._run = jax.jit(lambda x: jax.lax.fori_loop(0, sweeps, sweep, x))
        self.sweeps = sweeps

    def run(self, start: np.ndarray, sweeps: int) -> np.ndarray:
        assert sweeps == self.sweeps
        return np.asarray(self._run(start).block_until_ready())


def held_bytes(root) -> int:
    """Bytes of the Warp arrays that ``root`` holds (its attributes, and those of the
    constraint_lab objects among them, through lists, tuples and dicts; not into Warp's own
    objects), each array once and only those that own their memory: what a solver keeps on
    the device (a view of a numpy array or of another Warp array is free)."""
    seen, total, todo = set(), 0, [root]
    while todo:
        obj = todo.pop()
        if id(obj) in seen or isinstance(obj, (str, bytes, int, float, np.ndarray, type)):
            continue
        seen.add(id(obj))
        if isinstance(obj, wp.array):
            total += obj.capacity if obj.deleter is not None else 0
        elif isinstance(obj, dict):
            todo.extend(obj.values())
        elif isinstance(obj, (list, tuple, set)):
            todo.extend(obj)
        elif hasattr(obj, "__dict__") and type(obj).__module__.startswith("constraint_lab"):
            todo.extend(vars(obj).values())
    return total


def timed(fn, rounds: list[float]) -> None:
    """Wall-clock time (the team of CPU threads works in parallel: its CPU time is the sum of
    its threads').  Run it on a quiet machine; the load average is printed at the start."""
    t = time.perf_counter()
    fn()
    rounds.append(time.perf_counter() - t)


def bench(N: int, sweeps: int, repeats: int, numpy_repeats: int, jax: bool = False) -> None:
    scene, colors, x0 = cloth(N, dim=3)
    start = scene.positions.copy()
    k = sum(len(c) for c in colors)
    ref = AnalyticWarp(x0, scene.inv_mass, colors)
    by_hand = {
        "hand-written central FD warp": AnalyticWarp(x0, scene.inv_mass, colors, central_fd_color),
        "hand-written XPBD warp": AnalyticWarp(x0, scene.inv_mass, colors, xpbd_color),
    }
    if jax:
        by_hand["jax jit vmap(grad) (all cores)"] = JaxColored(x0, scene.inv_mass, colors, sweeps)

    def solver_runs(backend: str, scheme: str, gradient: str, threads: str | None = None):
        kw = {"device": "cpu"} if backend == "warp" else {}
        if threads is None:
            os.environ.pop(THREADS_ENV, None)  # the backend's own choice
        else:
            os.environ[THREADS_ENV] = threads
        solver = cl.Solver(scene, gradient=gradient, scheme=scheme, backend=backend, **kw)
        os.environ.pop(THREADS_ENV, None)
        out = {"threads": getattr(solver.backend, "parties", 1), "solver": solver}

        def project():
            scene.positions[...] = start
            out["residual"] = solver.project(sweeps)[-1]

        def sweeps_only():
            b = solver.backend
            b.refresh(scene.inv_mass, 1.0)
            if backend == "warp":
                b._put(b.x, start)
                b._run(lambda me: b._calls(me, 1, sweeps))  # one launch per thread (one batch)
                wp.synchronize_device("cpu")
            else:
                x = start.copy()
                for _ in range(sweeps):
                    b.sweep(x)

        return project, sweeps_only, out

    impls = {}
    for scheme, gradient in [
        ("colored", "central"),
        ("colored", "forward"),
        ("colored", "richardson"),
        ("colored", "symbolic"),
        ("gauss-seidel", "central"),
        ("jacobi", "central"),
    ]:
        impls[f"warp {scheme} {gradient}"] = solver_runs("warp", scheme, gradient, threads="1")
    team = {}
    for scheme, gradient in [("colored", "central"), ("colored", "symbolic"), ("jacobi", "central")]:
        # the backend's own thread count (all CPUs, by size)
        runs = team[gradient if scheme == "colored" else scheme] = solver_runs("warp", scheme, gradient)
        impls[f"warp {scheme} {gradient} x{runs[2]['threads']} threads"] = runs
    impls["numpy colored central"] = solver_runs("numpy", "colored", "central")

    times: dict[str, list[float]] = {"analytic warp (ref)": [], **{name: [] for name in by_hand}}
    for name in impls:
        times[name + " | project"] = []
        times[name + " | sweeps"] = []
    for hand in [ref, *by_hand.values()]:
        hand.run(start, sweeps)  # warm (compiled before timing)
    for project, sweeps_only, _ in impls.values():
        project()
        sweeps_only()
    ref_x = ref.run(start, sweeps)
    off = {name: float(np.max(np.abs(hand.run(start, sweeps) - ref_x))) for name, hand in by_hand.items()}
    for r in range(repeats):  # interleaved rounds: load on a shared machine hits every column
        timed(lambda: ref.run(start, sweeps), times["analytic warp (ref)"])
        for name, hand in by_hand.items():
            timed(lambda: hand.run(start, sweeps), times[name])
        for project, sweeps_only, _ in impls.values():
            if name.startswith("numpy") and r >= numpy_repeats:
                continue
            timed(project, times[name + " | project"])
            timed(sweeps_only, times[name + " | sweeps"])
    best = {name: min(ts) for name, ts in times.items()}
    t_ref = best["analytic warp (ref)"]
    ci = k * sweeps
    print(
        f"\n{N}x{N} cloth, 3D: {k} constraints, {len(colors)} colors, {sweeps} sweeps, "
        f"device cpu ({ci} constraint-iterations)"
    )
    print(f"{'implementation':44s} {'ms':>9s} {'ns/c-it':>8s} {'x ref':>7s}  final residual")
    for name in ["analytic warp (ref)", *by_hand]:
        t = best[name]
        gap = f"  max |x - x_ref| {off[name]:.1e}" if name in off else ""
        print(f"{name:44s} {t * 1e3:9.2f} {t / ci * 1e9:8.1f} {t / t_ref:7.2f}{gap}")
    for name, (_, _, out) in impls.items():
        for col in ("project", "sweeps"):
            t = best[f"{name} | {col}"]
            res = f"  {out['residual']:.2e}" if col == "project" else ""
            print(f"{name + ' | ' + col:44s} {t * 1e3:9.2f} {t / ci * 1e9:8.1f} {t / t_ref:7.2f}{res}")
    scene.positions[...] = start
    team_central = next(name for name in impls if name.startswith("warp colored central x"))
    for name in ("warp colored central", team_central):  # O(constraints): the same bytes at every size
        held = held_bytes(impls[name][2]["solver"].backend)
        print(f"device memory held by {name}: {held / 2**20:.2f} MiB, {held / k:.0f} bytes per constraint")
    print(
        f"reference final residual {max(np.abs(np.linalg.norm(ref_x[c[:, 0]] - ref_x[c[:, 1]], axis=1) - np.linalg.norm(x0[c[:, 0]] - x0[c[:, 1]], axis=1)).max() for c in colors):.2e}"
    )

    def ratio(a, b):
        return best[a] / best[b]

    s = "sweeps"
    many = {g: f"warp colored {g} x{team[g][2]['threads']} threads" for g in ("central", "symbolic")}
    many["jacobi"] = f"warp jacobi central x{team['jacobi'][2]['threads']} threads"
    print("targets (sweeps only; project in brackets), one thread:")
    print(
        f"  numpy colored central / warp colored central = "
        f"{ratio(f'numpy colored central | {s}', f'warp colored central | {s}'):.1f}x  (>= 5) "
        f"[{ratio('numpy colored central | project', 'warp colored central | project'):.1f}x]"
    )
    print(
        f"  warp colored central / analytic = {ratio(f'warp colored central | {s}', 'analytic warp (ref)'):.2f}  (<= 1.5) "
        f"[{ratio('warp colored central | project', 'analytic warp (ref)'):.2f}]"
    )
    print(
        f"  warp colored symbolic / analytic = {ratio(f'warp colored symbolic | {s}', 'analytic warp (ref)'):.2f}  (<= 1.2) "
        f"[{ratio('warp colored symbolic | project', 'analytic warp (ref)'):.2f}]"
    )
    central, symbolic, jacobi = many["central"], many["symbolic"], many["jacobi"]
    print(
        f"the same with the backend's team of CPU threads ({team['central'][2]['threads']}; the references run on one):"
    )
    print(
        f"  numpy colored central / warp colored central = "
        f"{ratio(f'numpy colored central | {s}', f'{central} | {s}'):.1f}x  (>= 5) "
        f"[{ratio('numpy colored central | project', f'{central} | project'):.1f}x]"
    )
    print(
        f"  warp colored central / analytic = {ratio(f'{central} | {s}', 'analytic warp (ref)'):.2f}  "
        f"[{ratio(f'{central} | project', 'analytic warp (ref)'):.2f}]"
    )
    print(
        f"  warp colored symbolic / analytic = {ratio(f'{symbolic} | {s}', 'analytic warp (ref)'):.2f}  "
        f"[{ratio(f'{symbolic} | project', 'analytic warp (ref)'):.2f}]"
    )
    print(
        f"  speed-up of the team over one thread: central "
        f"{ratio(f'warp colored central | {s}', f'{central} | {s}'):.2f}x, symbolic "
        f"{ratio(f'warp colored symbolic | {s}', f'{symbolic} | {s}'):.2f}x, jacobi central "
        f"{ratio(f'warp jacobi central | {s}', f'{jacobi} | {s}'):.2f}x"
    )
    print("beside the targets, against the other hand-written kernels:")
    print(
        f"  warp colored central / hand-written central FD = "
        f"{ratio(f'warp colored central | {s}', 'hand-written central FD warp'):.2f}"
    )
    print(
        f"  warp colored symbolic / hand-written XPBD = "
        f"{ratio(f'warp colored symbolic | {s}', 'hand-written XPBD warp'):.2f}"
    )
    if jax:
        j = "jax jit vmap(grad) (all cores)"
        print(
            f"  the team's colored central / jax = {ratio(f'{central} | {s}', j):.2f}, "
            f"symbolic / jax = {ratio(f'{symbolic} | {s}', j):.2f}  (the team's goal: <= 1)"
        )
    print(
        f"  warp gauss-seidel / warp colored (central) = "
        f"{ratio(f'warp gauss-seidel central | {s}', f'warp colored central | {s}'):.2f}  (<= 3)"
    )


COMPILE_SNIPPET = """
import time, sys
t0, c0 = time.perf_counter(), time.process_time()
import numpy as np, constraint_lab as cl
sys.path.insert(0, {bench!r})
from bench_solver import cloth
scene, _, _ = cloth(64, dim=3)
t1, c1 = time.perf_counter(), time.process_time()
solver = cl.Solver(scene, backend="warp", device="cpu")
solver.project(1)
t2, c2 = time.perf_counter(), time.process_time()
print(f"{{t1 - t0:.2f}} {{t2 - t1:.2f}} {{c2 - c1:.2f}}")
"""


def compile_times() -> None:
    """First compile (empty caches) and cached start, each in a fresh process."""
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(
            os.environ, WARP_CACHE_PATH=os.path.join(tmp, "warp"), CONSTRAINT_LAB_WARP_CACHE=os.path.join(tmp, "cl")
        )
        code = COMPILE_SNIPPET.format(bench=str(Path(__file__).parent))
        for label in ("first compile (empty caches)", "cached start"):
            out = subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
            ).stdout.split()
            print(
                f"{label:30s}: imports + scene {float(out[0]):.2f} s; Solver(backend='warp') + "
                f"first project {float(out[1]):.2f} s wall, {float(out[2]):.2f} s CPU"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="*", default=[64, 256])
    ap.add_argument("--sweeps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--compile", action="store_true", help="also measure first-compile and cached-start times")
    ap.add_argument("--jax", action="store_true", help="also time the same sweeps in JAX (needs jax installed)")
    args = ap.parse_args()
    print(
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, numpy {np.__version__}, warp {wp.__version__}, "
        f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}"
    )
    if args.compile:
        compile_times()
    for N in args.sizes:
        bench(N, args.sweeps, args.repeats, numpy_repeats=args.repeats if N <= 64 else 2, jax=args.jax)


if __name__ == "__main__":
    main()
