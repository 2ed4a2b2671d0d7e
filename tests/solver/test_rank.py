"""solver/rank.py: the rank of ``J W J^T`` per instance, which instances can be measured, and
the warning sentence (docstrings of block_ranks, rank_message, warn_if_rank_deficient)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from constraint_lab.errors import RankDeficientWarning
from constraint_lab.solver.rank import RANK_RTOL, block_ranks, rank_message, warn_if_rank_deficient


def gradient(*rows):
    """One instance's ``(1, rows, arity, d)`` gradient from rows given as ``(arity, d)`` lists."""
    return np.array([rows], dtype=float)


def test_independent_rows_have_full_rank_and_dependent_ones_do_not():
    full = gradient([[1.0, 0.0], [0.0, 0.0]], [[0.0, 1.0], [0.0, 0.0]])
    twice = gradient([[1.0, 2.0], [0.0, 0.0]], [[-2.0, -4.0], [0.0, 0.0]])
    rank, measurable = block_ranks(np.concatenate([full, twice]))
    assert rank.tolist() == [2, 1] and measurable.tolist() == [True, True]
    three = np.zeros((1, 3, 1, 3))
    three[0, :, 0] = np.eye(3)
    assert block_ranks(three)[0].tolist() == [3]


def test_the_inverse_masses_weigh_each_particle():
    # one row per particle: pinning either leaves a zero row
    G = gradient([[1.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 1.0]])
    assert block_ranks(G)[0].tolist() == [2]  # None: unit masses
    assert block_ranks(G, np.array([[1.0, 1.0]]))[0].tolist() == [2]
    assert block_ranks(G, np.array([[0.5, 3.0]]))[0].tolist() == [2]
    assert block_ranks(G, np.array([[1.0, 0.0]]))[0].tolist() == [1]
    assert block_ranks(G, np.array([[0.0, 1.0]]))[0].tolist() == [1]
    rank, measurable = block_ranks(G, np.array([[0.0, 0.0]]))
    assert measurable.tolist() == [False]  # J W J^T is zero: not measurable


def test_an_eigenvalue_below_rtol_times_the_largest_counts_as_zero():
    G = gradient([[1.0, 0.0]], [[0.0, 1e-6]])  # J J^T = diag(1, 1e-12)
    assert block_ranks(G)[0].tolist() == [1]  # 1e-12 < RANK_RTOL = 1e-10
    assert block_ranks(G, rtol=1e-13)[0].tolist() == [2]
    big = G * 1e100  # relative to the largest eigenvalue, not absolute
    assert block_ranks(big)[0].tolist() == [1]
    assert block_ranks(big, rtol=1e-13)[0].tolist() == [2]
    assert RANK_RTOL == 1e-10
    just_above = gradient([[1.0, 0.0]], [[0.0, 2e-5]])  # 4e-10 > 1e-10: counts
    assert block_ranks(just_above)[0].tolist() == [2]


def test_an_eigenvalue_exactly_at_rtol_times_the_largest_counts_as_zero():
    # the docstring: "at or below"; powers of two make the eigenvalues exact
    G = gradient([[1.0, 0.0]], [[0.0, 2.0**-20]])  # J J^T = diag(1, 2^-40)
    assert block_ranks(G, rtol=2.0**-40)[0].tolist() == [1]
    assert block_ranks(G, rtol=2.0**-41)[0].tolist() == [2]


def test_a_zero_or_non_finite_matrix_is_not_measurable_and_leaves_the_others_alone():
    good = gradient([[1.0, 0.0]], [[0.0, 1.0]])
    zero = np.zeros_like(good)
    nan = good.copy()
    nan[0, 1, 0, 1] = np.nan
    inf = good.copy()
    inf[0, 0, 0, 0] = np.inf
    huge = good * 1e200  # finite, but J J^T overflows
    G = np.concatenate([good, zero, nan, good, inf, huge])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning from the overflow or eigvalsh
        rank, measurable = block_ranks(G)
    assert measurable.tolist() == [True, False, False, True, False, False]
    assert rank[measurable].tolist() == [2, 2]
    assert rank_message("c", 2, rank, measurable, where="here") is None


def test_the_message_counts_the_rank_deficient_measurable_instances_and_names_the_lowest_rank():
    rank = np.array([3, 1, 2, 0, 2])
    measurable = np.array([True, True, True, False, True])  # the rank-0 one is not measured
    message = rank_message("wedge", 3, rank, measurable, where="(3D) somewhere")
    assert message.startswith(
        "constraint 'wedge' (3D) somewhere: its 3 rows have rank 1 at 3 of 4 configurations (J W J^T is singular)"
    )
    assert "fewer rows" in message and "scalar form" in message and "pin fewer" in message
    assert rank_message("wedge", 3, rank, measurable, where="x", noun="instances").startswith(
        "constraint 'wedge' x: its 3 rows have rank 1 at 3 of 4 instances"
    )
    assert rank_message("wedge", 2, np.array([2, 2]), np.array([True, True]), where="x") is None
    assert rank_message("wedge", 2, np.array([1, 2]), np.array([False, True]), where="x") is None
    assert rank_message("wedge", 2, np.array([1, 1]), np.array([True, True]), where="x").startswith(
        "constraint 'wedge' x: its 2 rows have rank 1 at 2 of 2 "
    )


def test_the_solver_check_warns_for_a_singular_block_and_not_for_a_regular_one():
    good = gradient([[1.0, 0.0], [0.0, 0.0]], [[0.0, 1.0], [0.0, 0.0]])
    bad = gradient([[1.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 1.0]])  # a row on particle 1
    G = np.concatenate([good, bad, good])
    w = np.array([[1.0, 1.0], [1.0, 0.0], [1.0, 1.0]])  # particle 1 of the second one pinned
    with pytest.warns(RankDeficientWarning) as caught:
        warn_if_rank_deficient("pair", G, w)
    assert len(caught) == 1
    assert str(caught[0].message).startswith(
        "constraint 'pair' (a block of 3 instance(s) in the solver): its 2 rows have rank 1 at 1 of 3 instances"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn_if_rank_deficient("pair", G, np.ones((3, 2)))


def test_only_the_active_rows_of_an_inequality_count():
    """A zero row that is inactive (a box point on a mid-plane) is out of the system: no
    warning.  The same row active is a singular system: a warning naming the active rows.
    No active row anywhere: nothing is checked (False), so the solver checks again later."""
    G = gradient([[1.0, 0.0]], [[0.0, 0.0]])  # row 1 is zero
    w = np.ones((1, 1))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert warn_if_rank_deficient("box", G, w, active=np.array([[True, False]])) is True
        assert warn_if_rank_deficient("box", G, w, active=np.array([[False, False]])) is False
    with pytest.warns(RankDeficientWarning, match=r"its 2 active rows \(of 2\) have rank 1 at 1 of 1 instances"):
        warn_if_rank_deficient("box", G, w, active=np.array([[True, True]]))
    message = rank_message("box", 3, np.array([1, 2]), np.array([True, True]), where="x", active=np.array([1, 3]))
    assert message.startswith("constraint 'box' x: its 3 active rows (of 3) have rank 2 at 1 of 2 configurations")
    assert rank_message("box", 3, np.array([1, 2]), np.array([True, True]), where="x", active=np.array([1, 2])) is None
