"""Per-call overhead of a small scene: ``project(1)`` and ``step`` of a 10-constraint chain.

Issue 29's yardstick: a chain of 10 distance constraints in 3D (one end pinned, the default
solver: colored, central, 10 iterations, gravity), ``solver.project(1)`` and
``solver.step(1/60)`` timed against one public ``c.error`` call on one configuration, in one
process.  For a scene this small a call is its overhead: the checks of the scene, the copies in
and out, the launch (Warp) or the per-color numpy calls (numpy: 2 colors x 10 iterations of
gather, stacked evaluation, update, scatter a step).  Targets: warp <= 2x one ``c.error`` for
both calls, numpy <= 5x.  Best of 5 rounds of many calls each.

    python benchmarks/bench_small.py [--calls 2000]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import constraint_lab as cl


def best(fn, calls: int) -> float:
    for _ in range(min(100, calls)):
        fn()
    times = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        times.append((time.perf_counter() - start) / calls)
    return min(times)


def chain(n: int = 10) -> cl.Scene:
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    x = np.stack([np.arange(n + 1.0), np.zeros(n + 1), np.zeros(n + 1)], 1)
    scene = cl.Scene(x, inv_mass=np.r_[0.0, np.ones(n)])
    scene.add(distance, np.stack([np.arange(n), np.arange(1, n + 1)], 1))
    scene.positions[:, 1] += 0.1 * np.sqrt(np.arange(n + 1))
    return scene


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2000)
    args = ap.parse_args(argv)
    distance = cl.load(plugins_dir=False, entry_points=False)["distance"]
    X = chain().positions[:2][None]
    error = best(lambda: distance.error(X, rest=1.0), args.calls)
    print(f"load average {os.getloadavg()[0]:.2f}; one c.error call: {error * 1e6:.1f} us")
    print(f"{'backend':8} {'project(1)':>12} {'x c.error':>10} {'step':>10} {'x c.error':>10}")
    for backend, calls, target in (("numpy", args.calls // 10, 5), ("warp", args.calls, 2)):
        scene = chain()
        solver = cl.Solver(
            scene, backend=backend, gravity=(0.0, -9.81, 0.0), **({"device": "cpu"} if backend == "warp" else {})
        )
        project = best(lambda solver=solver: solver.project(1), calls)
        step = best(lambda solver=solver: solver.step(1 / 60), max(10, calls // 4))
        print(
            f"{backend:8} {project * 1e6:9.1f} us {project / error:9.1f}x {step * 1e6:7.1f} us {step / error:9.1f}x"
            f"   (target <= {target}x)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
