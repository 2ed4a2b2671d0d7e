"""The constraint's methods whose work is done by a layer above ``authoring``.

``c.gradient``, ``c.symbolic``, ``c.nonanalytic`` and ``c.codegen`` are the user's handle on
work that ``gradients/`` and ``codegen/`` do.  Those layers sit above ``authoring`` and are
written against :class:`~constraint_lab.Constraint`; if the constraint imported them back --
even inside a method -- each would be an import circle, and the layer rule
(``docs/architecture.md``: a lower module never imports an upper one) would be false.

So each such method stays on the constraint as a thin, documented entry point that calls a
:class:`Delegate` declared here, and the package's ``__init__`` -- the top of the library,
which may import every layer -- binds every delegate to the function that does the work
(lazily where that layer costs an import of sympy).  Python runs ``constraint_lab/__init__.py``
before any of its submodules can be used, so the delegates are bound before a constraint
exists.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


class Delegate:
    """One operation of :class:`~constraint_lab.Constraint` implemented in ``home``, a layer
    above ``authoring`` (see the module docstring); :meth:`bind` gives it its function."""

    def __init__(self, name: str, home: str) -> None:
        self.name = name
        self.home = home
        self._function: Callable[..., Any] | None = None

    def bind(self, function: Callable[..., Any]) -> None:
        """Make ``function`` do this operation (the package's ``__init__`` calls this)."""
        self._function = function

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if self._function is None:
            raise RuntimeError(
                f"Constraint.{self.name} is done by constraint_lab.{self.home}, which "
                "constraint_lab/__init__.py binds on import; nothing has bound it"
            )
        return self._function(*args, **kwargs)

    def __repr__(self) -> str:
        bound = "unbound" if self._function is None else getattr(self._function, "__qualname__", "bound")
        return f"<Delegate Constraint.{self.name} -> constraint_lab.{self.home}: {bound}>"


GRADIENT = Delegate("gradient", "gradients")
"""``GRADIENT(c, X, params, method, step) -> (method, dC/dX)``: checked points and params in,
the method used (``None`` chooses the default) and the gradient ``(..., rows, arity, d)``
out."""

SYMBOLIC = Delegate("symbolic", "gradients.symbolic")
"""``SYMBOLIC(c, d)``: the cached sympy trace (raises ``NotTraceable``)."""

NONANALYTIC = Delegate("nonanalytic", "gradients.finite")
"""``NONANALYTIC(c)``: the piecewise-analytic ops complex step has seen in ``c``."""

CODEGEN = Delegate("codegen", "codegen")
"""``CODEGEN(c, lang, dim, function=None)``: the exact gradient's source in ``lang``."""

DELEGATES = (GRADIENT, SYMBOLIC, NONANALYTIC, CODEGEN)
