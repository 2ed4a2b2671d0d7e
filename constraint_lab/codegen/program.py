"""A traced constraint made ready to print: inputs, shared temporaries, outputs and names.

Every printer (C99, numpy and Warp: :data:`constraint_lab.codegen.LANGUAGES`) emits the same
straight-line program, built here once per constraint and dimension:

1. ``C`` and its Jacobian come from the tracer (:func:`constraint_lab.gradients.symbolic.traced`,
   what ``c.symbolic(d)`` returns);
2. :func:`sympy.cse` factors the common subexpressions of all ``rows + rows*arity*d`` outputs
   -- a constraint's gradient repeats its normals and lengths many times over; the outputs
   are written in the coordinate differences ``b - a`` of the trace, which become the first
   temporaries (exact far from the origin: nothing is expanded into ``b/6 - a/6``);
3. the argument of every ``sign``/``Heaviside`` becomes a temporary of its own, so a printer
   can spell the step out (C has neither function) without repeating a long expression;
4. every symbol gets an identifier that is valid in the target language and collides with no
   keyword, library function or name the printer itself uses (``x``, ``p``, ``c``, ``grad``).

The layout is fixed by the contract: ``x`` holds ``arity*d`` coordinates point after point,
``p`` the params in declared order (vector and matrix params flattened row-major), ``c`` the
``rows`` values and ``grad`` the ``rows*arity*d`` partial derivatives, row-major.
"""

from __future__ import annotations

import functools
import re
import textwrap
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import sympy

from ..errors import ConstraintError, NotTraceable
from ..gradients.symbolic import AXES, traced
from ..text import printable
from ..validation import is_integer
from ..version import __version__

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint

EXPRESSION_IN_HEADER = 400  # the traced C goes into the header comment up to this length
HEADER_WIDTH = 92


class CodegenError(NotTraceable):
    """The traced expression uses something the target language cannot express.

    A subclass of :class:`constraint_lab.NotTraceable`: to the caller both mean "no exact
    source for this constraint"; the message says which language and why.
    """

    def __init__(self, constraint: str, language: str, reason: str):
        super().__init__(constraint, reason)
        self.args = (f"constraint '{constraint}' cannot be written as {language}: {reason}",)
        self.language = language


@dataclass(frozen=True)
class Input:
    """One scalar the generated function reads: ``symbol`` is ``array[index]``."""

    symbol: sympy.Symbol
    array: str  # "x" or "p"
    index: int


@dataclass(frozen=True)
class Program:
    """The language-neutral program of one constraint in one dimension (shared, cached)."""

    inputs: tuple[Input, ...]
    temps: tuple[tuple[sympy.Symbol, sympy.Expr], ...]
    values: tuple[sympy.Expr, ...]
    gradient: tuple[sympy.Expr, ...]
    expr: sympy.Matrix


@dataclass(frozen=True)
class Kernel:
    """A :class:`Program` plus the identifiers of one language; what a printer consumes."""

    constraint: "Constraint"
    d: int
    function: str
    program: Program
    names: dict  # sympy.Symbol -> identifier

    @property
    def inputs(self) -> list[Input]:
        """The inputs the program actually reads (an unused one would draw a warning)."""
        used = set().union(*(e.free_symbols for e in self._all_exprs()))
        return [i for i in self.program.inputs if i.symbol in used]

    def _all_exprs(self) -> Iterable[sympy.Expr]:
        yield from (e for _, e in self.program.temps)
        yield from self.program.values
        yield from self.program.gradient

    def statements(self, code, temp, output) -> list[str]:
        """The program body in order: ``temp(name, text, is_condition)`` writes a temporary
        (a condition when CSE shared a ``where`` test), ``output(array, index, text)`` a store
        into ``c`` or ``grad``; ``code`` prints an expression."""
        prog = self.program
        return (
            [temp(self.names[sym], code(e), _is_condition(e)) for sym, e in prog.temps]
            + [output("c", r, code(e)) for r, e in enumerate(prog.values)]
            + [output("grad", j, code(e)) for j, e in enumerate(prog.gradient)]
        )

    @property
    def n_coordinates(self) -> int:
        return self.constraint.arity * self.d

    @property
    def n_params(self) -> int:
        return sum(1 for i in self.program.inputs if i.array == "p")


# --------------------------------------------------------------------------- the program


@functools.lru_cache(maxsize=64)
def program(c: "Constraint", d: int) -> Program:
    """Trace ``c`` in ``d`` dimensions and factor it (raises :class:`NotTraceable`: the tracer
    turns sympy's own failures, past tracing, into one too)."""
    s = traced(c, d)
    inputs = [Input(sym, "x", k) for k, sym in enumerate(s.coordinates)]
    inputs += [Input(sym, "p", k) for k, sym in enumerate(s.param_args)]
    # Factored in coordinate differences (see gradients/symbolic.py): the program first takes
    # db = b - a for every point after the first, then works on those, so the generated code
    # is as exact a million units from the origin as at it.
    outputs = list(s.expr_in_differences) + list(s.jacobian_in_differences)
    # Plain symbols, not Dummy: terms print in sort order, and a Dummy sorts by a global
    # counter, which would make the source depend on what ran before.
    prefix = "_t"
    while any(inp.symbol.name.startswith(prefix) for inp in inputs):
        prefix += "_"
    temp_symbols = sympy.numbered_symbols(prefix, real=True)
    temps, reduced = sympy.cse(outputs, symbols=temp_symbols, order="none")
    used = set().union(*(e.free_symbols for e in list(reduced) + [e for _, e in temps]))
    differences = [(db, b - a) for db, (b, a) in s.differences.items() if db in used]
    temps, reduced = _hoist_steps(differences + list(temps), list(reduced), temp_symbols)
    rows = c.rows_for(d)
    return Program(tuple(inputs), tuple(temps), tuple(reduced[:rows]), tuple(reduced[rows:]), s.expr)


def _is_condition(e: sympy.Basic) -> bool:
    """A comparison or logic expression (a Symbol is a sympy Boolean too, but a number here)."""
    return isinstance(
        e, (sympy.core.relational.Relational, sympy.logic.boolalg.BooleanFunction, sympy.logic.boolalg.BooleanAtom)
    )


def _hoist_steps(temps, outputs, temp_symbols):
    """Give the argument of each ``sign``/``Heaviside`` a temporary of its own.

    The printers spell these steps as a chain of comparisons on their argument (C99 has no
    ``sign``); with the argument a plain name that costs nothing and reads clearly.
    """
    out_temps: list = []

    def hoist(expr):
        def name_argument(e):
            u = e.args[0]
            if u.is_Atom:
                return e
            t = next(temp_symbols)
            out_temps.append((t, u))
            return e.func(t, *e.args[1:])

        return expr.replace(lambda e: isinstance(e, (sympy.sign, sympy.Heaviside)), name_argument)

    for sym, expr in temps:
        expr = hoist(expr)
        out_temps.append((sym, expr))
    outputs = [hoist(e) for e in outputs]
    return out_temps, outputs


# --------------------------------------------------------------------------- names


def identifier(text: str, taken: set[str], *, ascii_only: bool) -> str:
    """``text`` made a valid identifier not in ``taken`` (which it is then added to).

    Invalid characters become ``_`` (non-ASCII ones ``uXXXX`` when ``ascii_only``); a
    leading digit or underscore gets a letter in front (a leading ``_`` is reserved in C);
    a clash gets ``_`` appended until unique.
    """
    if ascii_only:
        text = "".join(ch if ch.isascii() else f"u{ord(ch):04x}" for ch in text)
        text = re.sub(r"[^0-9A-Za-z_]", "_", text)
    else:
        text = "".join(ch if ("a" + ch).isidentifier() else "_" for ch in text)
    if not text or not (text[0].isalpha()):
        text = "v" + text
    while text in taken:
        text += "_"
    taken.add(text)
    return text


def default_function(name: str, reserved: frozenset[str], ascii_only: bool) -> str:
    """The generated function's name when ``--function`` does not give one: the constraint's
    name made an identifier of the language (``spring-v1`` -> ``spring_v1``, ``sin`` -> ``sin_``
    in C).  Not injective: :func:`constraint_lab.codegen.name_clash` finds the registered
    constraint that would generate the same name."""
    return identifier(name, set(reserved), ascii_only=ascii_only)


def make_kernel(
    c: "Constraint", d: int | None, function: str | None, language: str, reserved: frozenset[str], ascii_only: bool
) -> Kernel:
    """The kernel of ``c`` in ``d`` dims with identifiers chosen for a language.

    ``reserved`` are the words the language (and the printer's own code) uses; ``function``
    overrides the generated function's name and must then be a valid, free identifier.
    """
    d = check_dim(c, d)
    prog = program(c, d)
    taken = set(reserved)
    if function is None:
        function = default_function(c.name, reserved, ascii_only)
        taken.add(function)
    elif identifier(function, set(reserved), ascii_only=ascii_only) != function:
        raise ValueError(
            f"'{function}' cannot name the generated {language} function (not a valid identifier, or a reserved word)"
        )
    else:
        taken.add(function)
    names = {inp.symbol: identifier(inp.symbol.name, taken, ascii_only=ascii_only) for inp in prog.inputs}
    prefix = "t"
    while any(re.fullmatch(rf"{prefix}\d+", n) for n in taken):
        prefix += "_"
    for k, (sym, _) in enumerate(prog.temps):
        names[sym] = f"{prefix}{k}"
    return Kernel(c, d, function, prog, names)


def check_dim(c: "Constraint", d: int | None) -> int:
    """``d``, defaulting to the constraint's last declared dim; a :class:`ConstraintError`
    when it is not declared."""
    if d is None:
        return c.dims[-1]
    if not is_integer(d) or d not in c.dims:
        raise ConstraintError(
            f"constraint '{c.name}' is declared for dims {', '.join(map(str, c.dims))}, not {d!r}", constraint=c.name
        )
    return int(d)


# --------------------------------------------------------------------------- header text


def header_lines(k: Kernel, span) -> list[str]:
    """The comment header shared by every language: formula, shapes, layout.

    ``span(array, start, stop)`` writes a slice in the language's notation.
    """
    c, d = k.constraint, k.d
    n, rows = k.n_coordinates, c.rows_for(k.d)
    lines = [
        f"{c.name}: exact C and dC/dx from the traced error function.",
        f"Generated by constraint_lab {__version__} (`constraint-lab codegen`); do not edit.",
    ]
    if c.doc:
        lines += [""] + c.doc.splitlines()
    # comments of generated code: a newline, NUL or escape in a docstring (or a name) would
    # end the comment and inject code, or break the file
    lines = [printable(line) for line in lines]
    satisfied = "C = 0" if c.kind == "equality" else "C >= 0"
    lines += [
        "",
        f"{c.kind} constraint (satisfied where {satisfied}); {plural(c.arity, 'point')} "
        f"in {d}D (declared dims: {', '.join(map(str, c.dims))}); {plural(rows, 'row')}.",
    ]
    # "point p = x[0..1]", "param k = p[0]": a point named p (or a param named x) must not
    # read as the params (or coordinates) array of the signature
    points = ", ".join(f"point {name} = {span('x', i * d, (i + 1) * d)}" for i, name in enumerate(c.point_names))
    lines.append(f"x     {n} coordinates, point after point: {points} (components {', '.join(AXES[:d])})")
    if k.n_params:
        at, parts = 0, []
        for name, spec in c.param_specs.items():
            shape = spec.resolved_shape(d)
            size = int(np.prod(shape, dtype=int))
            where = span("p", at, at + size) if shape else span("p", at, None)
            extra = f" ({'x'.join(map(str, shape))}, row-major)" if len(shape) > 1 else ""
            default = "" if spec.required else f" (default {spec.default!r})"
            parts.append(f"param {name} = {where}{extra}{default}")
            at += size
        lines.append(f"p     {plural(k.n_params, 'param value')} in declared order: {'; '.join(parts)}")
    else:
        lines.append("p     no params (unused; may be NULL / None)")
    lines.append(f"c     {plural(rows, 'value')} of C")
    lines.append(
        f"grad  {plural(rows * n, 'partial derivative')}: dC_r/dx[j] at grad[{n}*r + j] "
        "(row-major: row, then x's order)"
    )
    text = [str(e) for e in k.program.expr]
    if sum(map(len, text)) <= EXPRESSION_IN_HEADER:
        lines.append("")
        for r, t in enumerate(text):
            lines += textwrap.wrap(
                f"C = {t}" if rows == 1 else f"C[{r}] = {t}",
                HEADER_WIDTH,
                subsequent_indent="    ",
                break_on_hyphens=False,
            )
    return lines


def plural(n: int, noun: str) -> str:
    """``3 points``, ``1 point``."""
    return f"{n} {noun}" + ("" if n == 1 else "s")
