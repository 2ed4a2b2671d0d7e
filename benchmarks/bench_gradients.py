"""Cost of a vectorized central-difference gradient against single batched evaluations.

Target (issue 2): a central gradient over a batch of 10,000 configurations costs at most
1.3 x (2 * arity * d) single batched error evaluations.  Both are measured here, in the same
process, as the best of several repeats; the ratio is what matters, not the seconds.

    python benchmarks/bench_gradients.py [--batch 10000] [--repeats 15]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

import constraint_lab as cl
from constraint_lab.gradients import value_and_gradient


def standard_library():
    """distance, angle and volume from the standard library, as a user would load them."""
    reg = cl.load(plugins_dir=False, entry_points=False)
    return reg["distance"], reg["angle"], reg["volume"]


def best_time(fn, repeats: int) -> float:
    fn()  # warm up caches and allocator
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def measure(c, d: int, batch: int, repeats: int) -> tuple[float, float, float]:
    rng = np.random.default_rng(0)
    X = c.check_points(rng.normal(size=(batch, c.arity, d)))
    params = {"rest": rng.uniform(0.1, 1.0, size=batch)}
    single = best_time(lambda: c.evaluate(X, params, check=False), repeats)
    grad = best_time(lambda: value_and_gradient(c, X, params, "central", with_value=False), repeats)
    k = 2 * c.arity * d
    return single, grad, grad / (k * single)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    print(
        f"# {platform.machine()} {platform.python_implementation()} {platform.python_version()}, "
        f"numpy {np.__version__}, batch {args.batch}"
    )
    print(f"{'constraint':<10} {'d':>2} {'evals':>5} {'single ms':>10} {'central ms':>11} {'ratio':>6}")
    worst = 0.0
    for c in standard_library():
        for d in c.dims:
            single, grad, ratio = measure(c, d, args.batch, args.repeats)
            worst = max(worst, ratio)
            print(f"{c.name:<10} {d:>2} {2 * c.arity * d:>5} {single * 1e3:>10.3f} {grad * 1e3:>11.3f} {ratio:>6.2f}")
    print(f"worst ratio {worst:.2f} (target <= 1.30): {'OK' if worst <= 1.3 else 'MISSED'}")


if __name__ == "__main__":
    main()
