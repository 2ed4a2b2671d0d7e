"""Backend-neutral math for writing error functions.

An error function written with plain arithmetic, indexing and these ops runs unchanged on

* **float64** batches ``(..., d)`` -- the fast path the solver uses;
* **complex128** -- complex-step differentiation.  ``norm`` is ``sqrt(dot(a, a))`` (analytic),
  never the complex modulus; ``abs``/``minimum``/``maximum``/``clip``/``where`` choose their
  branch on the real part, which is right away from a kink, and they are *flagged*
  (see :func:`nonanalytic_ops`) so reports can warn;
* **sympy** -- exact gradients: points are object arrays of real symbols;
* **mpmath** -- extended-precision references: points are object arrays of ``mpf``.

Example::

    >>> import numpy as np
    >>> from constraint_lab import ops
    >>> float(ops.norm(np.array([3.0, 4.0])))
    5.0
    >>> import sympy
    >>> x = sympy.Symbol("x", real=True)
    >>> ops.sqrt(x**2 + 1)
    sqrt(x**2 + 1)
"""

from __future__ import annotations

import contextlib
import contextvars
import math
import operator
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

__all__ = [
    "sqrt",
    "sin",
    "cos",
    "tan",
    "asin",
    "acos",
    "atan",
    "atan2",
    "sinh",
    "cosh",
    "tanh",
    "exp",
    "log",
    "abs",
    "minimum",
    "maximum",
    "clip",
    "where",
    "dot",
    "cross",
    "norm",
    "normalize",
    "stack",
    "sum",
    "pi",
    "nonanalytic_ops",
]


class _Pi(float):
    """``pi`` as a float that sympy turns into the exact ``sympy.pi``."""


pi = _Pi(math.pi)


def register_sympy_pi() -> None:
    """Make ``sympify(ops.pi)`` the exact ``sympy.pi``.

    sympify finds float's converter through the MRO before any hook on the instance, so the
    subclass needs a converter of its own.  Called by the tracer (and here, if sympy is
    already loaded): importing sympy at package import would cost every user ~0.3 s.
    """
    from sympy import pi as sympy_pi
    from sympy.core.sympify import converter

    converter[_Pi] = lambda _: sympy_pi


if "sympy" in sys.modules:
    register_sympy_pi()

# --------------------------------------------------------------------------- backends

_REAL, _COMPLEX, _SYMPY, _MPMATH = "real", "complex", "sympy", "mpmath"


def _first_object(x: Any) -> Any:
    """An element of an object array (or the object itself)."""
    if isinstance(x, np.ndarray):
        return x.flat[0] if x.size else None
    return x


def _backend_of(x: Any) -> str:
    if isinstance(x, np.ndarray):
        kind = x.dtype.kind
        if kind == "c":
            return _COMPLEX
        if kind != "O":
            return _REAL
        x = _first_object(x)
    if isinstance(x, (float, int, np.floating, np.integer, np.bool_, bool)):
        return _REAL
    if isinstance(x, (complex, np.complexfloating)):
        return _COMPLEX
    mod = type(x).__module__ or ""
    if mod.startswith("sympy"):
        return _SYMPY
    if mod.startswith("mpmath"):
        return _MPMATH
    return _REAL


def _backend(*xs: Any) -> str:
    """The strongest backend among the arguments (sympy > mpmath > complex > real)."""
    found = {_backend_of(x) for x in xs}
    for b in (_SYMPY, _MPMATH, _COMPLEX):
        if b in found:
            return b
    return _REAL


class TraceArray(np.ndarray):
    """Object array used while tracing with sympy.

    Numpy compares object arrays by calling ``bool()`` on each result, which a sympy
    relational refuses; this subclass keeps comparisons symbolic so ``where(x > 0, ...)``
    traces into a ``Piecewise``.
    """

    def _cmp(self, other, op):
        out = np.frompyfunc(op, 2, 1)(np.asarray(self), other)
        return out.view(TraceArray) if isinstance(out, np.ndarray) else out

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        # numpy turns a Python float operand into float64 before an object loop, which would
        # make ``x - ops.pi`` a 15-digit Float: hand ``ops.pi`` over as an object instead
        args = [
            np.array(x, dtype=object) if isinstance(x, _Pi) else x.view(np.ndarray) if isinstance(x, TraceArray) else x
            for x in inputs
        ]
        if "out" in kwargs:
            kwargs["out"] = tuple(o.view(np.ndarray) if isinstance(o, TraceArray) else o for o in kwargs["out"])
        out = getattr(ufunc, method)(*args, **kwargs)
        if isinstance(out, np.ndarray) and out.dtype.kind == "O":
            return out.view(TraceArray)
        return out

    def __gt__(self, other):
        return self._cmp(other, operator.gt)

    def __ge__(self, other):
        return self._cmp(other, operator.ge)

    def __lt__(self, other):
        return self._cmp(other, operator.lt)

    def __le__(self, other):
        return self._cmp(other, operator.le)


def _unwrap(out: Any) -> Any:
    """0-d object arrays become their element, so sympy/mpmath code sees plain scalars."""
    if isinstance(out, np.ndarray) and out.dtype.kind == "O":
        if out.ndim == 0:
            return out[()]
        return out.view(TraceArray)
    return out


def _elementwise(fn: Callable, nin: int = 1) -> Callable:
    ufunc = np.frompyfunc(fn, nin, 1)

    def apply(*args):
        return _unwrap(ufunc(*args))

    return apply


# --------------------------------------------------------------------------- complex-step flags

_nonanalytic: contextvars.ContextVar[set[str] | None] = contextvars.ContextVar(
    "constraint_lab_nonanalytic", default=None
)


@contextlib.contextmanager
def nonanalytic_ops() -> Iterator[set[str]]:
    """Collect the names of piecewise ops used on complex input inside the block.

    >>> import numpy as np
    >>> from constraint_lab import ops
    >>> with ops.nonanalytic_ops() as used:
    ...     _ = ops.sqrt(np.array([1 + 1e-20j]))
    >>> used
    set()
    >>> with ops.nonanalytic_ops() as used:
    ...     _ = ops.abs(np.array([1 + 1e-20j]))
    >>> sorted(used)
    ['abs']
    """
    used: set[str] = set()
    token = _nonanalytic.set(used)
    try:
        yield used
    finally:
        _nonanalytic.reset(token)


def _flag(name: str) -> None:
    used = _nonanalytic.get()
    if used is not None:
        used.add(name)


# --------------------------------------------------------------------------- unary functions


def _unary(name: str, np_fn: Callable, sympy_name: str, mpmath_name: str) -> Callable:
    def op(x):
        b = _backend(x)
        if b == _SYMPY:
            import sympy

            return _elementwise(getattr(sympy, sympy_name))(x)
        if b == _MPMATH:
            import mpmath

            return _elementwise(getattr(mpmath, mpmath_name))(x)
        return np_fn(x)

    op.__name__ = name
    op.__qualname__ = name
    op.__doc__ = f"``{name}(x)``, elementwise on every backend."
    return op


sqrt = _unary("sqrt", np.sqrt, "sqrt", "sqrt")
sin = _unary("sin", np.sin, "sin", "sin")
cos = _unary("cos", np.cos, "cos", "cos")
tan = _unary("tan", np.tan, "tan", "tan")
asin = _unary("asin", np.arcsin, "asin", "asin")
acos = _unary("acos", np.arccos, "acos", "acos")
atan = _unary("atan", np.arctan, "atan", "atan")
sinh = _unary("sinh", np.sinh, "sinh", "sinh")
cosh = _unary("cosh", np.cosh, "cosh", "cosh")
tanh = _unary("tanh", np.tanh, "tanh", "tanh")
exp = _unary("exp", np.exp, "exp", "exp")
log = _unary("log", np.log, "log", "log")

_builtin_abs = abs


def abs(x):  # noqa: A001 - the name users expect
    """``|x|``.  Under complex step: ``x * sign(Re x)``, analytic on each side of 0 (flagged)."""
    b = _backend(x)
    if b == _SYMPY:
        import sympy

        return _elementwise(sympy.Abs)(x)
    if b == _MPMATH:
        return _elementwise(_builtin_abs)(x)
    if b == _COMPLEX:
        _flag("abs")
        x = np.asanyarray(x)
        return np.where(x.real < 0, -x, x)
    return np.abs(x)


def atan2(y, x):
    """``atan2(y, x)`` on every backend.

    Numpy has no complex ``arctan2``; under complex step the value is the real atan2 and the
    imaginary part carries the exact first derivative ``(x dy - y dx) / (x^2 + y^2)``.
    """
    b = _backend(y, x)
    if b == _SYMPY:
        import sympy

        return _elementwise(sympy.atan2, 2)(y, x)
    if b == _MPMATH:
        import mpmath

        return _elementwise(mpmath.atan2, 2)(y, x)
    if b == _COMPLEX:
        y = np.asarray(y, dtype=complex)
        x = np.asarray(x, dtype=complex)
        yr, yi, xr, xi = y.real, y.imag, x.real, x.imag
        with np.errstate(divide="ignore", invalid="ignore"):
            im = (xr * yi - yr * xi) / (xr * xr + yr * yr)
        return np.arctan2(yr, xr) + 1j * im
    return np.arctan2(y, x)


def _select(name: str, np_fn: Callable, sympy_name: str, py_fn: Callable) -> Callable:
    def op(a, b):
        be = _backend(a, b)
        if be == _SYMPY:
            import sympy

            return _elementwise(getattr(sympy, sympy_name), 2)(a, b)
        if be == _MPMATH:
            return _elementwise(py_fn, 2)(a, b)
        if be == _COMPLEX:
            _flag(name)  # numpy orders complex numbers by real part first: the right branch
        return np_fn(a, b)

    op.__name__ = name
    op.__qualname__ = name
    op.__doc__ = f"Elementwise ``{name}(a, b)``; piecewise, so flagged under complex step."
    return op


minimum = _select("minimum", np.minimum, "Min", min)
maximum = _select("maximum", np.maximum, "Max", max)


def clip(x, lo, hi):
    """``minimum(maximum(x, lo), hi)``."""
    return minimum(maximum(x, lo), hi)


def where(cond, a, b):
    """``a`` where ``cond`` holds, else ``b``; a sympy ``Piecewise`` when traced."""
    be = _backend(cond, a, b)
    if be == _SYMPY:
        import sympy

        def pick(c, x, y):
            if c is True or c is sympy.true:
                return x
            if c is False or c is sympy.false:
                return y
            return sympy.Piecewise((x, c), (y, True))

        return _elementwise(pick, 3)(cond, a, b)
    if be == _MPMATH:
        return _elementwise(lambda c, x, y: x if c else y, 3)(cond, a, b)
    if be == _COMPLEX:
        _flag("where")
    return np.where(cond, a, b)


# --------------------------------------------------------------------------- vectors


def sum(x, axis: int = -1):  # noqa: A001
    """Sum over the last axis (the components of a point)."""
    out = np.sum(np.asanyarray(x), axis=axis)
    return _unwrap(out) if isinstance(out, np.ndarray) else out


def dot(a, b):
    """Dot product over the last axis: ``(..., d), (..., d) -> (...)``."""
    a = np.asanyarray(a)
    b = np.asanyarray(b)
    if a.dtype.kind in "fc" and b.dtype.kind in "fc" and a.ndim and b.ndim:
        d = a.shape[-1]
        if 1 <= d <= 3 and b.shape[-1] == d:
            # Points are 2D or 3D: summing the components explicitly runs along the long
            # batch axis, much faster than einsum's tiny inner loop on the solver's
            # finite-difference stacks (docs/performance.md).
            out = a[..., 0] * b[..., 0]
            for i in range(1, d):
                out += a[..., i] * b[..., i]
            return out
        # einsum avoids numpy's slow reduction over a short inner axis
        return np.einsum("...i,...i->...", a, b)
    return sum(a * b)


def stack(xs: Sequence[Any], axis: int = -1):
    """Stack values along a new axis (default last), broadcasting them first."""
    arrays = [np.asanyarray(x) for x in xs]
    obj = any(a.dtype.kind == "O" for a in arrays)
    if obj:
        arrays = [a.astype(object) for a in arrays]
    out = np.stack(np.broadcast_arrays(*arrays, subok=True), axis=axis)
    return out.view(TraceArray) if obj else out


def cross(a, b):
    """Cross product: 2D gives the scalar ``a0*b1 - a1*b0``; 3D the vector."""
    a = np.asanyarray(a)
    b = np.asanyarray(b)
    d = a.shape[-1]
    if d == 2:
        return _unwrap(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])
    if d == 3:
        return stack(
            [
                a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
            ]
        )
    raise ValueError(f"cross needs 2D or 3D vectors, got dimension {d}")


def norm(a):
    """Euclidean length over the last axis, ``sqrt(dot(a, a))`` -- analytic under complex step."""
    return sqrt(dot(a, a))


def normalize(a):
    """``a / norm(a)`` over the last axis."""
    a = np.asanyarray(a)
    n = np.asanyarray(norm(a))
    return _unwrap(a / n[..., None])
