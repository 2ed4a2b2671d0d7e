"""Hook specifications: what a constraint_lab plugin may implement.

A plugin is any module or object with functions marked ``@cl.hookimpl`` whose names are
below.  Every hook takes no arguments; a plugin implements only the hooks it needs.

>>> import constraint_lab as cl
>>> @cl.hookimpl
... def constraint_lab_constraints():
...     return []
"""

from __future__ import annotations

import pluggy

PROJECT = "constraint_lab"

hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def constraint_lab_constraints():
    """Return an iterable of :class:`constraint_lab.Constraint` objects to register.

    Each constraint is registered under its ``name``; two constraints with one name (from
    one plugin or two) are an error naming both sources.
    """


@hookspec
def constraint_lab_scenes():
    """Return the scenes this plugin provides: a mapping ``name -> builder``, or an iterable
    of builders (registered under ``builder.__name__``).

    A builder is a callable taking keyword arguments (size, compliance, ...) with defaults and
    returning one of

    * a :class:`constraint_lab.Scene`;
    * a ``(Scene, solver_settings)`` pair, where ``solver_settings`` is a dict of
      :class:`constraint_lab.Solver` keyword arguments;
    * a ``(Scene, solver_settings, hints)`` triple, ``hints`` a
      :class:`constraint_lab.DrawingHints` (or ``None``): what pictures and players draw --
      floor ``planes`` as ``(point, normal)``, the ``edges`` drawn as lines -- so that nothing
      guesses from constraint names.

    It is what ``constraint-lab simulate NAME`` and ``cl.simulate("NAME")`` run.

    A builder that accepts a ``registry`` keyword is passed the registry ``simulate`` loaded,
    so a scene can use constraints from any plugin by name (``registry["distance"]``); so is
    a builder called by ``cl.simulate(name, registry=...)``.
    """


HOOK_NAMES: tuple[str, ...] = tuple(
    name
    for name, obj in list(globals().items())
    if callable(obj) and hasattr(obj, f"{PROJECT}_spec")  # what @hookspec marks
)
"""Every hook a plugin may implement, in definition order (the loader names them in errors)."""
