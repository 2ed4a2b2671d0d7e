"""Generated code is run and checked against the constraint before anyone gets it.

A printer that got a name or an expression wrong produces code that compiles (or does not)
and computes something else: ``k[0]`` of a vector param and a scalar param ``k_0`` printed as
one variable gave ``C = -5`` where ``c.error`` gives ``-1``.  So every generator hands its
source to :func:`checked` before returning it: the program is evaluated -- the numpy module
executed in process, the C function compiled and called where a C compiler is found, the
Warp module built and launched on Warp's CPU device where ``warp`` imports -- at
:data:`POSES` perturbed poses of the constraint's own sampler, and compared with

* ``c.error`` (the user's float64 function: what the trace must reproduce) for ``C``,
  within :data:`RTOL` of the largest ``|C|`` of the poses;
* the trace's exact gradient in float64 for ``dC/dx``, within :data:`RTOL` of each row's
  largest entry;

and where either is off, against the trace's exact (40-digit) values: a formula that loses
digits in float64 (written expanded, far from the origin) is accepted when the program, and
``c.error``, are within :data:`NOISE` times the trace's own float64 rounding noise of the
exact value.  A wrong program is off by the size of the values, not by rounding.
A function that mixes its batch or is not deterministic is refused with the harness's
``ConstraintError`` first: no trace can reproduce it, and that is not our bug.

Code that disagrees, or does not compile, is never returned: :class:`GeneratedCodeMismatch`
names the constraint, the language and the first difference.  It is not an error of the
constraint (that would be ``NotTraceable``) but of constraint_lab, so the CLI reports it as an
internal error (exit 4).  A toolchain that is absent, or that cannot build even a trivial
program, skips that language's run (the source is then returned unchecked there).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import importlib.util
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..authoring.determinism import check_batch_independent, check_deterministic
from ..errors import ConstraintError
from ..scale import length_scale
from .program import Kernel

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint

POSES = 4
"""Perturbed poses each generated program is run at."""

SEED = 20260301
"""The poses' seed (fixed: the same constraint is checked at the same poses every time)."""

RTOL = 1e-12
"""Relative agreement required of the generated values and gradients."""

NOISE = 100.0
"""A generated program may differ from the exact value by this many times the rounding noise
of the trace's own float64 evaluation (how far it is off the exact value, and how far a few
ulps of the inputs move it: what any float64 program of an ill-conditioned formula has), on
top of :data:`RTOL`."""

NOISE_PROBES = 8
"""Evaluations at inputs moved by a few ulps that measure that noise."""

Run = Callable[[str, Kernel, np.ndarray, np.ndarray], "tuple[np.ndarray, np.ndarray] | None"]
"""``run(source, kernel, x (n, arity*d), p (n, n_params)) -> (c (n, rows), grad (n, rows*arity*d))``,
or None when this machine cannot run the language."""


class GeneratedCodeMismatch(RuntimeError):
    """Generated code that does not compute the constraint it was generated from (a bug of
    constraint_lab's printers or tracer); the message names the constraint and language."""


def checked(k: Kernel, source: str, language: str, run: Run) -> str:
    """``source`` once ``run`` has shown that it computes ``k``'s constraint (see the module
    docstring); :class:`GeneratedCodeMismatch` otherwise."""
    c, d = k.constraint, k.d
    X, params = _poses(c, d)
    x, p = flat_inputs(c, d, X, params)
    where = f"constraint '{c.name}' ({d}D): the generated {language} code"
    try:
        got = run(source, k, x, p)
    except GeneratedCodeMismatch as exc:
        raise GeneratedCodeMismatch(f"{where} {exc}; it was not written (a bug of constraint_lab)") from None
    if got is None:
        return source
    values, grad = (np.asarray(a, dtype=float).reshape(len(x), -1) for a in got)
    problem = _disagreement(c, d, X, params, values, grad)
    if problem:
        raise GeneratedCodeMismatch(f"{where} {problem}; it was not written (a bug of constraint_lab)")
    return source


PERTURBATION = 0.05
"""The poses are rest poses moved by this many length scales (``N(0, 1)`` per coordinate),
as the report's are: C is not 0 there, so a wrong program cannot hide behind a zero."""


def _poses(c: "Constraint", d: int) -> tuple[np.ndarray, dict]:
    """Perturbed poses and their params: rest poses from the constraint's own ``sampler``
    (``X`` or ``(X, params)``) where it has one that works, else standard normal points; the
    params the sampler did not give solved so that C = 0 at the rest pose, or -- where that
    cannot be done (C does not depend on them, more unknowns than rows) -- drawn from
    [0.5, 1.5).  (The report's sampling lives above this layer; these need not be its poses,
    only well inside the function's domain.)"""
    rng = np.random.default_rng(SEED)
    rest, given = _rest_poses(c, d, rng)
    try:
        params = c.solve_params(rest, **given)
    except ConstraintError:
        params = dict(given)
        for p, spec in c.param_specs.items():
            if p not in params and spec.required:
                params[p] = 0.5 + rng.random((POSES, *spec.resolved_shape(d)))
    X = rest + PERTURBATION * length_scale(rest)[:, None, None] * rng.normal(size=rest.shape)
    return X, params


def _rest_poses(c: "Constraint", d: int, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    if c.sampler is not None:
        try:
            out = c.sampler(rng, POSES, d)
            given: dict = {}
            if isinstance(out, tuple) and len(out) == 2 and isinstance(out[1], dict):
                out, given = out
            X = np.asarray(out, dtype=float)
            if X.shape == (POSES, c.arity, d) and np.all(np.isfinite(X)):
                return X, dict(given)
        except Exception:  # noqa: S110 -- a broken sampler is the report's to say; any poses do here
            pass
    return rng.normal(size=(POSES, c.arity, d)), {}


def flat_inputs(c: "Constraint", d: int, X: np.ndarray, params: dict) -> tuple[np.ndarray, np.ndarray]:
    """``x (n, arity*d)`` and ``p (n, n_params)`` in the generated code's layout: points one
    after the other, params in declared order, each flattened row-major."""
    n = X.shape[0]
    cols = [np.zeros((n, 0))]
    for name, spec in c.param_specs.items():
        shape = spec.resolved_shape(d)
        v = np.asarray(params[name], dtype=float)
        v = np.broadcast_to(v, (n, *shape))  # per pose (leading n) or one value for all
        cols.append(v.reshape(n, -1))
    return np.ascontiguousarray(X.reshape(n, -1), dtype=float), np.ascontiguousarray(np.concatenate(cols, axis=1))


def _disagreement(c, d: int, X, params, values, grad) -> str | None:
    """What the generated values and gradient get wrong at the poses, or None."""
    with np.errstate(all="ignore"):  # inf - inf where the function itself overflows: not valid
        return _compare(c, d, X, params, values, grad)


def _compare(c, d: int, X, params, values, grad) -> str | None:
    n, rows = len(X), c.rows_for(d)
    if values.shape != (n, rows) or grad.shape != (n, rows * c.arity * d):
        return f"returns C shaped {values.shape} and dC/dx shaped {grad.shape} for {n} poses"
    fn = c.evaluate(X, params, check=False).reshape(n, rows)
    sym = c.symbolic(d)
    v64, g64 = sym.value_and_gradient(X, params)
    v64, g64, g = v64.reshape(n, rows), g64.reshape(n, rows, -1), grad.reshape(n, rows, -1)
    valid = np.all(np.isfinite(fn), axis=1) & np.all(np.isfinite(g64), axis=(1, 2))
    if not valid.any():
        return None  # the function is not finite at any pose: nothing to compare with
    value_tol = RTOL * np.max(np.abs(fn[valid]), axis=0)
    grad_tol = RTOL * np.max(np.abs(g64), axis=2, keepdims=True)
    value_off = ~(np.abs(values - fn) <= value_tol) & valid[:, None]
    grad_off = ~(np.abs(g - g64) <= grad_tol) & valid[:, None, None]
    if not (value_off.any() or grad_off.any()):
        return None
    # a function that is not one value per configuration cannot be reproduced by any trace:
    # that is the constraint's error (ConstraintError, naming it), not ours
    check_deterministic(c, X, params)
    check_batch_independent(c, X, params)
    # Rounding, or a wrong program?  A formula that loses digits in float64 (expanded far from
    # the origin) loses about as many in every float64 program of it: the trace's own float64
    # evaluation, off its exact value and moved by a few ulps of the inputs, shows how many.
    ev, ge = sym.value_and_gradient_mp(X, params)
    ev, ge = ev.reshape(n, rows), ge.reshape(n, rows, -1)
    value_noise, grad_noise = np.abs(v64 - ev), np.abs(g64 - ge)
    rng = np.random.default_rng(SEED)
    for _ in range(NOISE_PROBES):
        nudged = X * (1.0 + 4.0 * np.finfo(float).eps * rng.uniform(-1.0, 1.0, X.shape))
        v, g_ = sym.value_and_gradient(nudged, params)
        value_noise = np.fmax(value_noise, np.abs(v.reshape(n, rows) - v64))
        grad_noise = np.fmax(grad_noise, np.abs(g_.reshape(n, rows, -1) - g64))
    value_tol = value_tol + NOISE * value_noise
    grad_tol = grad_tol + NOISE * grad_noise
    value_off &= ~((np.abs(fn - ev) <= value_tol) & (np.abs(values - ev) <= value_tol))
    grad_off &= ~(np.abs(g - ge) <= grad_tol)
    poses = int(valid.sum())
    if value_off.any():
        i, r = np.argwhere(value_off)[0]
        what = "C" if rows == 1 else f"C[{r}]"
        return (
            f"computes {what} = {float(values[i, r])!r} where c.error gives {float(fn[i, r])!r} "
            f"(at {int(value_off.any(axis=1).sum())} of {poses} poses)"
        )
    if grad_off.any():
        i, r, j = np.argwhere(grad_off)[0]
        return (
            f"computes dC{'' if rows == 1 else f'[{r}]'}/dx[{j}] = {float(g[i, r, j])!r} where the exact "
            f"gradient is {float(ge[i, r, j])!r} (at {int(grad_off.any(axis=(1, 2)).sum())} of {poses} poses)"
        )
    return None


# --------------------------------------------------------------------------- the languages


def run_python(source: str, k: Kernel, x: np.ndarray, p: np.ndarray):
    """The numpy module executed in a namespace of its own, its function called on the batch."""
    namespace: dict = {"__name__": f"constraint_lab_codegen_{k.function}"}
    exec(compile(source, f"<generated numpy module of {k.constraint.name}>", "exec"), namespace)  # noqa: S102
    return namespace[k.function](x, p)


def c_compiler() -> list[str] | None:
    """The C compiler this machine has: ``$CC``, else ``cc``, ``gcc`` or ``clang`` on PATH."""
    if os.environ.get("CC"):
        words = shlex.split(os.environ["CC"])
        if words and shutil.which(words[0]):
            return words
    for name in ("cc", "gcc", "clang"):
        if shutil.which(name):
            return [name]
    return None


def _compile(cc: list[str], source: str, folder: Path) -> tuple[Path, str]:
    """``source`` built as a shared library in ``folder``: its path and the compiler's errors."""
    src, lib = folder / "generated.c", folder / "generated.so"
    src.write_text(source)
    proc = subprocess.run(
        [*cc, "-std=c99", "-shared", "-fPIC", "-o", str(lib), str(src), "-lm"],
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    return lib, "" if proc.returncode == 0 else (proc.stderr or proc.stdout or f"exit status {proc.returncode}")


@functools.lru_cache(maxsize=4)
def _c_toolchain_works(cc: tuple[str, ...]) -> bool:
    """Whether ``cc`` builds a trivial shared library at all (headers and linker present)."""
    with tempfile.TemporaryDirectory(prefix="constraint_lab_cc_") as folder:
        _, errors = _compile(list(cc), "#include <math.h>\ndouble f(double x) { return sqrt(x); }\n", Path(folder))
    return not errors


def run_c(source: str, k: Kernel, x: np.ndarray, p: np.ndarray):
    """The C function compiled into a shared library and called once per pose (ctypes);
    None without a working C compiler (or on a platform without ``-shared -fPIC``)."""
    cc = c_compiler()
    if cc is None or os.name != "posix":
        return None
    with tempfile.TemporaryDirectory(prefix="constraint_lab_cc_") as folder:
        lib_path, errors = _compile(cc, source, Path(folder))
        if errors:
            if not _c_toolchain_works(tuple(cc)):
                return None
            first = next((ln for ln in errors.splitlines() if "error" in ln), errors.splitlines()[0])
            raise GeneratedCodeMismatch(f"does not compile ({' '.join(cc)}: {first.strip()})")
        lib = ctypes.CDLL(str(lib_path))
    fn = getattr(lib, k.function)
    fn.restype = None
    ptr = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [ptr] * 4
    n, rows = len(x), k.constraint.rows_for(k.d)
    values = np.full((n, rows), np.nan)
    grad = np.full((n, rows * k.n_coordinates), np.nan)
    p = p if p.shape[1] else np.zeros((n, 1))  # a valid pointer even with no params
    for i in range(n):
        xi, pi = np.ascontiguousarray(x[i]), np.ascontiguousarray(p[i])
        fn(xi.ctypes.data_as(ptr), pi.ctypes.data_as(ptr), values[i].ctypes.data_as(ptr), grad[i].ctypes.data_as(ptr))
    return values, grad


TRIVIAL_WARP = """
import warp as wp


@wp.kernel
def twice(a: wp.array(dtype=wp.float64)):
    i = wp.tid()
    a[i] = a[i] * wp.float64(2.0)
"""


def _warp():
    try:
        import warp as wp
    except ImportError:
        return None
    return wp


@contextlib.contextmanager
def _quiet_warp(wp):
    """Warp's greeting and module-load lines held back while the check runs (they would land
    in the middle of ``codegen``'s output); the user's own settings restored after."""
    saved = {key: getattr(wp.config, key) for key in ("quiet", "log_level") if hasattr(wp.config, key)}
    wp.config.quiet = True
    if "log_level" in saved and hasattr(wp, "LOG_WARNING"):
        wp.config.log_level = max(saved["log_level"], wp.LOG_WARNING)
    try:
        yield
    finally:
        for key, value in saved.items():
            setattr(wp.config, key, value)


def _launch_module(wp, source: str, stem: str, call: Callable):
    """Import ``source`` as a module of its own (Warp reads a kernel's source from its file)
    and return ``call(module)``."""
    name = f"{stem}_{hashlib.sha256(source.encode()).hexdigest()[:16]}"  # Warp caches by it
    with tempfile.TemporaryDirectory(prefix="constraint_lab_warp_") as folder:
        path = Path(folder) / f"{name}.py"
        path.write_text(source)
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None  # a .py file path always has both
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # Warp resolves a kernel's module by name
        try:
            with _quiet_warp(wp):
                spec.loader.exec_module(module)
                return call(module)
        finally:
            sys.modules.pop(name, None)


@functools.lru_cache(maxsize=1)
def _warp_toolchain_works() -> bool:
    wp = _warp()
    try:
        _launch_module(
            wp, TRIVIAL_WARP, "constraint_lab_warp_probe", lambda m: wp.launch(m.twice, 1, [wp.zeros(1, dtype=float)])
        )
    except Exception:
        return False
    return True


def run_warp(source: str, k: Kernel, x: np.ndarray, p: np.ndarray):
    """The Warp module built and its function launched on Warp's CPU device; None where
    ``warp`` does not import, or cannot build even a trivial kernel here."""
    wp = _warp()
    if wp is None:
        return None
    try:
        return _launch_module(wp, source, "constraint_lab_codegen_check", lambda m: getattr(m, k.function)(x, p, "cpu"))
    except OSError:
        return None  # the kernel cache unwritable, the disk full: not the code's fault
    except Exception as exc:
        if not _warp_toolchain_works():
            return None
        lines = str(exc).strip().splitlines() or [type(exc).__name__]
        raise GeneratedCodeMismatch(f"fails to build or run in Warp ({type(exc).__name__}: {lines[0]})") from None
