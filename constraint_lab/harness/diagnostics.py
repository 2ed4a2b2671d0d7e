"""Warnings: what a reader of the report should not miss.

Each check is a function returning a list of one-sentence warnings:

* **kinks** -- forward and backward differences disagree (by more than ``KINK_TOLERANCE``
  relative to their mean size) at sampled rest or perturbed poses, or the traced
  expression is piecewise (Abs, Min, Max, Piecewise, sign);
* **branch cuts** -- ``C`` itself jumps between points a relative ``KINK_STEP`` apart (an
  ``atan2`` passing +-pi, a sign flip): at sampled poses or at a degenerate probe, where the
  central differences straddling it are wildly off although the exact gradient is defined;
  the sentence names the jump (2 pi: an angle's wrap) and the remedy, wrapping ``theta -
  rest`` as ``dihedral`` does (:func:`branch_jumps`);
* **non-analytic ops under complex step** -- ``abs``/``minimum``/``maximum``/``clip``/``where``
  were called on complex input;
* **complex step inconsistent with central differences** -- they differ by more than
  ``COMPLEX_TOLERANCE`` (a non-analytic operation the ops did not flag, e.g. a branch);
* **ill-conditioned reference** -- the float64 evaluation of the exact gradient differs from
  the extended-precision one by more than ``ILL_CONDITIONED``: no float64 method can be
  trusted at those poses;
* **non-finite values** -- a method returned NaN or inf at sampled poses;
* **extrapolation levels disagree** -- the extrapolated method's table of large steps
  disagreed with its small steps at sampled poses and it took the small ones there (a kink
  or a singularity within ``L/8``; :func:`extrapolation_warnings`);
* **observed order off** -- a method's observed order is more than ``ORDER_SLACK`` away from
  its theory (a non-smooth function at the sampled poses);
* **conditioning** -- moved ``TRANSLATION`` length scales from the origin, the same poses'
  central-difference error grows by more than ``GROWTH_LIMIT`` (and past
  ``TRANSLATION_FLOOR``): the function itself loses digits far out (terms in absolute
  coordinates that cancel only at the end), which no step rule can repair; the remedy is to
  write ``C`` in coordinate differences (:func:`translation_warnings`);
* **singular configurations** -- a degenerate probe where a gradient is not finite or the
  central error is above ``PROBE_TOLERANCE`` *although the exact gradient is defined at the
  singular pose itself*.  Where it is not (coincident points under a normalize, acos at
  collinear points) the formula is singular there and the large FD error nearby is what
  theory predicts: that is an **expected singularity** (``singularities`` in the JSON, one
  summary line in the report), not a warning.

Each also records what it found, as data, in the entry's ``findings`` (the ``found`` dict it
is given; :func:`no_findings` is its shape): the piecewise ops, the pose sets with kinks,
branch cuts or disagreeing extrapolation levels, the non-analytic ops, the conditioning
growth where it warns, the singular probes per kind, the rank-deficient configurations, the
reference kind.  Baselines keep them, so ``check`` fails on a finding that is new or worse.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ..gradients import DEFAULT_METHOD, METHODS
from .gradient_error import fd_gradient
from .metrics import nonfinite_count, relative_errors
from .schema import Findings

if TYPE_CHECKING:
    from ..authoring.constraint import Constraint

KINK_STEP = 1e-5
KINK_TOLERANCE = 0.1
COMPLEX_TOLERANCE = 1e-5
ILL_CONDITIONED = 1e-8
ORDER_SLACK = 0.5
PROBE_TOLERANCE = 1e-3

TRANSLATION = 1e4
"""The conditioning probe moves the poses this many length scales from the origin."""
TRANSLATION_SAMPLES = 16
"""... on this many of the sampled poses (the reference there is the costly part)."""
GROWTH_LIMIT = 100.0
"""... and warns when the median central error grows by more than this factor ..."""
TRANSLATION_FLOOR = 1e-9
"""... to more than this (a growth among rounding-level errors is no loss)."""
_DIRECTION = np.array([0.48, -0.6, 0.64])  # oblique: every coordinate moves, none by a round number

_PIECEWISE = ("Piecewise", "Abs", "Min", "Max", "sign", "Heaviside")


def _count(mask: np.ndarray) -> int:
    return int(np.sum(mask))


def no_findings() -> Findings:
    """The entry's ``findings`` before any diagnostic ran (and of a failed entry): what each
    check records (``harness.schema.Findings``).  Sets are sorted lists."""
    return Findings(
        reference=None,
        piecewise=[],
        kinks=[],
        branch_cuts=[],
        nonanalytic=[],
        extrapolation=[],
        expected_singularities=[],
        singular_configurations={},
        conditioning_growth=None,
        rank_deficient=None,
    )


def _add(found: Findings | None, key: str, item: str) -> None:
    """Adds ``item`` to the sorted set ``found[key]``."""
    if found is None:
        return
    sets = cast(dict[str, list[str]], found)  # every key this is called with names a set
    if item not in sets[key]:
        sets[key] = sorted([*sets[key], item])


def kink_warnings(
    c: "Constraint", poses: list[tuple[str, np.ndarray]], params: dict, symbolic: Any, found: Findings | None = None
) -> list[str]:
    out = []
    for label, X in poses:
        fwd = fd_gradient(c, X, params, "forward", step=KINK_STEP)
        central = fd_gradient(c, X, params, "central", step=KINK_STEP)
        bwd = 2.0 * central - fwd  # (f(x) - f(x - h)) / h, from the same evaluations' pair
        dis = _disagreement(fwd, bwd)
        jumped, size = branch_jumps(c, X, params)
        if np.any(jumped):  # a jump of C is no kink: said as what it is
            out.append(branch_cut_sentence(f"{label} poses", _count(jumped), len(X), size))
            _add(found, "branch_cuts", f"{label} poses")
        bad = (dis > KINK_TOLERANCE) & ~jumped
        if np.any(bad):
            _add(found, "kinks", f"{label} poses")
            out.append(
                f"kink: forward and backward differences disagree (by more than "
                f"{KINK_TOLERANCE:g} relative) at {_count(bad)} of {len(X)} {label} poses"
            )
    if symbolic is not None:
        import sympy

        ops = sorted({name for name in _PIECEWISE if symbolic.expr.has(getattr(sympy, name))})
        if ops:
            out.append(
                f"kink: the exact expression is piecewise ({', '.join(ops)}); gradients "
                "are undefined on the switching surface"
            )
            if found is not None:
                found["piecewise"] = ops
    return out


JUMP_SIZE = 0.5
"""``C`` *jumps* where a one-sided difference over the step is at least this fraction of the
largest ``|C|`` involved ..."""
JUMP_SIDE = 1e-3
"""... the other side's is at most this fraction of it ..."""
JUMP_PERSISTS = 0.5
"""... and at half the step the difference keeps at least this fraction of itself: a jump
does not shrink with the step (a one-sided smooth kink such as ``max(0, x)^2`` does)."""


def branch_jumps(
    c: "Constraint", X: np.ndarray, params: dict, step: float = KINK_STEP
) -> tuple[np.ndarray, np.ndarray]:
    """``(jumped, size)`` per configuration: whether ``C`` jumps between ``x`` and ``x +- h
    e_j`` for some coordinate ``j`` (``h = step L``; the tests of ``JUMP_SIZE``,
    ``JUMP_SIDE`` and ``JUMP_PERSISTS``), and the largest such jump (NaN where none).

    The cause behind a central difference that is wildly wrong although the exact gradient is
    defined: ``atan2`` passing +-pi jumps by 2 pi, ``sign`` or a branch flips ``C``; the two
    evaluations of the quotient sit on either side and it divides the jump by ``2h``."""
    from ..gradients.steps import length_scale

    X = np.asarray(X, dtype=float)
    n, arity, d = X.shape
    k = arity * d
    unit = np.eye(k).reshape(k, 1, arity, d)

    def sides(h):
        shift = h[None, :, None, None] * unit  # (k, n, arity, d)
        with np.errstate(all="ignore"):
            plus = c.evaluate(X[None] + shift, params, check=False)
            minus = c.evaluate(X[None] - shift, params, check=False)
        return plus, minus

    with np.errstate(all="ignore"):
        h = step * length_scale(X)
        f0 = c.evaluate(X, params, check=False)[None]  # (1, n, rows)
        plus, minus = sides(h)
        fwd, bwd = np.abs(plus - f0), np.abs(f0 - minus)
        big, small = np.maximum(fwd, bwd), np.minimum(fwd, bwd)
        scale = np.maximum(np.maximum(np.abs(plus), np.abs(minus)), np.abs(f0))
        jump = (big >= JUMP_SIZE * scale) & (small <= JUMP_SIDE * big) & (big > 0)
        if np.any(jump):
            plus2, minus2 = sides(0.5 * h)
            big2 = np.maximum(np.abs(plus2 - f0), np.abs(f0 - minus2))
            jump &= big2 >= JUMP_PERSISTS * big
    jump &= np.isfinite(big)
    jumped = jump.any(axis=(0, 2))
    size = np.where(jump, big, -np.inf).max(axis=(0, 2))
    return jumped, np.where(jumped, size, np.nan)


def branch_cut_sentence(where: str, count: int, total: int, size: np.ndarray) -> str:
    """The branch-cut warning: what jumps, by how much, and the remedy."""
    jump = float(np.nanmedian(size))
    two_pi = abs(jump - 2.0 * np.pi) <= 0.05 * 2.0 * np.pi
    what = (
        f"C jumps by {jump:.3g} (2 pi: an angle from atan2 passing +-pi)"
        if two_pi
        else f"C jumps by {jump:.3g} (a sign flip or a branch of the formula)"
    )
    remedy = (
        "wrap the difference instead, C = atan2(sin(theta - rest), cos(theta - rest)) (or "
        "atan2(s cos(rest) - k sin(rest), k cos(rest) + s sin(rest)) from theta = atan2(s, k)), "
        "as the library's dihedral does"
        if two_pi
        else "write C without the jump (a wrapped or squared form), or keep the poses away from it"
    )
    return (
        f"branch cut: {what} between points {KINK_STEP:g} of the length scale apart at {count} "
        f"of {total} {where}; central differences straddling it are off by the jump over the "
        f"step, though the exact gradient is defined there; {remedy}"
    )


def _disagreement(fwd: np.ndarray, bwd: np.ndarray) -> np.ndarray:
    """``||fwd - bwd|| / mean(||fwd||, ||bwd||)`` per configuration (0 where undefined).

    Not relative to the central gradient: on a symmetric kink (``|x|`` at 0) it vanishes."""
    n = fwd.shape[0]
    f, b = fwd.reshape(n, -1), bwd.reshape(n, -1)
    with np.errstate(all="ignore"):
        dis = np.linalg.norm(f - b, axis=1) / (0.5 * (np.linalg.norm(f, axis=1) + np.linalg.norm(b, axis=1)))
    return np.where(np.isfinite(dis), dis, 0.0)


def complex_warnings(
    c: "Constraint", g_default: dict[str, np.ndarray | None], found: Findings | None = None
) -> list[str]:
    """Non-analytic ops flagged under complex step, and each method that assumes an analytic
    function (complex step) against the default method, from the gradients at the default
    steps ``g_default`` (None where a method could not run)."""
    out = []
    if c.nonanalytic:
        if found is not None:
            found["nonanalytic"] = sorted(c.nonanalytic)
        out.append(
            f"non-analytic ops under complex step ({', '.join(sorted(c.nonanalytic))}): the "
            "complex-step derivative is exact away from the kink, undefined on it"
        )
    base = g_default.get(DEFAULT_METHOD)
    for method, g in g_default.items():
        if g is None or base is None or not METHODS[method].analytic_only:
            continue
        diff = relative_errors(g, base)
        bad = diff > COMPLEX_TOLERANCE
        if np.any(bad):
            out.append(
                f"{METHODS[method].label} inconsistent with {DEFAULT_METHOD} differences (relative "
                f"difference above {COMPLEX_TOLERANCE:g}) at {_count(bad)} of {len(diff)} poses: a "
                "non-analytic operation"
            )
    return out


def extrapolation_warnings(
    c: "Constraint", poses: list[tuple[str, np.ndarray]], params: dict, found: Findings | None = None
) -> list[str]:
    """Where a method extrapolating over large steps (``quotients.extrapolated``) found its
    levels disagreeing and took its small steps: then it is only as good as central
    differences there, and a kink or singularity lies within ``L/8`` of those poses."""
    from ..gradients import quotients
    from ..gradients.finite import stencil

    out = []
    for method in METHODS.fd:
        if METHODS[method].combine is not quotients.extrapolated:
            continue
        for label, X in poses:
            try:
                _, fv, taken, _ = stencil(c, X, params, method)
            except Exception:  # noqa: BLE001 - a method that cannot run is reported as such elsewhere
                continue
            flagged = quotients.extrapolation_fallbacks(fv, taken)
            bad = np.any(flagged.reshape(flagged.shape[0], len(X), -1), axis=(0, 2))
            if np.any(bad):
                _add(found, "extrapolation", f"{label} poses")
                out.append(
                    f"{method}: its step levels disagree at {_count(bad)} of {len(X)} {label} poses "
                    "(a kink or a singularity within 1/8 of the length scale); it used its small "
                    "steps there, no better than central differences"
                )
    return out


def translation_warnings(c: "Constraint", X: np.ndarray, params: dict, ref, found: Findings | None = None) -> list[str]:
    """The conditioning probe: central differences at the sampled poses and at the same poses
    moved ``TRANSLATION`` length scales from the origin, each against the reference there.

    Position-invariant steps make the differencing as good far out as at the origin, so an
    error that grows is the function's: ``|b|^2 - 2 a.b + |a|^2`` rounds each term to
    ``eps |x|^2`` and loses ``(|x|/L)^2`` of its precision before any quotient is taken, where
    ``|b - a|^2`` loses nothing.  Only configurations with a size (two points or more): a single
    point's function is of its absolute position by nature (a plane, a target), and so is
    its rounding.  ``ref`` is the entry's :class:`~.reference.Reference`.
    """
    if c.arity < 2:
        return []
    from ..gradients.steps import length_scale

    n = min(TRANSLATION_SAMPLES, len(X))
    X = X[:n]
    params = {k: v[:n] if np.ndim(v) and np.shape(v)[0] == ref.grad.shape[0] else v for k, v in params.items()}
    d = X.shape[-1]
    u = _DIRECTION[:d] / np.linalg.norm(_DIRECTION[:d])
    moved = X + (TRANSLATION * length_scale(X))[:, None, None] * u
    try:
        near = relative_errors(fd_gradient(c, X, params, DEFAULT_METHOD), ref.grad[:n])
        far = relative_errors(fd_gradient(c, moved, params, DEFAULT_METHOD), ref.evaluate(c, moved, params))
    except Exception:  # noqa: BLE001 - a function that fails far out: not this probe's finding
        return []
    if not (np.any(np.isfinite(near)) and np.any(np.isfinite(far))):
        return []
    e0, e1 = float(np.nanmedian(near)), float(np.nanmedian(far))
    growth = e1 / max(e0, 1e-16)
    if growth <= GROWTH_LIMIT or e1 <= TRANSLATION_FLOOR:
        return []
    if found is not None:
        found["conditioning_growth"] = growth
    return [
        f"conditioning: constraint '{c.name}' loses digits far from the origin: moved "
        f"{TRANSLATION:g} length scales away, its {DEFAULT_METHOD} gradient error grows "
        f"{growth:.1e}x (median {e0:.1e} -> {e1:.1e}); the function, not the step, loses "
        "them: write C in coordinate differences such as b - a"
    ]


def reference_warnings(ref) -> list[str]:
    out = []
    n = ref.grad.shape[0]
    nonfinite = nonfinite_count(ref.grad)
    if nonfinite:
        out.append(
            f"non-finite values: the reference gradient is NaN or inf at "
            f"{nonfinite} of {n} sampled poses (excluded from the statistics)"
        )
    if ref.symbolic is not None:
        bad = relative_errors(ref.grad64, ref.grad) > ILL_CONDITIONED
        if np.any(bad):
            out.append(
                f"ill-conditioned reference: the float64 exact gradient differs from the "
                f"extended-precision one by more than {ILL_CONDITIONED:g} at {_count(bad)} "
                f"of {n} poses"
            )
    else:
        out.append(f"not traceable: {ref.reason}; the reference is {ref.label}")
    return out


def method_warnings(gradient: Mapping[str, Mapping[str, Any]], n: int) -> list[str]:
    out = []
    for method, e in gradient.items():
        if not e["available"]:
            out.append(f"{method}: not available ({e['reason']})")
            continue
        if e["nonfinite"]:
            out.append(
                f"non-finite values: the {method} gradient is NaN or inf at {e['nonfinite']} of {n} sampled poses"
            )
        adaptive = method in METHODS and METHODS[method].adaptive_order
        if e["order"] is not None and not adaptive and abs(e["order"] - e["expected_order"]) > ORDER_SLACK:
            out.append(
                f"{method}: observed order {e['order']:.2f}, expected {e['expected_order']}: "
                "the function may not be smooth at the sampled poses"
            )
    return out


def expected_singularities(degenerate: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The probe kinds at which the formula itself is singular (see the module doc)."""
    return [kind for kind, p in degenerate.items() if p.get("formula_singular")]


def probe_warnings(degenerate: Mapping[str, Mapping[str, Any]], found: Findings | None = None) -> list[str]:
    out = []
    for kind, p in degenerate.items():
        if p.get("formula_singular"):
            continue  # expected: the exact gradient is undefined at the singular pose itself
        jumps = p.get("jumps")
        if jumps and jumps["count"]:  # the cause of the large errors there: said as that
            out.append(branch_cut_sentence(f"{kind} probes", jumps["count"], p["samples"], np.array([jumps["size"]])))
            _add(found, "branch_cuts", f"{kind} probes")
            continue
        nonfinite = {m: k for m, k in p["nonfinite"].items() if k}
        central = p["gradient"].get(DEFAULT_METHOD, {}).get("median_error")
        if nonfinite or (central is not None and central > PROBE_TOLERANCE):
            parts = []
            if central is not None:
                parts.append(f"{DEFAULT_METHOD} median error {central:.1e}")
            if nonfinite:
                parts.append("non-finite " + ", ".join(f"{m} {k}/{p['samples']}" for m, k in nonfinite.items()))
            why = (
                "although the exact gradient is defined at the singular pose itself"
                if p.get("formula_singular") is False
                else "(no exact gradient to tell whether the formula is singular there)"
            )
            out.append(f"singular configurations ({kind} probes): {'; '.join(parts)} {why}")
            if found is not None:
                found["singular_configurations"] = {**found["singular_configurations"], kind: p.get("flagged", 0)}
    return out
