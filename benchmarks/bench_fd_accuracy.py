"""Accuracy of the real finite differences 0, 1e4 and 1e6 from the origin, side by side with
numdifftools' default ``nd.Gradient`` on the same poses (its evaluations counted).

Median relative gradient error against the 40-digit reference (the traced expression in
mpmath), per constraint of the standard library, for ``richardson``, ``extrapolated`` and
numdifftools.  Prints a Markdown table (docs/gradients.md quotes it).  Needs numdifftools
(``pip install numdifftools``, in the ``test`` extra).

    python benchmarks/bench_fd_accuracy.py [--samples 16] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np

import constraint_lab as cl
from constraint_lab.gradients import METHODS
from constraint_lab.harness.metrics import finite_median, relative_errors
from constraint_lab.harness.sampling import draw_samples

OFFSETS = (0.0, 1e4, 1e6)
DIRECTION = np.array([0.48, -0.6, 0.64])  # the tests' oblique direction (tests/analytic.py)


def numdifftools_gradient(nd, c, X, params):
    """``nd.Gradient`` of each configuration (scalar constraints); ``(gradient, evaluations per
    gradient)``."""
    n, arity, d = X.shape
    out, calls = np.empty((n, arity * d)), [0]
    for i in range(n):
        p = {k: np.asarray(v)[i : i + 1] if np.ndim(v) else v for k, v in params.items()}

        def f(x, p=p):
            calls[0] += 1
            return float(np.asarray(c.evaluate(x.reshape(1, arity, d), p)).reshape(-1)[0])

        out[i] = nd.Gradient(f)(X[i].reshape(-1))
    return out.reshape(n, 1, arity, d), calls[0] / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    import numdifftools as nd

    reg = cl.load(plugins_dir=False, entry_points=False)
    print(f"numdifftools {nd.__version__}; {args.samples} poses per constraint, seed {args.seed}\n")
    print(
        "| constraint | richardson at 0 / 1e4 / 1e6 | extrapolated at 0 / 1e4 / 1e6 "
        "| numdifftools at 0 / 1e4 / 1e6 | evaluations (extrapolated / numdifftools) |"
    )
    print("| --- | --- | --- | --- | --- |")
    for name in sorted(reg):
        c = reg[name]
        for d in c.dims:
            if c.rows_for(d) != 1:
                continue  # numdifftools' Gradient is for scalar functions
            s = draw_samples(c, d, args.samples, args.seed)
            cols = {"richardson": [], "extrapolated": [], "nd": []}
            nd_evals = 0.0
            for offset in OFFSETS:
                X = s.X + offset * DIRECTION[:d] / np.linalg.norm(DIRECTION[:d])
                ref = c.symbolic(d).value_and_gradient_mp(X, s.params)[1]
                for m in ("richardson", "extrapolated"):
                    g = c.gradient(X, m, **s.params).reshape(ref.shape)
                    cols[m].append(finite_median(relative_errors(g, ref)))
                g, nd_evals = numdifftools_gradient(nd, c, X, s.params)
                cols["nd"].append(finite_median(relative_errors(g, ref)))
            fmt = lambda v: " / ".join(f"{x:.1e}" for x in v)  # noqa: E731
            print(
                f"| {name} {d}D | {fmt(cols['richardson'])} | {fmt(cols['extrapolated'])} | "
                f"{fmt(cols['nd'])} | {METHODS['extrapolated'].evaluations(c.arity, d)} / {nd_evals:.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
