"""Rank of a vector-valued constraint's block system ``J W J^T``.

A constraint with ``rows > 1`` is projected by solving ``(J W J^T + at I) dlam = -C - at lam``
per instance.  When its rows are not independent -- a point-on-line written with one row per
coordinate has a Jacobian of rank d - 1 -- or when some rows depend only on pinned particles,
``J W J^T`` is singular: the multipliers have no unique solution and the kernel skips the
instance, so it silently never moves.  The harness warns about it when it measures the
constraint, and the solver once per block when it first projects one.
"""

from __future__ import annotations

import numpy as np

RANK_RTOL = 1e-10
"""An eigenvalue of ``J W J^T`` at or below this times its largest counts as zero."""


def block_ranks(G: np.ndarray, w: np.ndarray | None = None, rtol: float = RANK_RTOL) -> tuple[np.ndarray, np.ndarray]:
    """``(rank, measurable)`` per instance of ``J W J^T``.

    ``G`` is the gradient ``(k, rows, arity, d)``, ``w`` the inverse masses ``(k, arity)``
    (None: unit masses); an eigenvalue at or below ``rtol`` times the largest counts as
    zero.  ``measurable`` is False where the matrix is not finite or zero (a degenerate
    instance the kernel skips for that reason, not for its rank).

    >>> G = np.zeros((1, 2, 1, 2)); G[0, 0, 0] = [1.0, 0.0]; G[0, 1, 0] = [2.0, 0.0]
    >>> block_ranks(G)
    (array([1]), array([ True]))
    """
    G = np.asarray(G, dtype=float)
    WG = G if w is None else G * np.asarray(w, dtype=float)[:, None, :, None]
    with np.errstate(all="ignore"):
        A = np.einsum("krad,ksad->krs", WG, G)
    measurable = np.isfinite(A).all(axis=(1, 2))
    A = np.where(measurable[:, None, None], A, 0.0)
    eig = np.abs(np.linalg.eigvalsh(A))  # symmetric positive semi-definite
    top = eig.max(axis=-1)
    measurable &= top > 0
    rank = np.sum(eig > rtol * top[:, None], axis=-1)
    return rank, measurable


def rank_message(
    name: str,
    rows: int,
    rank: np.ndarray,
    measurable: np.ndarray,
    where: str,
    noun: str = "configurations",
    active: np.ndarray | None = None,
) -> str | None:
    """The warning sentence when some measurable instances are rank-deficient, else None.

    ``active`` ``(k,)``: how many rows of each instance are in the system (an inequality's
    violated or pushing rows; the others drop out of it, so their rank does not matter);
    None: all ``rows``."""
    expected = np.full(np.shape(rank), rows) if active is None else np.asarray(active)
    bad = measurable & (rank < expected)
    if not bad.any():
        return None
    worst = int(np.argmin(np.where(bad, rank - expected, np.iinfo(np.int64).max)))
    r, n = int(rank[worst]), int(expected[worst])
    counted = f"its {rows} rows" if active is None else f"its {n} active row{'s' if n != 1 else ''} (of {rows})"
    return (
        f"constraint '{name}' {where}: {counted} have rank {r} at {int(bad.sum())} of "
        f"{int(measurable.sum())} {noun} (J W J^T is singular): the solver cannot solve "
        "for their multipliers and skips them, so they do not move; make the rows independent "
        "-- fewer rows (e.g. only the components orthogonal to a line) or a scalar form (e.g. "
        "the squared distance), or pin fewer of its particles"
    )


def active_rows(C: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """``(k, rows)`` booleans: the rows of an inequality in its block system, violated (``C <
    0``) or still pushing (``lam > 0``), as ``kernel.xpbd_update`` selects them."""
    return (np.asarray(C) < 0) | (np.asarray(lam) > 0)


def warn_if_rank_deficient(name: str, G: np.ndarray, w: np.ndarray, active: np.ndarray | None = None) -> bool:
    """The solver's check of one block (``G`` ``(k, rows, arity, d)``, inverse masses ``w``
    ``(k, arity)``): a :class:`~constraint_lab.errors.RankDeficientWarning` when some of its
    instances cannot be solved for their rank.  ``active`` ``(k, rows)``: the rows in the
    system (:func:`active_rows`, for an inequality; None: every row), the only ones whose
    rank matters -- a box point on a mid-plane has a zero row there, inactive, and moves
    correctly.  Returns whether anything was checked (no active row anywhere: nothing yet)."""
    import warnings

    from ..errors import RankDeficientWarning, user_stacklevel

    counts = None
    if active is not None:
        if not active.any():
            return False
        G = np.where(active[:, :, None, None], G, 0.0)
        counts = active.sum(axis=1)
    rank, measurable = block_ranks(G, w)
    message = rank_message(
        name,
        G.shape[1],
        rank,
        measurable,
        noun="instances",
        where=f"(a block of {len(G)} instance(s) in the solver)",
        active=counts,
    )
    if message:
        warnings.warn(RankDeficientWarning(message), stacklevel=user_stacklevel())
    return True
