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

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

from . import c99, numpy_module, warp_module
from .check import GeneratedCodeMismatch
from .program import CodegenError

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint


@dataclass(frozen=True)
class Language:
    """A codegen target: ``generate(c, dim, function) -> str`` (checked source, see
    :mod:`.check`), ``function_name(constraint name) -> str`` (the function it generates when
    ``function`` is not given) and ``label`` (its name in messages)."""

    generate: Callable[..., str]
    function_name: Callable[[str], str]
    label: str


LANGUAGES = {
    "c": Language(c99.generate, c99.function_name, c99.LANGUAGE),
    "python": Language(numpy_module.generate, numpy_module.function_name, numpy_module.LANGUAGE),
    "warp": Language(warp_module.generate, warp_module.function_name, warp_module.LANGUAGE),
}
"""``lang`` -> :class:`Language`; the CLI's ``--lang`` choices."""

__all__ = ["CodegenError", "GeneratedCodeMismatch", "LANGUAGES", "Language", "generate", "name_clash"]


def _language(lang: str) -> Language:
    try:
        return LANGUAGES[lang]
    except (KeyError, TypeError):
        raise ValueError(f"unknown codegen language {lang!r}; choose from {', '.join(LANGUAGES)}") from None


def name_clash(c: "Constraint", lang: str, registry: Mapping[str, "Constraint"]) -> str | None:
    """Why ``c``'s default function name is not its own in ``registry``, or None.

    Names become identifiers by a rule that is not one-to-one (``spring-v1``, ``spring.v1``
    and ``spring_v1`` all become ``spring_v1``): two such functions in one engine do not link,
    two such modules shadow each other.  The constraint whose name *is* the identifier keeps
    it; any other constraint that would generate it is told which one takes it."""
    language = _language(lang)
    mine = language.function_name(c.name)
    if mine == c.name:
        return None
    same = [name for name, other in registry.items() if other is not c and language.function_name(name) == mine]
    for name in sorted(same, key=lambda name: name != mine):  # the one that keeps it, first
        where = registry.plugin_of(name).source if hasattr(registry, "plugin_of") else None
        return (
            f"constraint '{c.name}' would generate the {language.label} function {mine}, which "
            f"constraint '{name}'{f' ({where})' if where else ''} generates too (two functions of one "
            "name do not link in one engine); name this one with --function IDENT"
        )
    return None


def generate(
    c: "Constraint",
    lang: str = "c",
    dim: int | None = None,
    *,
    function: str | None = None,
    registry: Mapping[str, "Constraint"] | None = None,
) -> str:
    """Source of the exact ``C`` and ``dC/dx`` of ``c`` in ``lang`` (``"c"``, ``"python"`` or
    ``"warp"``), run and checked against ``c`` before it is returned (:mod:`.check`).

    ``dim`` defaults to the constraint's last declared dim; ``function`` names the generated
    function (default: the constraint's name made a valid identifier; with ``registry``, a
    ``ValueError`` when another registered constraint would generate the same name, see
    :func:`name_clash`).  Raises :class:`constraint_lab.NotTraceable` when the function
    cannot be traced (or printed: a :class:`CodegenError`), :class:`constraint_lab.ConstraintError`
    for an undeclared dim, ``ValueError`` for an unknown language or an unusable
    ``function``, and :class:`GeneratedCodeMismatch` when the printed program does not
    compute ``c`` (a bug of constraint_lab).
    """
    language = _language(lang)
    if function is None and registry is not None:
        clash = name_clash(c, lang, registry)
        if clash:
            raise ValueError(clash)
    return language.generate(c, dim, function)
