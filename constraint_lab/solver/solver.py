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
import functools
from typing import Any

import numpy as np

from ..errors import SceneError
from ..gradients import DEFAULT_METHOD, METHODS
from ..validation import integer, number, real_array
from .backends import Backend, backend_class
from .scene import Scene
from .schemes import Plan, check_relaxation, scheme_class

__all__ = ["MAX_ITERATIONS", "MAX_SUBSTEPS", "Solver"]


MAX_SUBSTEPS = 10_000
"""Most substeps per step: ``h = dt / 10000`` is already far below what XPBD's small-steps
schemes use (tens to a hundred), and a number like ``1e23`` would make one step run forever."""

MAX_ITERATIONS = 10_000_000
"""Most sweeps per substep (or per :meth:`Solver.project`): the harness uses 30, a test of
Ctrl-C in a long call a million; ``1e23`` would run forever."""

DT_RANGE = (1e-100, 1e100)
"""Substep lengths allowed: outside, ``1 / h**2`` (XPBD's compliance scale) or ``g h**2``
leave floating-point range and a single step could write inf into the positions."""


def _time_step(dt: Any, substeps: int) -> float:
    dt = number("solver dt", dt, low=0.0, low_open=True)
    if not DT_RANGE[0] <= dt / substeps <= DT_RANGE[1]:
        raise SceneError(
            f"solver dt must give substeps between {DT_RANGE[0]:g} and {DT_RANGE[1]:g} "
            f"seconds, got dt={dt!r} with {substeps} substep(s)"
        )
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

    ``gradient``: a method of :data:`constraint_lab.gradients.METHODS` or ``symbolic`` (the
    exact sympy gradient, for A/B runs against finite differences); ``step`` overrides the
    relative FD step.  ``scheme``: a name of :data:`~.schemes.SCHEMES` (default ``colored``);
    ``relaxation`` is the Jacobi scheme's relaxation factor ``omega`` (``0 < omega < 2``; 1.5
    as in Macklin et al. 2014), passed to the scheme.  ``gravity`` is a ``(d,)``
    acceleration; ``damping`` a velocity decay rate in 1/s (``v *= exp(-damping h)``).
    ``backend``: a name of :data:`~.backends.BACKENDS` (``numpy``, the reference, runs on the
    host: ``device`` must be ``None``).

    Raises :class:`constraint_lab.SceneError` (a ``ValueError``) for bad settings and
    :class:`constraint_lab.NotTraceable` when ``gradient="symbolic"`` and a constraint of the
    scene cannot be traced.
    """

    def __init__(
        self,
        scene: Scene,
        gradient: str = DEFAULT_METHOD,
        scheme: str = "colored",
        iterations: int = 10,
        substeps: int = 1,
        gravity: Any = None,
        damping: float = 0.0,
        relaxation: float = 1.5,
        step: float | None = None,
        backend: str = "numpy",
        device: str | None = None,
    ):
        if not isinstance(scene, Scene):
            raise SceneError(f"Solver needs a cl.Scene, got {type(scene).__name__}")
        if gradient not in METHODS:
            raise SceneError(METHODS.unknown(gradient))
        scheme_type = scheme_class(scheme)
        self.scene = scene
        self.gradient = gradient
        self.scheme = scheme
        self.iterations = integer("solver iterations", iterations, 0, maximum=MAX_ITERATIONS)
        self.substeps = integer("solver substeps", substeps, 1, maximum=MAX_SUBSTEPS)
        self.damping = number("solver damping", damping, low=0.0)
        # the Jacobi scheme owns its relaxation (the solver passes it on); it is checked
        # whatever the scheme, so a bad value is never silently ignored
        check_relaxation(relaxation)
        self._make_scheme = functools.partial(scheme_type.from_settings, relaxation=relaxation)
        if step is not None:
            step = number("solver step", step, low=0.0, low_open=True)
        self.step_size = step
        if gravity is None:
            self.gravity = np.zeros(scene.dim)
        else:
            g = real_array("solver gravity", gravity, got="repr")
            if g.shape != (scene.dim,) or not np.all(np.isfinite(g)):
                raise SceneError(f"solver gravity must be a finite vector of length {scene.dim}, got {gravity!r}")
            self.gravity = g
        self.backend_name = backend
        self._backend_class = backend_class(backend)
        self.device = self._backend_class.check_device(device)
        self._plan: Plan | None = None
        self._backend: Backend | None = None
        self.backend  # noqa: B018 -- build now: bad topologies and untraceable constraints fail here

    # ----------------------------------------------------------------- plan

    @property
    def backend(self) -> Backend:
        """The backend running the plan of the current topology (both rebuilt after
        :meth:`Scene.add`)."""
        if self._backend is None or self._plan is None or self._plan.version != self.scene.version:
            if METHODS[self.gradient].exact:
                for g in self.scene.groups:
                    g.constraint.symbolic(self.scene.dim)  # raises NotTraceable with the reason
            plan = Plan(self.scene, self._make_scheme())
            self._backend = self._backend_class(plan, gradient=self.gradient, step=self.step_size, device=self.device)
            self._plan = plan
        return self._backend

    @property
    def plan(self) -> Plan:
        """The blocks of the current topology (see :class:`~.schemes.Plan`)."""
        return self.backend.plan

    @property
    def lambdas(self) -> list[np.ndarray]:
        """XPBD multipliers of the last projection, one array per scene group (in
        ``scene.groups`` order): ``(k,)``, or ``(k, rows)`` for vector-valued constraints.
        The force an instance applied during the last substep is ``lam / h**2``."""
        return self.backend.lambdas()

    # ----------------------------------------------------------------- solving

    def project(self, iterations: int | None = None, dt: float = 1.0) -> list[float]:
        """Project the constraints without time stepping; ``compliance`` is scaled by
        ``1 / dt**2`` as in a step of length ``dt``.  Multipliers start at zero.

        Returns the scene residual (largest violation) after each sweep.
        """
        n_iter = (
            self.iterations
            if iterations is None
            else integer("solver iterations", iterations, 0, maximum=MAX_ITERATIONS)
        )
        dt = _time_step(dt, 1)
        scene = self.scene
        scene.check_state()
        backend = self.backend
        with _all_or_nothing(scene):
            return backend.project(scene.positions, scene.inv_mass, n_iter, 1.0 / (dt * dt))

    def step(self, dt: float) -> None:
        """Advance the scene by ``dt``: predict with gravity and damping, project, update
        velocities, ``substeps`` times (the loop in the module docstring)."""
        dt = _time_step(dt, self.substeps)
        scene = self.scene
        scene.check_state()
        backend = self.backend
        h = dt / self.substeps
        with _all_or_nothing(scene):
            with np.errstate(over="ignore", invalid="ignore"):  # checked just below, once per step
                backend.step(
                    scene.positions,
                    scene.velocities,
                    scene.inv_mass,
                    h=h,
                    substeps=self.substeps,
                    iterations=self.iterations,
                    gravity=self.gravity,
                    damping=self.damping,
                )
            positions_ok = bool(np.all(np.isfinite(scene.positions)))
            if positions_ok and not np.all(np.isfinite(scene.velocities)):
                # the corrections of the last substep divided by a tiny h: a larger one helps
                raise ValueError(
                    f"solver step overflowed: the velocities (the corrections divided by h = "
                    f"{h:.3g} s) left floating-point range; the scene was restored; use a larger "
                    "dt or fewer substeps"
                )
            if not positions_ok:
                # gravity * h**2 or v * h beyond floating-point range: refuse the step (the
                # scene is restored) rather than write inf into the positions
                raise ValueError(
                    f"solver step overflowed: the prediction left floating-point range (gravity "
                    f"up to {float(np.max(np.abs(self.gravity), initial=0.0)):.3g} with h = {h:.3g} s); the "
                    "scene was restored; use a smaller dt or gravity"
                )

    def __repr__(self) -> str:
        return (
            f"<Solver scheme={self.scheme} gradient={self.gradient} iterations={self.iterations} "
            f"substeps={self.substeps} backend={self.backend_name}>"
        )
