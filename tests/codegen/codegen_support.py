"""Shared by the codegen tests: the cases, building the C, the flat layout and the check.

The layout is re-derived here from the contract (points then params, vectors row-major)
rather than taken from the package, so a layout bug cannot hide behind itself.
"""

from __future__ import annotations

import ctypes
import importlib.util
import re
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import codegen_cases
import numpy as np
import pytest
from analytic import OFFSETS, coordinate_reference, median_relative_error, translated

import constraint_lab as cl
from constraint_lab.harness.sampling import draw_samples

CC = shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc) on PATH")

# The judged command, plus warnings as errors: generated code must compile clean.
CFLAGS = ["-std=c99", "-O2", "-shared", "-fPIC", "-Wall", "-Wextra", "-pedantic", "-Werror"]

RTOL = 1e-12
VALUE_FLOOR = 1e-3  # values are compared relative to max(|C|, this): C ~ 0.05 after perturbing
SAMPLES = 12
SEED = 20261213


def all_cases() -> list[tuple[cl.Constraint, int]]:
    """Every standard constraint (whatever the library holds now) and every test constraint,
    in every declared dim."""
    stdlib = list(cl.load(plugins_dir=False, entry_points=False).values())
    return [(c, d) for c in stdlib + codegen_cases.TRACEABLE for d in c.dims]


def far_cases() -> list[tuple[cl.Constraint, int]]:
    """:func:`all_cases` except ``sin`` (the name-clash case): its ``exp`` of absolute
    coordinates overflows 1e4 from the origin -- a function of position, not of shape."""
    return [case for case in all_cases() if case[0].name != "sin"]


FAR_TOLERANCE = {0.0: 1e-15, 1e4: 1e-14, 1e6: 1e-14}
"""Median relative gradient error allowed at each offset (issue 15 asks 1e-15 at the origin,
1e-13 away from it; the difference form gives ~2e-16 everywhere)."""


def assert_exact_far_from_the_origin(c: cl.Constraint, d: int, gradient_of) -> None:
    """``gradient_of(x, p) -> grad (n, rows*arity*d)`` (a generated function) has median
    relative error within :data:`FAR_TOLERANCE` of the independent 40-digit reference at the
    harness's poses moved 0, 1e4 and 1e6 from the origin."""
    X, params = configurations(c, d)
    for offset in OFFSETS:
        Xt = translated(X, offset)
        x, p = flat_inputs(c, d, Xt, params)
        ref = coordinate_reference(c, d, Xt, params)
        err = median_relative_error(np.asarray(gradient_of(x, p)), ref)
        assert err <= FAR_TOLERANCE[offset], f"{c.name} {d}D at {offset:g}: median error {err:.1e}"


def case_id(case) -> str:
    c, d = case
    return f"{c.name}-{d}d"


def function_name(source: str, lang: str) -> str:
    pattern = r"^void (\w+)\(" if lang == "c" else r"^def (\w+)\("
    return re.search(pattern, source, re.M).group(1)


def configurations(c: cl.Constraint, d: int):
    """Non-degenerate perturbed poses (the harness's sampling) and their params."""
    s = draw_samples(c, d, SAMPLES, SEED)
    return s.X, s.params


def flat_inputs(c: cl.Constraint, d: int, X: np.ndarray, params: dict) -> tuple[np.ndarray, np.ndarray]:
    """``x (n, arity*d)`` and ``p (n, n_params)`` in the documented order."""
    n = X.shape[0]
    x = np.ascontiguousarray(X.reshape(n, -1))
    cols = [np.zeros((n, 0))]
    for name, spec in c.param_specs.items():
        shape = spec.resolved_shape(d)
        v = np.asarray(params[name], dtype=float)
        v = np.broadcast_to(v, v.shape[: v.ndim - len(shape)] + shape)
        cols.append(
            np.broadcast_to(v.reshape(v.shape[: v.ndim - len(shape)] + (-1,)), (n, int(np.prod(shape, dtype=int))))
        )
    return x, np.ascontiguousarray(np.concatenate(cols, axis=1))


def reference(c: cl.Constraint, d: int, X: np.ndarray, params: dict):
    """``(values (n, rows), grad (n, rows*arity*d))`` from the sympy expression in mpmath."""
    vals, grad = c.symbolic(d).value_and_gradient_mp(X, params, dps=40)
    return vals, grad.reshape(X.shape[0], -1)


def assert_batch_matches_the_reference(fn, c: cl.Constraint, d: int) -> None:
    """``fn(x, p) -> (c, grad)`` (a generated python or warp function) on the case's batch:
    the contract's shapes, and values and gradients as the 40-digit reference's."""
    X, params = configurations(c, d)
    x, p = flat_inputs(c, d, X, params)
    values, grad = fn(x, p)
    assert values.shape == (len(x), c.rows_for(d)) and grad.shape == (len(x), c.rows_for(d) * c.arity * d)
    assert_matches(c, values, grad, *reference(c, d, X, params))


def assert_matches(c: cl.Constraint, values, grad, ref_values, ref_grad, rtol: float = RTOL):
    """Values within ``rtol`` of ``max(|C|, VALUE_FLOOR)``; each gradient row within ``rtol``
    of its largest entry (the precision the row is known to)."""
    rows = np.shape(ref_values)[-1]
    values, ref_values = np.asarray(values), np.asarray(ref_values)
    assert np.all(np.isfinite(ref_values)) and np.all(np.isfinite(ref_grad))
    v_err = np.abs(values - ref_values) / np.maximum(np.abs(ref_values), VALUE_FLOOR)
    g = np.asarray(grad).reshape(len(grad), rows, -1)
    gr = np.asarray(ref_grad).reshape(len(grad), rows, -1)
    g_scale = np.max(np.abs(gr), axis=-1, keepdims=True)
    g_err = np.abs(g - gr) / np.where(g_scale > 0, g_scale, 1.0)
    assert v_err.max() <= rtol, f"{c.name}: value error {v_err.max():.2e}"
    assert g_err.max() <= rtol, f"{c.name}: gradient error {g_err.max():.2e}"


# --------------------------------------------------------------------------- C


class CLibrary:
    """Generated C of many constraints, compiled into one shared library per dimension
    (a constraint appears once per library, so every function keeps its own default name)."""

    def __init__(self, cases, folder: Path):
        self.names: dict[tuple[str, int], str] = {}
        by_dim: dict[int, list[Path]] = {}
        for c, d in cases:
            source = c.codegen("c", d)
            self.names[c.name, d] = function_name(source, "c")
            path = folder / f"{self.names[c.name, d]}_{d}d.c"
            path.write_text(source)
            by_dim.setdefault(d, []).append(path)
        with ThreadPoolExecutor(max_workers=2) as pool:  # one cc per dimension, side by side
            libs = dict(
                zip(
                    by_dim, pool.map(lambda item: compile_shared(item[1], folder / f"lib{item[0]}d.so"), by_dim.items())
                )
            )
        self.libs = {d: ctypes.CDLL(str(path)) for d, path in libs.items()}

    def function(self, c: cl.Constraint, d: int):
        fn = self.libs[d][self.names[c.name, d]]
        fn.restype = None
        fn.argtypes = [ctypes.POINTER(ctypes.c_double)] * 4
        return fn


def compile_shared(sources: list[Path], out: Path, flags=CFLAGS) -> Path:
    proc = subprocess.run([CC, *flags, "-o", str(out), *map(str, sources)], capture_output=True, text=True)
    assert proc.returncode == 0, f"cc failed:\n{proc.stderr[-4000:]}"
    return out


def call_c(fn, c: cl.Constraint, d: int, x: np.ndarray, p: np.ndarray):
    """Call the C function once per configuration; ``(values, grad)`` as for the reference."""
    n = x.shape[0]
    values = np.full((n, c.rows_for(d)), np.nan)
    grad = np.full((n, c.rows_for(d) * c.arity * d), np.nan)
    ptr = ctypes.POINTER(ctypes.c_double)
    p = p if p.shape[1] else np.zeros((n, 1))  # a valid pointer even with no params
    for i in range(n):
        xi, pi = np.ascontiguousarray(x[i]), np.ascontiguousarray(p[i])
        fn(xi.ctypes.data_as(ptr), pi.ctypes.data_as(ptr), values[i].ctypes.data_as(ptr), grad[i].ctypes.data_as(ptr))
    return values, grad


# --------------------------------------------------------------------------- Python


def load_python(source: str, path: Path):
    """Import generated source from ``path`` as a module of its own; its function."""
    path.write_text(source)
    name = f"codegen_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    sys.modules.pop(name, None)
    return getattr(module, function_name(source, "python"))
