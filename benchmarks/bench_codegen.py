"""Cost of the generated exact gradient against the finite differences it replaces.

For a batch of configurations of each standard constraint, the time of one value+gradient
with: the vectorized central differences (the reference, ratio 1), sympy's lambdified
gradient (``c.symbolic(d)``), the generated numpy module, and the generated C99 called in a
loop over the batch (compiled here with ``cc -O2``; skipped without a compiler).  All in the
same process, best of several repeats; the ratios matter, not the seconds.

    python benchmarks/bench_codegen.py [--batch 10000] [--repeats 9]
"""

from __future__ import annotations

import argparse
import ctypes
import importlib.util
import platform
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_gradients import best_time  # benchmarks/ is on sys.path when run as a script

import constraint_lab as cl
from constraint_lab.gradients import value_and_gradient
from constraint_lab.harness.sampling import draw_samples

CASES = [("distance", 3), ("angle", 3), ("dihedral", 3), ("strain_triangle", 3)]

# Calls the generated function once per configuration: what an engine's loop does.
BATCH_C = """
void {fn}(const double *x, const double *p, double *c, double *grad);

void {fn}_batch(long n, const double *x, const double *p, double *c, double *grad)
{{
    for (long i = 0; i < n; ++i)
        {fn}(x + {nx} * i, p + {np} * i, c + {rows} * i, grad + {ng} * i);
}}
"""


def flat(c, d, X, params):
    n = X.shape[0]
    cols = [np.zeros((n, 0))]
    for name, spec in c.param_specs.items():
        shape = spec.resolved_shape(d)
        v = np.broadcast_to(np.asarray(params[name], dtype=float), (n,) + shape)
        cols.append(v.reshape(n, -1))
    return np.ascontiguousarray(X.reshape(n, -1)), np.ascontiguousarray(np.concatenate(cols, 1))


def c_batch(c, d, folder: Path):
    """The generated C plus a batch loop, compiled; a callable ``(x, p, out_c, out_g)``."""
    src = c.codegen("c", d)
    fn = src[src.index("void ") + 5 : src.index("(const double *x")]
    n_params = sum(int(np.prod(s.resolved_shape(d), dtype=int)) for s in c.param_specs.values())
    nx = c.arity * d
    (folder / f"{fn}.c").write_text(src)
    (folder / f"{fn}_batch.c").write_text(BATCH_C.format(fn=fn, nx=nx, np=n_params, rows=c.rows, ng=c.rows * nx))
    lib = folder / f"lib{fn}.so"
    subprocess.run(
        [
            "cc",
            "-std=c99",
            "-O2",
            "-shared",
            "-fPIC",
            "-o",
            str(lib),
            str(folder / f"{fn}.c"),
            str(folder / f"{fn}_batch.c"),
        ],
        check=True,
    )
    batch = getattr(ctypes.CDLL(str(lib)), f"{fn}_batch")
    ptr = ctypes.POINTER(ctypes.c_double)
    batch.argtypes = [ctypes.c_long, ptr, ptr, ptr, ptr]
    batch.restype = None

    def run(x, p, out_c, out_g):
        batch(
            len(x), x.ctypes.data_as(ptr), p.ctypes.data_as(ptr), out_c.ctypes.data_as(ptr), out_g.ctypes.data_as(ptr)
        )

    return run


def numpy_module(c, d, folder: Path):
    path = folder / f"gen_{c.name}_{d}.py"
    path.write_text(c.codegen("python", d))
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    src = path.read_text()
    return getattr(module, src[src.index("\ndef ") + 5 : src.index("(x, p")])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args()
    reg = cl.load(plugins_dir=False, entry_points=False)
    have_cc = shutil.which("cc") is not None
    print(
        f"# {platform.machine()} {platform.python_implementation()} {platform.python_version()}, "
        f"numpy {np.__version__}, batch {args.batch}; time per batch relative to central FD"
    )
    print(
        f"{'constraint':<16} {'d':>2} {'central ms':>10} {'lambdify':>9} {'numpy mod':>9} {'C99':>7} {'codegen s':>9}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for name, d in CASES:
            c = reg[name]
            s = draw_samples(c, d, args.batch, seed=1)
            X, params = s.X, s.params
            x, p = flat(c, d, X, params)
            t0 = time.perf_counter()
            c.codegen("c", d)
            gen_seconds = time.perf_counter() - t0
            central = best_time(lambda: value_and_gradient(c, X, params, "central"), args.repeats)
            sym = c.symbolic(d)
            lamb = best_time(lambda: sym.value_and_gradient(X, params), args.repeats)
            mod = numpy_module(c, d, folder)
            module = best_time(lambda: mod(x, p), args.repeats)
            row = f"{name:<16} {d:>2} {central * 1e3:>10.2f} {lamb / central:>9.2f} {module / central:>9.2f}"
            if have_cc:
                run = c_batch(c, d, folder)
                out_c = np.empty((len(x), c.rows))
                out_g = np.empty((len(x), c.rows * c.arity * d))
                native = best_time(lambda: run(x, p, out_c, out_g), args.repeats)
                row += f" {native / central:>7.3f}"
            else:
                row += f" {'no cc':>7}"
            print(row + f" {gen_seconds:>9.2f}")


if __name__ == "__main__":
    main()
