"""A scene: particles (positions, velocities, inverse masses) and groups of constraint instances.

The scene is plain data, validated once when it is built so the solver's hot loop never has
to check anything again:

* ``positions`` ``(n, d)`` and ``velocities`` ``(n, d)`` float64, finite;
* ``inv_mass`` ``(n,)`` float64, finite and ``>= 0`` (``0`` pins a particle);
* one :class:`ConstraintGroup` per :meth:`Scene.add` call: ``indices`` ``(k, arity)``,
  ``compliance`` ``(k,)`` and every param stored per instance, ``(k, *param_shape)``.

Params left out of :meth:`Scene.add` are solved from the current pose so that ``C = 0``
there (rest lengths, angles, areas come free); see :meth:`constraint_lab.Constraint.solve_params`.

>>> import numpy as np
>>> import constraint_lab as cl
>>> @cl.constraint(arity=2)
... def distance(a, b, rest):
...     return cl.ops.norm(a - b) - rest
>>> scene = cl.Scene(np.array([[0.0, 0.0], [3.0, 4.0], [6.0, 8.0]]), inv_mass=[0.0, 1.0, 1.0])
>>> group = scene.add(distance, [[0, 1], [1, 2]])        # rest solved from the pose: 5, 5
>>> group.params["rest"]
array([5., 5.])
>>> scene.positions[2] = [6.0, 9.0]
>>> round(scene.residual(), 6)
0.830952
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..authoring.constraint import Constraint
from ..authoring.params import read_only
from ..errors import SceneError
from ..validation import real_array

__all__ = ["ConstraintGroup", "Scene", "instance_violations", "largest_violation", "violation_of"]


@dataclass(eq=False)
class ConstraintGroup:
    """The instances added by one :meth:`Scene.add` call (validated, per-instance arrays)."""

    constraint: Constraint
    indices: np.ndarray  # (k, arity) intp
    compliance: np.ndarray  # (k,) float64, >= 0
    params: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (k, *shape)

    def __len__(self) -> int:
        return int(self.indices.shape[0])

    def __repr__(self) -> str:
        return f"<ConstraintGroup {self.constraint.name!r} x{len(self)}>"

    def violation(self, positions: np.ndarray) -> np.ndarray:
        """Per-instance violation ``(k,)`` (:func:`instance_violations`) at ``positions``."""
        if len(self) == 0:
            return np.zeros(0)
        C = self.constraint.evaluate(positions[self.indices], self.params, check=False)
        return instance_violations(self.constraint.kind, C)


# The one definition of a violation; the scene, the solver's residual, its plan and the
# reports all measure through these three functions.


def violation_of(kind: str, C: np.ndarray) -> np.ndarray:
    """How far values ``C`` of one constraint kind are from satisfied, entry by entry:
    ``|C|`` for an equality, ``max(0, -C)`` for an inequality (satisfied when ``C >= 0``).
    NaN stays NaN (a degenerate instance); an infinite ``C`` (an overflow: ``exp`` of a large
    stretch) is an infinite violation (``C = +inf`` satisfies an inequality)."""
    return np.maximum(-C, 0.0) if kind == "inequality" else np.abs(C)


def instance_violations(kind: str, C: np.ndarray) -> np.ndarray:
    """Per-instance violation ``(k,)`` of values ``C`` ``(k, rows)``: the largest over the
    rows; NaN where ``C`` cannot be evaluated (degenerate)."""
    with np.errstate(invalid="ignore"):
        return violation_of(kind, C).max(axis=-1)


def largest_violation(kind: str, C: np.ndarray) -> float:
    """The largest violation among values ``C`` ``(k, rows)`` of one constraint kind.
    NaN values (degenerate instances, which the solver skips too) are left out -- counted by
    :meth:`Scene.nonfinite` instead; an infinite violation is ``inf``: an instance that
    overflowed is as far from satisfied as can be, never 0."""
    v = violation_of(kind, C)
    worst = np.fmax.reduce(v, axis=None) if v.size else 0.0  # fmax ignores NaN, no warning
    return 0.0 if np.isnan(worst) else max(float(worst), 0.0)


def _finite_array(name: str, value: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` as a fresh C-ordered float64 array, or :class:`SceneError` naming ``name``."""
    arr = real_array(f"scene {name}", value)
    if shape is not None and arr.shape != shape:
        raise SceneError(f"scene {name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr.reshape(arr.shape[0], -1) if arr.ndim else arr[None]))
        where = f" (first at particle {int(bad[0][0])})" if arr.ndim and bad.size else ""
        raise SceneError(f"scene {name} contain NaN or inf{where}")
    return arr


class Scene:
    """Particles and constraint instances for :class:`constraint_lab.Solver`.

    ``positions`` is ``(n, d)``; ``inv_mass`` is ``None`` (all ones), a scalar or ``(n,)``
    with ``0`` pinning a particle.  Velocities start at zero.  The arrays returned by
    ``positions``, ``velocities`` and ``inv_mass`` are the scene's own (the solver updates
    them in place); assigning to the properties validates and copies.
    """

    def __init__(self, positions: Any, inv_mass: Any = None):
        x = _finite_array("positions", positions)
        if x.ndim != 2 or x.shape[1] < 1:
            raise SceneError(f"scene positions must be shaped (n, d), got {x.shape}")
        self._x = x
        self._v = np.zeros_like(x)
        self._w = self._check_inv_mass(1.0 if inv_mass is None else inv_mass)
        self.groups: list[ConstraintGroup] = []
        self.version = 0  # bumped by every add(): solvers rebuild their plan when it changes

    # ----------------------------------------------------------------- particles

    @property
    def n(self) -> int:
        """Number of particles."""
        return int(self._x.shape[0])

    @property
    def dim(self) -> int:
        """Point dimension ``d``."""
        return int(self._x.shape[1])

    @property
    def positions(self) -> np.ndarray:
        """``(n, d)`` positions (the scene's own array)."""
        return self._x

    @positions.setter
    def positions(self, value: Any) -> None:
        self._x[...] = _finite_array("positions", value, self._x.shape)

    @property
    def velocities(self) -> np.ndarray:
        """``(n, d)`` velocities (the scene's own array)."""
        return self._v

    @velocities.setter
    def velocities(self, value: Any) -> None:
        self._v[...] = _finite_array("velocities", value, self._v.shape)

    @property
    def inv_mass(self) -> np.ndarray:
        """``(n,)`` inverse masses; ``0`` pins a particle."""
        return self._w

    @inv_mass.setter
    def inv_mass(self, value: Any) -> None:
        self._w[...] = self._check_inv_mass(value)

    def _check_inv_mass(self, value: Any) -> np.ndarray:
        w = _finite_array("inv_mass", value)
        if w.ndim == 0:
            w = np.full(self.n, float(w))
        if w.shape != (self.n,):
            raise SceneError(f"scene inv_mass must be a scalar or shaped ({self.n},), got {w.shape}")
        if np.any(w < 0):
            i = int(np.argmax(w < 0))
            raise SceneError(f"scene inv_mass must be >= 0 (0 pins a particle), got {w[i]} at particle {i}")
        return w

    def check_state(self) -> None:
        """Raise :class:`~constraint_lab.SceneError` if positions or velocities were set to NaN/inf in place."""
        for name, arr in (("positions", self._x), ("velocities", self._v), ("inv_mass", self._w)):
            # a NaN or inf makes the sum non-finite: one reduction per array before every call
            # (a finite sum can overflow too; then the exact test decides)
            if not math.isfinite(arr.sum()) and not np.all(np.isfinite(arr)):
                raise SceneError(f"scene {name} contain NaN or inf (set in place?)")
        if self._w.size and self._w.min() < 0:
            raise SceneError("scene inv_mass must be >= 0 (set in place?)")

    # ----------------------------------------------------------------- constraints

    def add(self, constraint: Constraint, indices: Any, compliance: Any = 0.0, **params) -> ConstraintGroup:
        """Add ``k`` instances of ``constraint`` on the particles ``indices`` ``(k, arity)``.

        ``compliance`` (XPBD ``alpha``, inverse stiffness; ``0`` is rigid) and every param are a
        scalar or one value per instance (``(k,)``, or ``(k, *shape)`` for vector params).
        Params not given are solved from the current pose so that ``C = 0`` there.  Returns the
        new :class:`ConstraintGroup`; raises :class:`~constraint_lab.SceneError` (a ``ValueError``) saying what is wrong.
        """
        if not isinstance(constraint, Constraint):
            raise SceneError(f"Scene.add needs a constraint made by @cl.constraint, got {type(constraint).__name__}")
        name = constraint.name
        idx = self._check_indices(constraint, indices)
        k = idx.shape[0]
        alpha = self._per_instance(name, "compliance", compliance, k, ())
        if np.any(alpha < 0) or not np.all(np.isfinite(alpha)):
            raise SceneError(f"constraint '{name}': compliance must be finite and >= 0")
        X = constraint.check_points(self._x[idx] if k else np.zeros((0, constraint.arity, self.dim)))
        # the one conversion of c.error, c.gradient and c.solve_params: declared shapes,
        # scalars broadcast, one value per instance at most
        given = constraint.resolve_params(params, partial=True, X=X, error=SceneError)
        given = {p: v for p, v in given.items() if p in params}  # defaults stay the function's own
        shapes = {p: spec.resolved_shape(self.dim) for p, spec in constraint.param_specs.items()}
        given = {p: np.array(np.broadcast_to(v, (k,) + shapes[p])) for p, v in given.items()}
        if k:
            solved = constraint.solve_params(X, **given)
            full = {p: self._per_instance(name, f"param '{p}'", v, k, shapes[p]) for p, v in solved.items()}
        else:
            missing = [p for p in constraint.params if p not in given]
            full = dict(given, **{p: np.zeros((0,) + shapes[p]) for p in missing})
        # read-only views: an error function editing a param in place (rest += 1e-3) is an
        # error naming the constraint, never a rest length that drifts step after step
        group = ConstraintGroup(constraint, idx, alpha, {p: read_only(v) for p, v in full.items()})
        self.groups.append(group)
        self.version += 1
        return group

    def _check_indices(self, c: Constraint, indices: Any) -> np.ndarray:
        raw = np.asarray(indices)
        if raw.dtype.kind not in "iu":
            if raw.dtype.kind == "f" and raw.size and np.all(np.isfinite(raw)) and np.all(raw == np.round(raw)):
                pass  # integral floats (e.g. from np.linspace) are accepted
            elif raw.size or raw.dtype.kind not in "fb":
                raise SceneError(f"constraint '{c.name}': indices must be integers, got dtype {raw.dtype}")
        idx = raw.astype(np.intp)
        if idx.ndim == 1:
            if c.arity == 1:
                idx = idx[:, None]
            elif idx.shape[0] == c.arity:
                idx = idx[None, :]
        if idx.ndim != 2 or idx.shape[1] != c.arity:
            raise SceneError(
                f"constraint '{c.name}' takes {c.arity} particle(s) per instance: indices must be "
                f"shaped (k, {c.arity}), got {raw.shape}"
            )
        if idx.size and (idx.min() < 0 or idx.max() >= self.n):
            bad = int(idx[(idx < 0) | (idx >= self.n)][0])
            raise SceneError(f"constraint '{c.name}': index {bad} is out of range for a scene of {self.n} particle(s)")
        if c.arity > 1 and idx.size:
            s = np.sort(idx, axis=1)
            dup = np.any(s[:, 1:] == s[:, :-1], axis=1)
            if np.any(dup):
                i = int(np.argmax(dup))
                raise SceneError(
                    f"constraint '{c.name}': instance {i} uses one particle twice ({idx[i].tolist()}); "
                    "the points of an instance must be distinct particles"
                )
        return np.ascontiguousarray(idx)

    @staticmethod
    def _per_instance(cname: str, what: str, value: Any, k: int, shape: tuple[int, ...]) -> np.ndarray:
        arr = real_array(f"constraint '{cname}': {what}", value, got="repr")
        try:
            out = np.array(np.broadcast_to(arr, (k,) + shape))
        except ValueError:
            want = f"({k},)" if not shape else f"{shape} or ({k}, {', '.join(map(str, shape))})"
            raise SceneError(
                f"constraint '{cname}': {what} must be a scalar or shaped {want}, got shape {arr.shape}"
            ) from None
        if np.any(np.isnan(out)):
            raise SceneError(f"constraint '{cname}': {what} contains NaN")
        return out

    # ----------------------------------------------------------------- measuring

    def violations(self) -> list[np.ndarray]:
        """Per-instance violation of each group (see :meth:`ConstraintGroup.violation`)."""
        return [g.violation(self._x) for g in self.groups]

    def residual(self) -> float:
        """The largest violation over all instances: ``|C|`` (max over rows) for equalities,
        ``max(0, -C)`` for inequalities; ``inf`` when an instance's ``C`` overflowed.
        Degenerate instances whose ``C`` is NaN are left out (:meth:`nonfinite` counts them)."""
        worst = 0.0
        for g in self.groups:
            if len(g):
                C = g.constraint.evaluate(self._x[g.indices], g.params, check=False)
                worst = max(worst, largest_violation(g.constraint.kind, C))
        return worst

    def nonfinite(self) -> int:
        """How many instances have a NaN ``C`` at the current positions (degenerate: skipped
        by the solver and left out of :meth:`residual`)."""
        return sum(int(np.count_nonzero(np.isnan(v))) for v in self.violations())

    def __repr__(self) -> str:
        groups = ", ".join(f"{g.constraint.name} x{len(g)}" for g in self.groups) or "no constraints"
        return f"<Scene n={self.n} d={self.dim}: {groups}>"
