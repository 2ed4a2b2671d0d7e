"""What the C99 and numpy printers share: kernel identifiers, exact floats, one-line
``Piecewise`` and one error for anything the language lacks."""

from __future__ import annotations

import sympy
from sympy.printing.codeprinter import PrintMethodNotImplementedError

from .kernel import CodegenError


class KernelPrinting:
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
            raise CodegenError(self._constraint, self.LANGUAGE,
                               f"the traced expression uses {what}, which {self.LANGUAGE} has "
                               "no equivalent for") from None

    def select(self, cond: str, value: str, otherwise: str) -> str:
        raise NotImplementedError

    def _print_Symbol(self, expr):
        return self._names[expr]

    _print_Dummy = _print_Symbol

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
