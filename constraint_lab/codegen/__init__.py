"""Codegen: the exact ``C`` and ``dC/dx`` of a traced constraint as C99, numpy or Warp source.

Prototype a constraint with finite differences, then ship its exact gradient: the same
error function, traced with sympy, is factored (common subexpressions) and printed as a
function with a flat layout an engine can call (written in the coordinate differences
``b - a``, so it is as exact far from the origin as at it)::

    void NAME(const double *x, const double *p, double *c, double *grad);   /* C99 */
    def NAME(x, p): return c, grad                                          # numpy

``x`` holds ``arity*d`` coordinates point after point, ``p`` the params in declared order
(vectors flattened), ``c`` the ``rows`` values and ``grad`` the ``rows*arity*d`` partial
derivatives, row-major.  See ``docs/codegen.md``.

>>> import constraint_lab as cl
>>> @cl.constraint(arity=2)
... def distance(a, b, rest):
...     return cl.ops.norm(a - b) - rest
>>> src = generate(distance, "c", dim=2)
>>> print(src[src.index("void"):])
void distance(const double *x, const double *p, double *c, double *grad)
{
    const double a_x = x[0];
    const double a_y = x[1];
    const double b_x = x[2];
    const double b_y = x[3];
    const double rest = p[0];
    const double t0 = b_x - a_x;
    const double t1 = b_y - a_y;
    const double t2 = sqrt((t0*t0) + (t1*t1));
    const double t3 = 1.0/t2;
    const double t4 = t3*t0;
    const double t5 = t3*t1;
    c[0] = t2 - rest;
    grad[0] = -t4;
    grad[1] = -t5;
    grad[2] = t4;
    grad[3] = t5;
}
<BLANKLINE>
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from . import c99, numpy_module, warp_module
from .program import CodegenError

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint

LANGUAGES = {"c": c99.generate, "python": numpy_module.generate, "warp": warp_module.generate}
"""``lang`` -> generator; the CLI's ``--lang`` choices."""

__all__ = ["CodegenError", "LANGUAGES", "generate"]


def generate(c: "Constraint", lang: str = "c", dim: int | None = None, *, function: str | None = None) -> str:
    """Source of the exact ``C`` and ``dC/dx`` of ``c`` in ``lang`` (``"c"``, ``"python"`` or
    ``"warp"``).

    ``dim`` defaults to the constraint's last declared dim; ``function`` names the generated
    function (default: the constraint's name made a valid identifier).  Raises
    :class:`constraint_lab.NotTraceable` when the function cannot be traced (or printed: a
    :class:`CodegenError`), :class:`constraint_lab.ConstraintError` for an undeclared dim and
    ``ValueError`` for an unknown language or an unusable ``function``.
    """
    try:
        gen = LANGUAGES[lang]
    except KeyError:
        raise ValueError(f"unknown codegen language {lang!r}; choose from {', '.join(LANGUAGES)}") from None
    return gen(c, dim, function)
