"""NVIDIA Warp source: ``@wp.func``s of the exact ``C`` and ``dC/dx``, and ``NAME(x, p)``.

The generated module imports only ``warp`` and ``numpy``.  It holds, for a function name ``f``:

* ``f_x``, ``f_p``, ``f_c``, ``f_grad``: the float64 vector types of the flat layout
  (``arity*d`` coordinates, the params -- at least one slot, so a constraint without params
  still has a type --, ``rows`` values, ``rows*arity*d`` partials);
* ``@wp.func f_value(x, p) -> f_c``, ``f_gradient(x, p) -> f_grad`` and
  ``f_value_and_gradient(x, p) -> (f_c, f_grad)`` to call from the user's own Warp kernels
  (how a prototyped constraint ships into a Warp or Newton engine);
* ``f(x, p=None, device=None) -> (c, grad)``: numpy in, numpy out, vectorized over leading axes
  exactly like ``--lang python`` (one launch of a kernel over the flattened batch).

Everything is float64: a Python float literal is float32 inside a Warp kernel, so every
constant is written ``wp.float64(...)`` with all its digits.  The constraint solver's Warp
backend builds its kernels from the same functions (:func:`function_source`).
"""

from __future__ import annotations

import builtins
import keyword

from sympy.printing.pycode import PythonCodePrinter

from .check import checked, run_warp
from .numpy_module import argument_lines
from .printing import ExpandedPowers, KernelPrinting
from .program import Kernel, default_function, header_lines, make_kernel, plural

LANGUAGE = "Warp"

# Names the generated module uses itself, besides Python's keywords and builtins.
LAYOUT_NAMES = frozenset({"x", "p", "c", "grad", "wp", "warp", "numpy", "shape", "i", "n", "device", "cv", "gv"})
RESERVED = frozenset(keyword.kwlist) | frozenset(keyword.softkwlist) | frozenset(dir(builtins)) | LAYOUT_NAMES
SUFFIXES = ("_x", "_p", "_c", "_grad", "_value", "_gradient", "_value_and_gradient", "_kernel")
"""The generated function name ``f`` also defines ``f`` + each of these."""

_FUNCTIONS = {
    name: f"wp.{name}"
    for name in (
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
        "floor",
        "sqrt",
        "cbrt",
    )
}
_FUNCTIONS.update({"Abs": "wp.abs", "ceiling": "wp.ceil", "log2": "wp.log2", "log10": "wp.log10"})


def f64(value: float) -> str:
    """A float64 constant: shortest repr that rounds back to the same double."""
    return f"wp.float64({float(value)!r})"


class _Printer(ExpandedPowers, KernelPrinting, PythonCodePrinter):
    """Python syntax, Warp's builtins, float64 constants; powers as in C."""

    LANGUAGE = LANGUAGE
    NO_BRANCH = "(wp.float64(0.0) / wp.float64(0.0))"  # NaN: no Piecewise condition held
    _kf = _FUNCTIONS
    ONE, SQRT, CBRT, POW = "wp.float64(1.0)", "wp.sqrt", "wp.cbrt", "wp.pow"

    def __init__(self, names: dict, constraint: str):
        super().__init__(names, constraint, {"fully_qualified_modules": True})

    def select(self, cond, value, otherwise):
        return f"wp.where({cond}, {value}, {otherwise})"

    # --- numbers: all float64
    def _print_Integer(self, expr):
        return f64(int(expr))

    _print_Zero = _print_One = _print_NegativeOne = _print_Integer

    def _print_Rational(self, expr):
        return f64(expr)

    _print_Half = _print_Rational

    def _print_Float(self, expr):
        return f64(expr)

    def _print_NumberSymbol(self, expr):
        return f64(expr)

    _print_Pi = _print_Exp1 = _print_GoldenRatio = _print_EulerGamma = _print_NumberSymbol
    _print_Catalan = _print_TribonacciConstant = _print_NumberSymbol

    def _print_BooleanTrue(self, expr):
        return "True"

    def _print_BooleanFalse(self, expr):
        return "False"

    def _print_DiracDelta(self, expr):
        return f64(0.0)  # the derivative of a step, away from the step

    # --- functions Warp spells differently or lacks
    def _nested(self, fn: str, args) -> str:
        args = [self._print(a) for a in args]
        out = args[-1]
        for a in reversed(args[:-1]):
            out = f"{fn}({a}, {out})"
        return out

    def _print_Min(self, expr):
        return self._nested("wp.min", expr.args)

    def _print_Max(self, expr):
        return self._nested("wp.max", expr.args)

    def _print_sign(self, expr):
        # sign(0) = 0 and sign(NaN) = NaN: both are the argument itself
        u = self._print(expr.args[0])
        return f"wp.where({u} > {f64(0)}, {f64(1)}, wp.where({u} < {f64(0)}, {f64(-1)}, {u}))"

    def _print_Heaviside(self, expr):
        # H(0) = H0 (sympy's default 1/2); H0 + u is H0 at u = +-0 and NaN at u = NaN
        u = self._print(expr.args[0])
        h0 = self._print(expr.args[1]) if len(expr.args) > 1 else f64(0.5)
        return f"wp.where({u} > {f64(0)}, {f64(1)}, wp.where({u} < {f64(0)}, {f64(0)}, {h0} + {u}))"


def needed_temporaries(k: Kernel, outputs) -> list:
    """The temporaries ``outputs`` depend on, in program order."""
    need = set().union(set(), *(e.free_symbols for e in outputs))
    keep = []
    for sym, e in reversed(k.program.temps):
        if sym in need:
            keep.append((sym, e))
            need |= e.free_symbols
    return keep[::-1]


def function_parts(k: Kernel, outputs) -> tuple[list, list]:
    """What a function computing ``outputs`` reads and computes: the inputs it uses, then its
    temporaries ``(symbol, expr)``, in program order (also the Warp backend's CPU lanes)."""
    temps = needed_temporaries(k, outputs)
    used = set().union(set(), *(e.free_symbols for e in outputs), *(e.free_symbols for _, e in temps))
    return [inp for inp in k.program.inputs if inp.symbol in used], temps


def _body(k: Kernel, pr: _Printer, outputs, indent: str) -> list[str]:
    """Reads of the inputs used, then the temporaries, of a function computing ``outputs``."""
    inputs, temps = function_parts(k, outputs)
    lines = [f"{indent}{k.names[inp.symbol]} = {inp.array}[{inp.index}]" for inp in inputs]
    lines += [f"{indent}{k.names[sym]} = {pr.code(e)}" for sym, e in temps]
    return lines


def expression_printer(k: Kernel) -> _Printer:
    """The printer of ``k``'s expressions as Warp text (``.code(expr)``); the Warp backend's
    CPU lanes translate the functions it prints (solver/warp/translate.py)."""
    return _Printer(k.names, k.constraint.name)


def function_source(k: Kernel) -> str:
    """The vector types and the three ``@wp.func``s of a kernel (no imports, no header).

    Deterministic: the same constraint and dimension always give the same text, which is
    what lets Warp's on-disk kernel cache serve later processes.
    """
    pr = expression_printer(k)
    f = k.function
    rows, n, n_params = k.constraint.rows_for(k.d), k.n_coordinates, k.n_params
    prog = k.program
    out = [
        f"{f}_x = wp.types.vector(length={n}, dtype=wp.float64)",
        f"{f}_p = wp.types.vector(length={max(n_params, 1)}, dtype=wp.float64)"
        + ("  # no params: one unused slot" if not n_params else ""),
        f"{f}_c = wp.types.vector(length={rows}, dtype=wp.float64)",
        f"{f}_grad = wp.types.vector(length={rows * n}, dtype=wp.float64)",
        "",
    ]

    def func(name, doc, outputs, result):
        out.extend(["", "@wp.func", f"def {name}(x: {f}_x, p: {f}_p):", f"    {doc!r}"])
        out.extend(_body(k, pr, outputs, "    "))
        out.append(f"    return {result}")
        out.append("")

    def vector(type_name, exprs):
        return f"{type_name}(" + ", ".join(pr.code(e) for e in exprs) + ")"

    values, gradient = list(prog.values), list(prog.gradient)
    func(
        f"{f}_value",
        f"C of {k.constraint.name!r} in {k.d}D: {plural(rows, 'value')}.",
        values,
        vector(f"{f}_c", values),
    )
    func(
        f"{f}_gradient",
        f"dC/dx of {k.constraint.name!r} in {k.d}D, row-major ({plural(rows * n, 'partial')}).",
        gradient,
        vector(f"{f}_grad", gradient),
    )
    func(
        f"{f}_value_and_gradient",
        f"(C, dC/dx) of {k.constraint.name!r} in {k.d}D, sharing their subexpressions.",
        values + gradient,
        vector(f"{f}_c", values) + ", " + vector(f"{f}_grad", gradient),
    )
    return "\n".join(out)


def trace_module(k: Kernel) -> str:
    """A module of its own holding only :func:`function_source` (the types and the three
    ``@wp.func`` s): what the solver's Warp backend loads, from a file, for its kernels."""
    c = k.constraint
    return "\n".join(
        [
            f'"""Generated by constraint_lab: the traced error function of {c.name!r} in {k.d}D; do not edit."""',
            "",
            "import warp as wp",
            "",
            function_source(k),
            "",
        ]
    )


def render(k: Kernel) -> str:
    """Source of the standalone Warp module of a kernel."""
    c, f = k.constraint, k.function
    n, n_params, rows = k.n_coordinates, k.n_params, c.rows_for(k.d)

    def span(array, start, stop):
        return f"{array}[{start}]" if stop is None else f"{array}[{start}:{stop}]"

    lines = ["# " + line if line else "#" for line in header_lines(k, span)]
    lines += [
        "#",
        f"# Warp: @wp.func {f}_value(x: {f}_x, p: {f}_p) -> {f}_c, {f}_gradient(x, p) -> {f}_grad",
        f"# and {f}_value_and_gradient(x, p) -> ({f}_c, {f}_grad) for your own kernels (float64",
        f"# vectors in the layout above); numpy: {f}(x, p=None, device=None) -> (c, grad) over leading axes.",
        "",
        "import numpy",
        "import warp as wp",
        "",
        "",
        function_source(k),
        "",
        "@wp.kernel",
        f"def {f}_kernel(x: wp.array(dtype={f}_x), p: wp.array(dtype={f}_p), "
        f"c: wp.array(dtype={f}_c), grad: wp.array(dtype={f}_grad)):",
        "    i = wp.tid()",
        f"    cv, gv = {f}_value_and_gradient(x[i], p[i])",
        "    c[i] = cv",
        "    grad[i] = gv",
        "",
        "",
        f"def {f}(x, p{'=None' if not n_params else ''}, device=None):",
        "    "
        + repr(
            f"C and dC/dx of {c.name!r} in {k.d}D on a Warp device: x (..., {n}), p "
            f"(..., {n_params}) -> c (..., {rows}), grad (..., {rows * n})."
        ),
    ]
    lines += argument_lines(k)
    lines += [
        "    n = int(numpy.prod(shape, dtype=numpy.int64))",
        f"    xs = numpy.ascontiguousarray(numpy.broadcast_to(x, shape + ({n},)).reshape(n, {n}))",
    ]
    if n_params:
        lines.append(
            f"    ps = numpy.ascontiguousarray(numpy.broadcast_to(p, shape + ({n_params},)).reshape(n, {n_params}))"
        )
    else:
        lines.append("    ps = numpy.zeros((n, 1))  # the unused slot")
    lines += [
        f"    c = wp.empty(n, dtype={f}_c, device=device)",
        f"    grad = wp.empty(n, dtype={f}_grad, device=device)",
        "    if n:",
        f"        wp.launch({f}_kernel, dim=n, inputs=[wp.array(xs, dtype={f}_x, device=device), "
        f"wp.array(ps, dtype={f}_p, device=device), c, grad], device=device)",
        f"    return c.numpy().reshape(shape + ({rows},)), grad.numpy().reshape(shape + ({rows * n},))",
    ]
    return "\n".join(lines) + "\n"


def make(c, d: int | None = None, function: str | None = None) -> Kernel:
    """The kernel of ``c`` with Warp identifiers (every derived name reserved too)."""
    k = make_kernel(c, d, function, LANGUAGE, RESERVED, ascii_only=True)
    derived = {k.function + s for s in SUFFIXES}
    if derived & set(k.names.values()):
        # an input named like a derived name (f_x): rebuild with those reserved
        k = make_kernel(
            c, d, k.function if function is None else function, LANGUAGE, RESERVED | derived, ascii_only=True
        )
    return k


def generate(c, d: int | None = None, function: str | None = None) -> str:
    """Warp module source of ``c`` in ``d`` dims (see :func:`constraint_lab.codegen.generate`),
    built and run on Warp's CPU device before it is returned where ``warp`` imports
    (:mod:`.check`)."""
    k = make(c, d, function)
    return checked(k, render(k), LANGUAGE, run_warp)


def function_name(name: str) -> str:
    """The function a constraint named ``name`` generates by default."""
    return default_function(name, RESERVED, ascii_only=True)
