"""constraint_lab: prototype position-based-dynamics constraints from their error function.

Write only ``C(points, **params)``; constraint_lab differentiates it (finite differences or
sympy), projects it in an XPBD solver, and reports how good the finite differences are.

>>> import numpy as np
>>> import constraint_lab as cl
>>> from constraint_lab import ops
>>> @cl.constraint(arity=2)
... def distance(a, b, rest):
...     return ops.norm(a - b) - rest
>>> distance.error(np.array([[0.0, 0.0], [3.0, 4.0]]), rest=5.0)
array(0.)
"""

from __future__ import annotations

from . import ops, sampling
from .authoring.constraint import Constraint, Matrix, ParamSpec, Scalar, Vector, constraint
from .binding import bind_delegates as _bind_delegates
from .errors import (
    ComplexStepWarning,
    ConstraintError,
    ConstraintLabError,
    DuplicateConstraintError,
    NotTraceable,
    PluginError,
    SceneError,
)
from .registry import PluginInfo, Registry, hookimpl, hookspec, load
from .simulation import DrawingHints, TrackedGroup, Trajectory, simulate
from .solver import Scene, Solver
from .version import __version__

_bind_delegates()  # Constraint.gradient, .symbolic, .nonanalytic, .codegen: constraint_lab/binding.py


__all__ = [
    "ComplexStepWarning",
    "Constraint",
    "ConstraintError",
    "ConstraintLabError",
    "DuplicateConstraintError",
    "Matrix",
    "NotTraceable",
    "ParamSpec",
    "PluginError",
    "PluginInfo",
    "Registry",
    "Scalar",
    "Scene",
    "SceneError",
    "Solver",
    "SymbolicConstraint",
    "Vector",
    "constraint",
    "DrawingHints",
    "TrackedGroup",
    "Trajectory",
    "hookimpl",
    "hookspec",
    "load",
    "ops",
    "report",
    "sampling",
    "simulate",
    "__version__",
]


def report(
    names=None,
    dims=None,
    samples: int = 64,
    seed: int = 0,
    registry=None,
    *,
    backend: str = "numpy",
    device: str | None = None,
):
    """Measure constraints like ``constraint-lab report``; a :class:`~constraint_lab.reports.notebook.Report`
    with the JSON document (``.json``), ``to_html()``, ``to_markdown()`` and ``_repr_html_``
    (a notebook shows the table and plots inline).  ``backend``/``device`` run the
    coupled-system solver (``"warp"``: compiled kernels).  See
    :func:`constraint_lab.reports.notebook.report`."""
    from .reports.notebook import report as _report  # the harness loads with the first report

    return _report(names, dims=dims, samples=samples, seed=seed, registry=registry, backend=backend, device=device)


def __getattr__(name: str):
    # sympy costs ~0.3 s to import; load it with the first trace, not with the package (the
    # pytest plugin imports constraint_lab in every test run of every user)
    if name == "SymbolicConstraint":
        from .gradients.symbolic import SymbolicConstraint

        return SymbolicConstraint
    raise AttributeError(f"module 'constraint_lab' has no attribute {name!r}")
