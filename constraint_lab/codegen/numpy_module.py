"""A self-contained numpy module: ``def NAME(x, p): return c, grad``.

Same layout as the C function, vectorized over leading axes: ``x`` is ``(..., arity*d)``,
``p`` is ``(..., n_params)`` (broadcast against ``x``), ``c`` comes back ``(..., rows)`` and
``grad`` ``(..., rows*arity*d)``.  The only import is numpy.  sympy's :class:`NumPyPrinter`
does the arithmetic; this printer writes ``Piecewise`` as nested ``numpy.where`` and
``Min``/``Max`` as nested ``numpy.minimum``/``maximum`` (the stock printer needs
``functools`` and ``select``), and floats with all their digits.

``numpy.where`` evaluates both branches, so a branch that is invalid where it is not taken
(``where(x > 0, sqrt(x), 0)``) computes a NaN that is then discarded; the floating-point
warnings are silenced for that reason.  A NaN that is *returned* comes from the inputs.
"""

from __future__ import annotations

import builtins
import keyword

from sympy.printing.numpy import NumPyPrinter

from .check import checked, run_python
from .printing import KernelPrinting
from .program import Kernel, default_function, header_lines, make_kernel, plural

LANGUAGE = "numpy"

# names the module's own code uses, besides Python's keywords and builtins (the printer may
# call abs; a param or function named like a builtin would shadow it)
LAYOUT_NAMES = frozenset({"x", "p", "c", "grad", "numpy", "shape"})

RESERVED = frozenset(keyword.kwlist) | frozenset(keyword.softkwlist) | frozenset(dir(builtins)) | LAYOUT_NAMES


class _Printer(KernelPrinting, NumPyPrinter):
    """NumPyPrinter with kernel identifiers and no imports beyond numpy."""

    LANGUAGE = LANGUAGE
    NO_BRANCH = "numpy.nan"

    def __init__(self, names: dict, constraint: str):
        super().__init__(names, constraint, {"fully_qualified_modules": True})

    def select(self, cond, value, otherwise):
        return f"numpy.where({cond}, {value}, {otherwise})"

    def _nested(self, fn: str, args) -> str:
        args = [self._print(a) for a in args]
        out = args[-1]
        for a in reversed(args[:-1]):
            out = f"numpy.{fn}({a}, {out})"
        return out

    def _print_And(self, expr):  # the stock logical_and.reduce((a, b)) breaks on ragged shapes
        return self._nested("logical_and", expr.args)

    def _print_Or(self, expr):
        return self._nested("logical_or", expr.args)

    def _print_Min(self, expr):
        return self._nested("minimum", expr.args)

    def _print_Max(self, expr):
        return self._nested("maximum", expr.args)

    def _print_Heaviside(self, expr):
        h0 = self._print(expr.args[1]) if len(expr.args) > 1 else "0.5"
        return f"numpy.heaviside({self._print(expr.args[0])}, {h0})"


def argument_lines(k: Kernel) -> list[str]:
    """The generated function's first lines: ``x`` and ``p`` as float64 arrays, each checked
    to end in its layout's length (one sentence naming the function otherwise), and ``shape``,
    their broadcast leading axes.  Shared by the numpy and Warp modules."""
    c, f = k.constraint, k.function
    n, n_params = k.n_coordinates, k.n_params
    lines = ["    x = numpy.asarray(x, dtype=numpy.float64)"]
    if n_params:
        lines.append("    p = numpy.asarray(p, dtype=numpy.float64)")
    else:
        lines.append("    p = numpy.zeros((0,)) if p is None else numpy.asarray(p, dtype=numpy.float64)")
    for array, size, what in (
        ("x", n, f"{plural(c.arity, 'point')} in {k.d}D"),
        ("p", n_params, f"the params of {c.name!r}"),
    ):
        message = repr(f"{f}: {array} must be shaped (..., {size}) ({what}), got ")
        lines.append(f"    if {array}.ndim == 0 or {array}.shape[-1] != {size}:")
        lines.append(f"        raise ValueError({message} + str({array}.shape))")
    lines.append("    shape = numpy.broadcast_shapes(x.shape[:-1], p.shape[:-1])")
    return lines


def render(k: Kernel) -> str:
    """Source of the numpy module of a kernel."""
    pr = _Printer(k.names, k.constraint.name)
    c = k.constraint
    n, n_params, rows = k.n_coordinates, k.n_params, c.rows_for(k.d)
    code = pr.code

    def span(array, start, stop):
        return f"{array}[..., {start}]" if stop is None else f"{array}[..., {start}:{stop}]"

    f = k.function
    lines = ["# " + line if line else "#" for line in header_lines(k, span)]
    lines += ["", "import numpy", "", ""]
    lines.append(f"def {f}(x, p{'=None' if not n_params else ''}):")
    lines.append(
        "    "
        + repr(
            f"C and dC/dx of {c.name!r} in {k.d}D: x (..., {n}), p (..., "
            f"{n_params}) -> c (..., {rows}), grad (..., {rows * n})."
        )
    )
    lines += argument_lines(k)
    for inp in k.inputs:
        lines.append(f"    {k.names[inp.symbol]} = {inp.array}[..., {inp.index}]")
    lines.append(f"    c = numpy.empty(shape + ({rows},))")
    lines.append(f"    grad = numpy.empty(shape + ({rows * n},))")
    lines.append('    with numpy.errstate(all="ignore"):  # untaken where() branches')
    lines += k.statements(
        code,
        lambda name, text, is_condition: f"        {name} = {text}",
        lambda array, j, text: f"        {array}[..., {j}] = {text}",
    )
    lines.append("    return c, grad")
    return "\n".join(lines) + "\n"


def generate(c, d: int | None = None, function: str | None = None) -> str:
    """numpy module source of ``c`` in ``d`` dims (see :func:`constraint_lab.codegen.generate`)."""
    k = make_kernel(c, d, function, LANGUAGE, RESERVED, ascii_only=False)
    return checked(k, render(k), LANGUAGE, run_python)


def function_name(name: str) -> str:
    """The function a constraint named ``name`` generates by default."""
    return default_function(name, RESERVED, ascii_only=False)
