"""Solver backends: what runs a :class:`~.schemes.Plan` -- the seam a compiled backend plugs into.

The split of work:

* **The plan is host data, computed once per topology** (:class:`~.schemes.Plan`, built by
  the scheme): ``plan.batches``, one per constraint type (or per scene group for serial
  Gauss-Seidel), each with ``constraint``, ``indices`` ``(K, arity)``, ``params``
  ``{name: (K, *shape)}``, ``compliance`` ``(K,)``, ``order`` (batch instance ids in block
  order) and ``lam`` ``(K, rows)`` (multipliers in block order); ``batch.blocks``
  (:class:`~.kernel.Block`: ``particles``, ``params``, ``compliance``, a ``lam`` view, and
  after :meth:`Plan.refresh` the per-instance ``w``, ``at`` = alpha/h^2 and ``scale``), the
  colors of the colored scheme; ``plan.scheme`` (its class, and ``simultaneous``:
  blocks one after the other, or all from the start positions with summed corrections);
  ``plan.n``, ``plan.d``.
* **A backend receives the plan** (``cls(plan, gradient=..., step=..., device=...)``, once
  per topology) and implements the five methods of :class:`Backend`: :meth:`~Backend.refresh`,
  :meth:`~Backend.reset`, :meth:`~Backend.sweep`, :meth:`~Backend.residual`,
  :meth:`~Backend.lambdas`.  :meth:`~Backend.project` and :meth:`~Backend.step` (the whole
  substep loop: damping, gravity, prediction, sweeps, velocity update) have host defaults
  built on those five; a device backend overrides them to keep positions, velocities and
  multipliers resident for a whole call, copying the scene's arrays in at the start and out
  at the end (the scene's numpy arrays stay what the user sees and edits between calls).
* **The numpy backend** (:class:`NumpyBackend`) sweeps with the scheme's
  :meth:`~.schemes.Scheme.sweep` over the kernel :class:`~.kernel.NumpyKernel`, the one
  place that does gather -> gradient -> correction -> scatter.  It is the reference every
  other backend must reproduce to rounding.

Adding a backend is one module plus one line in :data:`BACKENDS`: a ``"module:Class"`` path,
imported only when ``cl.Solver(scene, backend=name)`` asks for it, so an optional dependency
(``warp``) costs nothing to users who never select it.  The class validates ``device`` in
:meth:`Backend.check_device` (called once, when the solver is built) and raises
:class:`constraint_lab.NotTraceable` (or :class:`constraint_lab.SceneError`) from its
constructor for a plan it cannot run, before anything moves.
"""

from __future__ import annotations

import importlib
import math
from typing import Any, ClassVar

import numpy as np

from ..errors import SceneError
from .kernel import NumpyKernel
from .schemes import Plan

__all__ = ["BACKENDS", "Backend", "NumpyBackend", "backend_class"]


class Backend:
    """The backend protocol (see the module docstring).  ``x``, ``v`` ``(n, d)`` and
    ``inv_mass`` ``(n,)`` are the scene's own float64 arrays, updated in place.

    The constructor keeps ``plan``, ``gradient`` (a method name or ``"symbolic"``),
    ``step_size`` (the ``step=`` relative FD step override, ``None`` for the method's
    default) and ``device`` (as returned by :meth:`check_device`)."""

    name: ClassVar[str]

    def __init__(self, plan: Plan, *, gradient: str, step: float | None, device: Any = None):
        self.plan = plan
        self.gradient = gradient
        self.step_size = step
        self.device = device
        self._x_prev: np.ndarray | None = None

    @classmethod
    def check_device(cls, device: Any) -> Any:
        """``device`` checked (and normalized) for this backend; ``SceneError`` if unusable."""
        return device

    # ----------------------------------------------------------------- the seam

    def refresh(self, inv_mass: np.ndarray, inv_dt2: float) -> None:
        """Masses and ``1 / h**2`` for the coming sweeps; multipliers to zero."""
        raise NotImplementedError

    def reset(self) -> None:
        """Multipliers to zero (the start of every substep)."""
        raise NotImplementedError

    def sweep(self, x: np.ndarray) -> None:
        """One sweep of the scheme over every instance, in place on ``x``."""
        raise NotImplementedError

    def residual(self, x: np.ndarray) -> float:
        """The largest violation of every instance at ``x`` (:meth:`Scene.residual`)."""
        raise NotImplementedError

    def lambdas(self) -> list[np.ndarray]:
        """Multipliers per scene group (:meth:`Plan.lambdas`)."""
        raise NotImplementedError

    # ----------------------------------------------------------------- whole calls

    def project(self, x: np.ndarray, inv_mass: np.ndarray, iterations: int, inv_dt2: float) -> list[float]:
        """``iterations`` sweeps from zero multipliers; the residual after each."""
        self.refresh(inv_mass, inv_dt2)
        history = []
        for _ in range(iterations):
            self.sweep(x)
            history.append(self.residual(x))
        return history

    def step(
        self,
        x: np.ndarray,
        v: np.ndarray,
        inv_mass: np.ndarray,
        *,
        h: float,
        substeps: int,
        iterations: int,
        gravity: np.ndarray,
        damping: float,
    ) -> None:
        """``substeps`` XPBD substeps of length ``h`` (the loop of :mod:`.solver`)."""
        movable = (inv_mass > 0)[:, None]
        kick = np.where(movable, gravity * h, 0.0)
        decay = math.exp(-damping * h)
        if self._x_prev is None or self._x_prev.shape != x.shape:
            self._x_prev = np.empty_like(x)
        x_prev = self._x_prev
        self.refresh(inv_mass, 1.0 / (h * h))
        for substep in range(substeps):
            if substep:
                self.reset()
            if decay != 1.0:  # before the kick: damping must not weaken a static load
                v *= decay
            v += kick
            v *= movable
            x_prev[...] = x
            x += v * h
            for _ in range(iterations):
                self.sweep(x)
            np.subtract(x, x_prev, out=v)
            v /= h


class NumpyBackend(Backend):
    """The reference: the scheme's sweep over :class:`~.kernel.NumpyKernel`, on the host."""

    name = "numpy"

    def __init__(self, plan: Plan, *, gradient: str, step: float | None, device: Any = None):
        super().__init__(plan, gradient=gradient, step=step, device=device)
        self.kernel = NumpyKernel(gradient, step)

    @classmethod
    def check_device(cls, device: Any) -> None:
        if device is not None:
            raise SceneError(f"the numpy backend runs on the host: solver device must be None, got {device!r}")
        return None

    def refresh(self, inv_mass: np.ndarray, inv_dt2: float) -> None:
        self.plan.refresh(inv_mass, inv_dt2)

    def reset(self) -> None:
        self.plan.reset()

    def sweep(self, x: np.ndarray) -> None:
        flat = x.reshape(-1)
        if x.size and not np.shares_memory(flat, x):  # an empty scene shares no memory
            raise SceneError("solver positions must be a C-contiguous array")
        self.plan.scheme.sweep(self.plan, self.kernel, flat)

    def residual(self, x: np.ndarray) -> float:
        return self.plan.residual(x.reshape(-1))

    def lambdas(self) -> list[np.ndarray]:
        return self.plan.lambdas()


BACKENDS: dict[str, type[Backend] | str] = {
    "numpy": NumpyBackend,
    "warp": "constraint_lab.solver.warp:WarpBackend",  # NVIDIA Warp, the [warp] extra
}
"""``name`` -> backend class, or ``"package.module:Class"`` imported on first use."""


def backend_class(name: Any) -> type[Backend]:
    """The backend registered as ``name``, importing it if it is given by path."""
    try:
        entry = BACKENDS[name]
    except (KeyError, TypeError):
        raise SceneError(f"unknown solver backend {name!r}; choose from {', '.join(BACKENDS)}") from None
    if isinstance(entry, str):
        module, _, attr = entry.partition(":")
        try:
            entry = getattr(importlib.import_module(module), attr)
        except ImportError as exc:
            raise SceneError(
                f"solver backend {name!r} could not be loaded ({exc}); is its optional "
                f"dependency installed? (pip install 'constraint-lab[{name}]')"
            ) from None
        BACKENDS[name] = entry
    return entry
