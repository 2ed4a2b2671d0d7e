"""The Warp backend's default CPU team against one thread, on an idle and on a busy machine.

Issue 29's scene: a 32 x 32 cloth in 3D (``bench_solver.cloth``), ``rounds`` x 30 ``step(1/60)``
calls of the default solver (colored, central, 10 iterations), once with the backend's own
thread count (the default a user gets) and once with ``CONSTRAINT_LAB_WARP_THREADS=1``, in one
process, interleaved.  Each load runs in processes of its own beside the measurement:

* ``idle``: nothing (the team should be clearly ahead of one thread);
* ``spin``: one pure-Python busy loop per core;
* ``numpy``: one process per core multiplying 400 x 400 matrices on numpy's own BLAS threads,
  with 1 ms sleeps between products (short bursts that keep taking cores away);
* ``pytest``: a real ``pytest -n 2`` run of ``tests/gradients`` (restarted when it ends).

The target: under load the default takes no longer than one thread (within noise); idle the
team is clearly ahead.  Times are wall-clock per round of 30 steps, the median of the rounds.

    python benchmarks/bench_team_load.py [--loads idle spin numpy pytest] [--rounds 5] [--size 32]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import constraint_lab as cl
from constraint_lab.solver.cpu_team import THREADS_ENV, usable_cpus

sys.path.insert(0, str(Path(__file__).parent))
from bench_solver import cloth  # noqa: E402  (the same scene)

ROOT = Path(__file__).resolve().parent.parent

SPIN = "while True: pass"
NUMPY = (
    "import time, numpy as np\n"
    "a = np.random.default_rng(0).normal(size=(400, 400))\n"
    "while True:\n"
    "    a = (a @ a) / 400.0\n"
    "    time.sleep(0.001)\n"
)


def start_load(kind: str) -> list[subprocess.Popen]:
    """The processes of one load (none for ``idle``)."""
    cores = os.cpu_count() or 1
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    if kind == "idle":
        return []
    if kind == "spin":
        return [subprocess.Popen([sys.executable, "-c", SPIN], **quiet) for _ in range(cores)]
    if kind == "numpy":
        return [subprocess.Popen([sys.executable, "-c", NUMPY], **quiet) for _ in range(cores)]
    if kind == "pytest":
        loop = (
            "import subprocess, sys\n"
            "while True:\n"
            "    subprocess.run([sys.executable, '-m', 'pytest', '-q', '-n', '2', '-p', 'no:cacheprovider', "
            "'tests/gradients'], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)\n"
        )
        return [subprocess.Popen([sys.executable, "-c", loop], cwd=ROOT, start_new_session=True, **quiet)]
    raise SystemExit(f"unknown load {kind!r}")


def stop_load(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        try:
            os.killpg(p.pid, 9) if p.pid == os.getpgid(p.pid) else p.kill()
        except (ProcessLookupError, PermissionError):
            p.kill()
        p.wait()


def solver(size: int, threads: str | None):
    """A fresh cloth and its default Warp solver, with the thread count forced or not."""
    if threads is None:
        os.environ.pop(THREADS_ENV, None)
    else:
        os.environ[THREADS_ENV] = threads
    try:
        scene, _, _ = cloth(size, dim=3)
        return scene, cl.Solver(scene, backend="warp", device="cpu", gravity=(0.0, -9.81, 0.0))
    finally:
        os.environ.pop(THREADS_ENV, None)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loads", nargs="+", default=["idle", "spin", "numpy", "pytest"])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--size", type=int, default=32)
    ap.add_argument("--steps", type=int, default=30)
    args = ap.parse_args(argv)
    print(f"{os.cpu_count()} CPUs, {usable_cpus()} usable; load average {os.getloadavg()[0]:.2f} before")
    runs = {"default": solver(args.size, None), "one thread": solver(args.size, "1")}
    for name, (_, s) in runs.items():
        print(f"{name}: {s.backend.parties} thread(s)")
    start = {name: scene.positions.copy() for name, (scene, _) in runs.items()}
    rows = []
    for kind in args.loads:
        procs = start_load(kind)
        try:
            time.sleep(2.0 if kind != "idle" else 0.0)  # let the load take the cores
            times: dict[str, list[float]] = {name: [] for name in runs}
            for _ in range(args.rounds):
                for name, (scene, s) in runs.items():
                    scene.positions[...] = start[name]
                    scene.velocities[...] = 0.0
                    t = time.perf_counter()
                    for _ in range(args.steps):
                        s.step(1 / 60)
                    times[name].append(time.perf_counter() - t)
            a, b = runs["default"][0].positions, runs["one thread"][0].positions
            assert np.array_equal(a, b), "the team and one thread must give the same bits"
        finally:
            stop_load(procs)
        med = {name: statistics.median(ts) for name, ts in times.items()}
        spread = {name: (min(ts), max(ts)) for name, ts in times.items()}
        rows.append((kind, med, spread))
    print(f"\n{args.size}x{args.size} cloth, {args.steps} steps a round, median of {args.rounds} rounds (s)")
    print(f"{'load':8} {'default':>9} {'one thread':>11} {'default/one':>12}   spread default | one")
    for kind, med, spread in rows:
        d, o = med["default"], med["one thread"]
        print(
            f"{kind:8} {d:9.3f} {o:11.3f} {d / o:12.2f}   {spread['default'][0]:.3f}-{spread['default'][1]:.3f}"
            f" | {spread['one thread'][0]:.3f}-{spread['one thread'][1]:.3f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
