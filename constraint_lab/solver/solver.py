"""XPBD time stepping (Macklin, Müller, Chentanez 2016) over a :class:`~.scene.Scene`.

One step of length ``dt`` is ``substeps`` substeps of ``h = dt / substeps``, each::

    v *= exp(-damping h)
    v += h g                      (movable particles only)
    x_prev = x;  x += h v         (prediction)
    lam = 0
    repeat iterations:  sweep     (XPBD projection, at = alpha / h^2)
    v = (x - x_prev) / h

With ``alpha = 0`` this is PBD.  The constraint force of an instance over the last substep
is ``lam / h^2`` (``lam`` from :attr:`Solver.lambdas`).

>>> import numpy as np
>>> import constraint_lab as cl
>>> @cl.constraint(arity=2)
... def distance(a, b, rest):
...     return cl.ops.norm(a - b) - rest
>>> x = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
>>> scene = cl.Scene(x, inv_mass=[0.0, 1.0, 1.0, 1.0])          # particle 0 pinned
>>> _ = scene.add(distance, [[0, 1], [1, 2], [2, 3]])           # rest lengths 1 from the pose
>>> scene.positions[3] = [3.0, 0.5]
>>> solver = cl.Solver(scene, iterations=10)
>>> history = solver.project(iterations=30)
>>> len(history), history[-1] < 1e-5 < history[0]
(30, True)
"""

from __future__ import annotations

import contextlib
import math
from typing import Any

import numpy as np

from ..gradients import METHODS
from .kernel import NumpyKernel
from .scene import Scene
from .schemes import SCHEMES, Plan

__all__ = ["Solver"]


def _positive_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"solver {name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _finite_float(name: str, value: Any, lo: float = 0.0, lo_open: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"solver {name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < lo or (lo_open and v == lo):
        raise ValueError(f"solver {name} must be finite and {'>' if lo_open else '>='} {lo}, got {value!r}")
    return v


DT_RANGE = (1e-100, 1e100)
"""Substep lengths allowed: outside, ``1 / h**2`` (XPBD's compliance scale) or ``g h**2``
leave floating-point range and a single step could write inf into the positions."""


def _time_step(dt: Any, substeps: int) -> float:
    dt = _finite_float("dt", dt, 0.0, lo_open=True)
    if not DT_RANGE[0] <= dt / substeps <= DT_RANGE[1]:
        raise ValueError(f"solver dt must give substeps between {DT_RANGE[0]:g} and {DT_RANGE[1]:g} "
                         f"seconds, got dt={dt!r} with {substeps} substep(s)")
    return dt


@contextlib.contextmanager
def _all_or_nothing(scene):
    """A step or projection that raises (an error function failing mid-sweep, Ctrl-C) leaves
    the scene as it was, not half-stepped: positions and velocities are restored."""
    x, v = scene.positions.copy(), scene.velocities.copy()
    try:
        yield
    except BaseException:
        scene.positions[...] = x
        scene.velocities[...] = v
        raise


class Solver:
    """XPBD solver for a :class:`~constraint_lab.Scene`.

    ``gradient``: ``forward | central | complex | richardson | symbolic`` (the exact sympy
    gradient, for A/B runs against finite differences); ``step`` overrides the relative FD
    step.  ``scheme``: ``gauss-seidel | colored | jacobi``; ``relaxation`` is Jacobi's
    relaxation factor ``omega`` (``0 < omega < 2``; 1.5 as in Macklin et al. 2014).  ``gravity`` is a ``(d,)``
    acceleration; ``damping`` a velocity decay rate in 1/s (``v *= exp(-damping h)``).

    Raises ``ValueError`` for bad settings and :class:`constraint_lab.NotTraceable` when
    ``gradient="symbolic"`` and a constraint of the scene cannot be traced.
    """

    def __init__(
        self,
        scene: Scene,
        gradient: str = "central",
        scheme: str = "colored",
        iterations: int = 10,
        substeps: int = 1,
        gravity: Any = None,
        damping: float = 0.0,
        relaxation: float = 1.5,
        step: float | None = None,
    ):
        if not isinstance(scene, Scene):
            raise ValueError(f"Solver needs a cl.Scene, got {type(scene).__name__}")
        if gradient not in METHODS:
            raise ValueError(f"unknown gradient method {gradient!r}; choose from {', '.join(METHODS)}")
        if scheme not in SCHEMES:
            raise ValueError(f"unknown scheme {scheme!r}; choose from {', '.join(SCHEMES)}")
        self.scene = scene
        self.gradient = gradient
        self.scheme = scheme
        self.iterations = _positive_int("iterations", iterations, 0)
        self.substeps = _positive_int("substeps", substeps, 1)
        self.damping = _finite_float("damping", damping)
        self.relaxation = _finite_float("relaxation", relaxation, 0.0, lo_open=True)
        if self.relaxation >= 2.0:
            raise ValueError(f"solver relaxation must be below 2, got {relaxation!r}")
        if step is not None:
            step = _finite_float("step", step, 0.0, lo_open=True)
        if gravity is None:
            self.gravity = np.zeros(scene.dim)
        else:
            g = np.asarray(gravity, dtype=float)
            if g.shape != (scene.dim,) or not np.all(np.isfinite(g)):
                raise ValueError(f"solver gravity must be a finite vector of length {scene.dim}, got {gravity!r}")
            self.gravity = g
        self.kernel = NumpyKernel(gradient, step)
        self._plan: Plan | None = None
        self._x_prev = np.empty_like(scene.positions)
        self.plan  # build now: bad topologies and untraceable constraints fail here

    # ----------------------------------------------------------------- plan

    @property
    def plan(self) -> Plan:
        """The blocks of the current topology (rebuilt after :meth:`Scene.add`)."""
        if self._plan is None or self._plan.version != self.scene.version:
            if self.gradient == "symbolic":
                for g in self.scene.groups:
                    g.constraint.symbolic(self.scene.dim)  # raises NotTraceable with the reason
            self._plan = Plan(self.scene, self.scheme, self.relaxation)
        return self._plan

    @property
    def lambdas(self) -> list[np.ndarray]:
        """XPBD multipliers of the last projection, one array per scene group (in
        ``scene.groups`` order): ``(k,)``, or ``(k, rows)`` for vector-valued constraints.
        The force an instance applied during the last substep is ``lam / h**2``."""
        return self.plan.lambdas()

    # ----------------------------------------------------------------- solving

    def project(self, iterations: int | None = None, dt: float = 1.0) -> list[float]:
        """Project the constraints without time stepping; ``compliance`` is scaled by
        ``1 / dt**2`` as in a step of length ``dt``.  Multipliers start at zero.

        Returns the scene residual (largest violation) after each sweep.
        """
        n_iter = self.iterations if iterations is None else _positive_int("iterations", iterations, 0)
        dt = _time_step(dt, 1)
        scene = self.scene
        scene.check_state()
        plan = self.plan
        plan.refresh(scene.inv_mass, 1.0 / (dt * dt))
        history = []
        with _all_or_nothing(scene):
            for _ in range(n_iter):
                plan.sweep(self.kernel, scene.positions)
                history.append(plan.residual(scene.positions))
        return history

    def step(self, dt: float) -> None:
        """Advance the scene by ``dt``: predict with gravity and damping, project, update
        velocities, ``substeps`` times."""
        dt = _time_step(dt, self.substeps)
        scene = self.scene
        scene.check_state()
        plan = self.plan
        h = dt / self.substeps
        x, v, w = scene.positions, scene.velocities, scene.inv_mass
        movable = (w > 0)[:, None]
        kick = np.where(movable, self.gravity * h, 0.0)
        decay = math.exp(-self.damping * h)
        x_prev = self._x_prev
        if x_prev.shape != x.shape:
            x_prev = self._x_prev = np.empty_like(x)
        plan.refresh(w, 1.0 / (h * h))
        with _all_or_nothing(scene):
            for substep in range(self.substeps):
                if substep:
                    plan.reset()
                if decay != 1.0:  # before the kick: damping must not weaken a static load
                    v *= decay
                v += kick
                v *= movable
                x_prev[...] = x
                x += v * h
                for _ in range(self.iterations):
                    plan.sweep(self.kernel, x)
                np.subtract(x, x_prev, out=v)
                v /= h

    def __repr__(self) -> str:
        return (f"<Solver scheme={self.scheme} gradient={self.gradient} iterations={self.iterations} "
                f"substeps={self.substeps}>")
