"""Which report metrics a baseline holds, and how much worse each may get.

A baseline keeps only metrics that are *deterministic*: the same seed on the same tree gives the
same number, so ``check`` run twice never flakes.  Timings (``seconds_per_gradient``) depend on
the machine and are never baselined; neither are the step sweep (a curve, summarised by
``best_error`` and ``order``) and ``best_step`` (a location, not a quality).

Every metric is a path ``<section>.<method>.<name>``, e.g. ``gradient.central.median_error`` or
``convergence.symbolic.iterations``, and has one of two scales:

* **log** (errors, residuals): compared as ratios, because a gradient error of 1e-10 and one of
  2e-10 are the same method at work while 1e-10 and 1e-7 are not.  A regression is
  ``now > factor * max(baseline, floor)``; the default factor is 10.  The ``floor`` is the
  noise level of the metric: below it a number measures the rounding of this libm and this
  summation order, not the method, so a baseline error of 1e-17 against 2e-16 today passes.
* **linear** (iterations, orders, fractions, rates): a regression is ``now > baseline + slack``
  (or ``now < baseline - slack`` where higher is better, such as an observed order).

A tolerance is a small table ``{"factor": .., "floor": ..}`` (log) or ``{"slack": ..}``
(linear), optionally ``{"ignore": true}``.  Baselines store the defaults in a top-level
``tolerances`` table and may override them per constraint; a key names a metric by its full
path or by its last components (``max_error``, ``central.max_error``), shell wildcards allowed
(``gradient.*.order``).  When several keys match, the more specific wins (more components, then
fewer wildcards), and a constraint's own table wins over the global one.

**Findings** (the report's diagnostics as data, ``findings.<name>``, :data:`FINDINGS`) are
compared too: categorical ones (the piecewise ops, the pose sets with kinks, the reference
kind, ...) as sets -- an element that is new regresses, one that went away is an improvement
-- and numeric ones (the conditioning probe's growth, counts of singular or rank-deficient
configurations) by a ``factor``: new (none in the baseline) regresses, and so does
``now > factor * baseline``.  Their tolerances live in the same tables, under the same key
rules (``conditioning_growth``, ``findings.kinks``); a set finding takes only ``ignore``.

>>> t = resolve("gradient.central.median_error", [])
>>> t.limit(1e-10), t.regressed(1e-10, 5e-10), t.regressed(1e-10, 2e-9)
(1e-09, False, True)
>>> resolve("gradient.complex.median_error", []).regressed(1e-17, 2e-16)  # both are noise
False
>>> resolve("convergence.central.iterations", [{"iterations": {"slack": 2}}]).limit(3)
5.0
"""

from __future__ import annotations

import fnmatch
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from dataclasses import field as dataclass_field
from typing import Any

from ..gradients import METHODS
from ..reports.formatting import format_number

ERROR_FLOOR = 1e-14
"""Noise floor of relative gradient errors: ~64 ulp at 1.0.  An error function of a handful of
operations, evaluated by two backends, agrees to a few ulp times its condition number; below
1e-14 a difference between machines or numpy builds is rounding, not accuracy."""

RESIDUAL_FLOOR = 2e-11
"""Noise floor of final residuals (dimensionless, relative to the configuration's size).  The
harness runs every projection for a fixed number of iterations, so a converged final residual
is the rounding floor of the error function (1e-16 or so, machine-dependent).  With the
default factor 10 this floor accepts anything up to 2e-10, twice the harness's convergence
tolerance (1e-10): every residual that meets the tolerance passes, while a projection that
stops converging still fails."""

LOG, LINEAR = "log", "linear"
LOWER, HIGHER = "lower", "higher"
SECTIONS = ("gradient", "convergence")


@dataclass(frozen=True)
class Metric:
    """One baselined metric name within a report section, with its default tolerance."""

    section: str
    name: str
    scale: str
    better: str
    default: Mapping[str, Any]  # factor, floor, slack: numbers
    doc: str
    optional: bool = False
    """None means "not measurable here" (too few points for a slope), not "broken": a metric
    that was measured and now is None regresses only when this is False."""

    @property
    def key(self) -> str:
        """How the defaults table names it: the bare name unless two sections share it."""
        shared = sum(m.name == self.name for m in METRICS) > 1
        return f"{self.section}.*.{self.name}" if shared else self.name


METRICS: tuple[Metric, ...] = (
    Metric(
        "gradient",
        "median_error",
        LOG,
        LOWER,
        {"factor": 10.0, "floor": ERROR_FLOOR},
        "median relative gradient error at the method's default step",
    ),
    Metric(
        "gradient",
        "max_error",
        LOG,
        LOWER,
        {"factor": 10.0, "floor": ERROR_FLOOR},
        "largest relative gradient error over the samples",
    ),
    Metric(
        "gradient",
        "best_error",
        LOG,
        LOWER,
        {"factor": 10.0, "floor": ERROR_FLOOR},
        "smallest median error over the step sweep",
    ),
    Metric(
        "gradient",
        "order",
        LINEAR,
        HIGHER,
        {"slack": 0.5},
        "observed truncation order (slope of error against step)",
        optional=True,
    ),
    Metric("gradient", "evaluations", LINEAR, LOWER, {"slack": 0}, "error-function evaluations per gradient"),
    Metric(
        "gradient",
        "nonfinite",
        LINEAR,
        LOWER,
        {"slack": 0},
        "configurations whose gradient at the default step was NaN or inf",
    ),
    Metric("convergence", "iterations", LINEAR, LOWER, {"slack": 1}, "median projection iterations to tolerance"),
    Metric(
        "convergence", "converged", LINEAR, HIGHER, {"slack": 0.05}, "fraction of isolated projections that converged"
    ),
    Metric(
        "convergence",
        "order",
        LINEAR,
        HIGHER,
        {"slack": 0.5},
        "observed order of convergence of isolated projections",
        optional=True,
    ),
    Metric(
        "convergence",
        "final_residual",
        LOG,
        LOWER,
        {"factor": 10.0, "floor": RESIDUAL_FLOOR},
        "median residual after the last iteration",
    ),
    Metric(
        "convergence",
        "coupled_rate",
        LINEAR,
        LOWER,
        {"slack": 0.05},
        "linear convergence rate of a coupled random system (lower is faster)",
        optional=True,
    ),
)

SET, COUNT, GROWTH = "set", "count", "growth"


@dataclass(frozen=True)
class FindingSpec:
    """One baselined diagnostic finding (a key of the report entry's ``findings``).

    ``kind``: ``set`` (categorical: a sorted list, or one value, compared as a set), ``count``
    (a number of configurations, or a mapping kind -> number) or ``growth`` (a factor,
    None where the report does not warn).  ``default`` is the numeric ones' tolerance
    (``{"factor": ..}``); ``advice`` what the report advises when it appears."""

    name: str
    kind: str
    doc: str
    advice: str
    default: Mapping[str, float] = dataclass_field(default_factory=dict)

    @property
    def path(self) -> str:
        return f"findings.{self.name}"


FINDINGS: tuple[FindingSpec, ...] = (
    FindingSpec(
        "reference",
        SET,
        "the reference kind (symbolic, or the FD method of an untraceable constraint)",
        "the errors are now measured against another truth: make the function traceable again",
    ),
    FindingSpec(
        "piecewise",
        SET,
        "piecewise ops in the traced expression (Abs, Min, Max, Piecewise, sign, Heaviside)",
        "gradients are undefined on the switching surface: keep poses away from it or use a smooth form",
    ),
    FindingSpec(
        "kinks",
        SET,
        "pose sets where forward and backward differences disagree",
        "the function has a kink at sampled poses: use the exact gradient or a smooth form",
    ),
    FindingSpec(
        "branch_cuts",
        SET,
        "pose sets and probe kinds where C itself jumps (an atan2 passing +-pi, a sign flip)",
        "wrap the angle difference, C = atan2(sin(theta - rest), cos(theta - rest)), as dihedral does",
    ),
    FindingSpec(
        "nonanalytic",
        SET,
        "ops seen non-analytic under complex step",
        "the complex-step derivative is undefined on the kink: prefer central or the exact gradient",
    ),
    FindingSpec(
        "extrapolation",
        SET,
        "pose sets where the extrapolated method's levels disagree (a kink within its steps)",
        "a kink or singularity lies within 1/8 of the length scale of those poses",
    ),
    FindingSpec(
        "expected_singularities",
        SET,
        "probe kinds where the formula itself is singular",
        "the formula became singular there (a normalize of a vanishing vector, acos at +-1)",
    ),
    FindingSpec(
        "singular_configurations",
        COUNT,
        "probes (per kind) with a non-finite gradient or a central error above 1e-3 where the formula is not singular",
        "see the report's singular-configurations warning: a branch or cancellation near that pose",
        {"factor": 2.0},
    ),
    FindingSpec(
        "conditioning_growth",
        GROWTH,
        "the conditioning probe's growth of the central error 1e4 length scales out, where it warns",
        "the function loses digits far from the origin: write C in coordinate differences such as b - a",
        {"factor": 10.0},
    ),
    FindingSpec(
        "rank_deficient",
        COUNT,
        "configurations whose rows are rank-deficient where the constraint is satisfied",
        "make the rows independent (fewer rows, or a scalar form)",
        {"factor": 2.0},
    ),
)

FINDING_BY_NAME: dict[str, FindingSpec] = {f.name: f for f in FINDINGS}

_BY_NAME: dict[tuple[str, str], Metric] = {(m.section, m.name): m for m in METRICS}
_FIELDS = {LOG: ("factor", "floor"), LINEAR: ("slack",)}


def metric_of(path: str) -> Metric | None:
    """The :class:`Metric` of ``section.method.name``, or None if it is not baselined."""
    parts = path.split(".")
    if len(parts) != 3:
        return None
    return _BY_NAME.get((parts[0], parts[2]))


def default_table() -> dict[str, dict[str, float]]:
    """The built-in tolerances, as a baseline's top-level ``tolerances`` table stores them
    (the metrics', then the numeric findings')."""
    table = {m.key: dict(m.default) for m in METRICS}
    table.update({f.name: dict(f.default) for f in FINDINGS if f.default})
    return table


@dataclass(frozen=True)
class Tolerance:
    """How much worse than its baseline a metric may get."""

    scale: str
    better: str
    factor: float = 10.0
    floor: float = 0.0
    slack: float = 0.0
    ignore: bool = False
    optional: bool = False

    def limit(self, base: float) -> float:
        """The worst value still accepted against ``base``."""
        if self.scale == LOG:
            return self.factor * max(float(base), self.floor)
        return float(base) + self.slack if self.better == LOWER else float(base) - self.slack

    def regressed(self, base: Any, now: Any) -> bool:
        """True when ``now`` is worse than ``base`` by more than the tolerance.

        No baseline value means nothing to hold to; a value that was measured and now is not
        (None: the harness produced NaN or nothing) is a regression.
        """
        if self.ignore or base is None:
            return False
        if now is None or (isinstance(now, float) and math.isnan(now)):
            return not self.optional
        limit = self.limit(base)
        return float(now) > limit if self.better == LOWER else float(now) < limit

    def describe(self, base: Any) -> str:
        """``<= 1e-09`` style text for the ``allowed`` column."""
        if self.ignore:
            return "ignored"
        if base is None:
            return "-"
        op = "<=" if self.better == LOWER else ">="
        return f"{op} {format_number(self.limit(base))}"


# ----------------------------------------------------------------------------- key matching


def matches(key: str, path: str) -> bool:
    """Does tolerance key ``key`` name metric ``path``?  The whole path or its last
    components, shell wildcards allowed.

    >>> matches("max_error", "gradient.central.max_error"), matches("central.*", "gradient.central.order")
    (True, True)
    >>> matches("gradient.*.order", "convergence.central.order")
    False
    """
    return fnmatch.fnmatchcase(path, key) or fnmatch.fnmatchcase(path, "*." + key)


def _specificity(key: str) -> tuple[int, int]:
    return key.count(".") + 1, -sum(key.count(ch) for ch in "*?[")


def resolve(path: str, scopes: Iterable[Mapping[str, Mapping[str, Any]]]) -> Tolerance:
    """The tolerance of metric ``path``: its default, then each scope's matching keys
    (least specific first), later scopes winning over earlier ones."""
    metric = metric_of(path)
    if metric is None:
        raise KeyError(f"{path} is not a baselined metric")
    tol = Tolerance(metric.scale, metric.better, optional=metric.optional, **metric.default)
    for table in scopes:
        for key in sorted((k for k in table if matches(k, path)), key=_specificity):
            spec = table[key]
            tol = replace(tol, **{f: spec[f] for f in (*_FIELDS[metric.scale], "ignore") if f in spec})
    return tol


def resolve_finding(name: str, scopes: Iterable[Mapping[str, Mapping[str, Any]]]) -> Tolerance:
    """The tolerance of finding ``name`` (:data:`FINDINGS`): its default factor (or none for
    a set finding), then each scope's matching keys (least specific first), later scopes
    winning.  A set finding's tolerance only says whether it is ignored."""
    spec = FINDING_BY_NAME[name]
    t = Tolerance(LOG, LOWER, factor=float(spec.default.get("factor", 1.0)), floor=0.0)
    for table in scopes:
        for key in sorted((k for k in table if matches(k, spec.path)), key=_specificity):
            t = replace(t, **{f: table[key][f] for f in ("factor", "ignore") if f in table[key]})
    return t


def section_methods(section: str) -> tuple[str, ...]:
    """The methods a report section has: FD methods for ``gradient``; those and
    ``symbolic`` (the exact gradient) for ``convergence``."""
    return tuple(METHODS.fd if section == "gradient" else METHODS)


def section_metrics(section: str) -> tuple[str, ...]:
    """The baselined metric names of a section (what a baseline entry may hold)."""
    return tuple(m.name for m in METRICS if m.section == section)


def known_paths() -> list[str]:
    """Every metric path a tolerance key could name (for validating tables)."""
    return [f"{m.section}.{method}.{m.name}" for m in METRICS for method in section_methods(m.section)]


def _fields_of(path: str) -> set[str]:
    """The tolerance fields that apply to a metric or finding path (``ignore`` aside)."""
    if path.startswith("findings."):
        spec = FINDING_BY_NAME[path.split(".", 1)[1]]
        return {"factor"} if spec.kind != SET else set()
    metric = metric_of(path)
    return set(_FIELDS[metric.scale]) if metric is not None else set()


def validate_table(table: Any, where: str) -> dict[str, dict[str, Any]]:
    """Check a tolerance table; returns it as plain dicts or raises ``ValueError`` with one
    sentence naming ``where`` and the bad key."""
    if not isinstance(table, dict):
        raise ValueError(f"{where} must be an object mapping metric names to tolerances")
    paths = known_paths() + [f.path for f in FINDINGS]
    out = {}
    for key, spec in table.items():
        named = [p for p in paths if matches(key, p)]
        if not named:
            known = ", ".join([m.name for m in METRICS] + [f.name for f in FINDINGS])
            raise ValueError(f"{where}: '{key}' names no baselined metric or finding (known: {known})")
        if not isinstance(spec, dict):
            raise ValueError(f"{where}: '{key}' must be an object such as {{\"factor\": 10}}")
        allowed = {f for p in named for f in _fields_of(p)} | {"ignore"}
        for field, value in spec.items():
            if field not in allowed:
                raise ValueError(
                    f"{where}: '{key}' has '{field}', which applies to none of "
                    f"the metrics it names (allowed: {', '.join(sorted(allowed))})"
                )
            if field == "ignore":
                if not isinstance(value, bool):
                    raise ValueError(f"{where}: '{key}'.ignore must be true or false")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{where}: '{key}'.{field} must be a finite number")
            if value < (1 if field == "factor" else 0):
                raise ValueError(
                    f"{where}: '{key}'.{field} must be at least {1 if field == 'factor' else 0}, got {value}"
                )
        out[key] = dict(spec)
    return out
