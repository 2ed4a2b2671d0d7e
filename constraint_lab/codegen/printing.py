"""What the C99 and numpy printers share: kernel identifiers, exact floats, one-line
``Piecewise`` and one error for anything the language lacks; and the pairwise sums the Warp
backend's generated kernels write (:func:`tree_sum`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import sympy
from sympy.printing.codeprinter import PrintMethodNotImplementedError
from sympy.printing.precedence import PRECEDENCE

from .program import CodegenError

if TYPE_CHECKING:  # the printers mix this into a sympy CodePrinter (untyped: Any to mypy)
    from sympy.printing.codeprinter import CodePrinter as _Printer
else:
    _Printer = object


class KernelPrinting(_Printer):
    """Mixin for a sympy code printer that prints one kernel.

    A subclass sets ``LANGUAGE``, ``NO_BRANCH`` (the value when no ``Piecewise`` condition
    holds) and ``select(cond, value, otherwise)``.
    """

    LANGUAGE = ""
    NO_BRANCH = ""

    def __init__(self, names: dict, constraint: str, settings: dict | None = None):
        super().__init__({"strict": True, **(settings or {})})
        self._names = names
        self._constraint = constraint

    def code(self, expr: sympy.Expr) -> str:
        """``expr`` in the language, or :class:`CodegenError` naming what it cannot say."""
        try:
            return self.doprint(expr)
        except PrintMethodNotImplementedError as exc:
            what = str(exc).splitlines()[0].split(":")[-1].strip() or type(expr).__name__
            raise CodegenError(
                self._constraint,
                self.LANGUAGE,
                f"the traced expression uses {what}, which {self.LANGUAGE} has no equivalent for",
            ) from None

    def select(self, cond: str, value: str, otherwise: str) -> str:
        raise NotImplementedError

    def _print_Symbol(self, expr):
        return self._names[expr]

    _print_Dummy = _print_Symbol

    def _print_Add(self, expr, order=None):
        # b - a, as the error function wrote it, not sympy's sorted -a + b: the program's
        # coordinate differences read like the source
        terms = expr.as_ordered_terms()
        if len(terms) == 2 and terms[0].could_extract_minus_sign() and not terms[1].could_extract_minus_sign():
            first = -terms[0]
            if first.is_Atom and terms[1].is_Atom:
                return f"{self._print(terms[1])} - {self._print(first)}"
        return super()._print_Add(expr, order=order)

    def _print_Float(self, expr):
        return repr(float(expr))  # shortest text that rounds back to the same double

    def _print_Piecewise(self, expr):
        pieces = []
        out = self.NO_BRANCH  # no branch holds: say so rather than pick one
        for value, cond in expr.args:
            if cond == sympy.true:
                out = self._print(value)
                break
            pieces.append((self._print(cond), self._print(value)))
        for cond, value in reversed(pieces):
            out = self.select(cond, value, out)
        return out

    def _print_DiracDelta(self, expr):
        return "0.0"  # the derivative of a step, away from the step


MAX_EXPANDED_POWER = 4  # x**n with |n| <= 4 becomes multiplications
_ATOM = PRECEDENCE["Mul"] + 1  # parenthesize a power's base unless it is an atom or call


class ExpandedPowers(_Printer):
    """Mixin for the C-like printers (C99, Warp): small integer and half-integer powers as
    multiplications and square roots -- exact where ``pow`` may not be inlined, and much
    faster.  A subclass names its ``ONE`` literal and its ``SQRT``, ``CBRT``, ``POW``."""

    ONE, SQRT, CBRT, POW = "1.0", "sqrt", "cbrt", "pow"

    def _print_Pow(self, expr, rational=False):
        base, e = expr.base, expr.exp
        if e.is_Float and abs(float(e)) <= 8 and float(e) * 2 == int(float(e) * 2):  # x**1.5
            e = sympy.Rational(int(float(e) * 2), 2)
        one = self.ONE
        if e.is_Integer and 2 <= abs(int(e)) <= MAX_EXPANDED_POWER:
            b = self.parenthesize(base, _ATOM)
            prod = "*".join([b] * abs(int(e)))
            return f"({prod})" if e > 0 else f"({one}/({prod}))"
        if e == -1:
            return f"({one}/{self.parenthesize(base, _ATOM)})"
        if e.is_Rational and e.q == 2 and abs(e.p) <= 2 * MAX_EXPANDED_POWER - 1:
            root = f"{self.SQRT}({self._print(base)})"
            whole = abs(int(e.p)) // 2
            if whole:
                b = self.parenthesize(base, _ATOM)
                root = f"({'*'.join([b] * whole)}*{root})"
            return root if e > 0 else f"({one}/{root})"
        if e == sympy.Rational(1, 3):
            return f"{self.CBRT}({self._print(base)})"
        return f"{self.POW}({self._print(base)}, {self._print(e)})"


def tree_sum(terms: list[str]) -> str:
    """``terms`` summed pairwise, as one expression.

    A kernel's instances are independent, so the CPU overlaps several of them; how many is
    bounded by the longest dependency chain of one.  A running sum over the ``arity*d``
    coordinates is such a chain (one add latency per term); the pairwise sum is log2 of it
    (docs/performance.md, Warp section; the Warp backend's scalar kernels and its lanes both
    sum this way).  The rounding differs from numpy's left-to-right sum by a few ulps, far
    inside the backends' 1e-9 agreement."""
    while len(terms) > 1:
        terms = [f"({terms[k]} + {terms[k + 1]})" if k + 1 < len(terms) else terms[k] for k in range(0, len(terms), 2)]
    return terms[0]
