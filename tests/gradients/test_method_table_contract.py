"""The method table's facts against the docs and against Taylor's theorem (methods.py mutation
survivors): the truncation order each stencil really has, the evaluations and expected orders
of `docs/report.md`, the error limits of `docs/ci.md`, the flags, what a `Method` refuses, and
the table's names, legends and order."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from constraint_lab.gradients import METHODS, Method, quotients
from constraint_lab.gradients.methods import MethodTable

DOCS = Path(__file__).resolve().parents[2] / "docs"


def moments(m: Method, upto: int) -> list[float]:
    """``sum_i w_i o_i^j`` (+ the base weight for ``j = 0``), ``j = 0 .. upto``: by Taylor,
    ``sum_i w_i f(x + o_i h) / h = sum_j f^(j)(x) h^(j-1) / j! * moment_j``, so the quotient is
    ``f'(x) + O(h^p)`` exactly when moment 1 is 1 and moments 0, 2 .. p are 0."""
    out = []
    for j in range(upto + 1):
        s = sum(w * o**j for w, o in zip(m.weights, m.offsets)) + (m.base_weight if j == 0 else 0.0)
        out.append(complex(s).real)  # complex step: the real part (Re(-i f(x + ih)) / h)
    return out


@pytest.mark.parametrize("name", METHODS.fd)
def test_each_stencil_has_exactly_the_order_of_the_table(name):
    m = METHODS[name]
    mom = moments(m, m.order + 1)
    assert mom[1] == pytest.approx(1.0, abs=1e-12), name
    for j in [0, *range(2, m.order + 1)]:
        assert abs(mom[j]) < 1e-12, (name, j)
    # and not one order more: the first term Taylor leaves is h^order
    assert abs(mom[m.order + 1]) > 1e-8, name  # extrapolated: 2^-20 (its steps are h / 2^i)


def _documented(field: str) -> dict[str, str]:
    """``method -> value`` in the row ``field`` of docs/report.md's per-method table."""
    row = next(line for line in (DOCS / "report.md").read_text().splitlines() if line.startswith(f"| `{field}` |"))
    return dict(re.findall(r"(forward|central|complex|richardson|extrapolated) (\d+|`[^`]+`)", row))


def test_expected_orders_and_evaluations_are_those_of_docs_report():
    orders = _documented("expected_order")
    assert {n: int(v) for n, v in orders.items()} == {n: METHODS[n].order for n in METHODS.fd}
    evaluations = _documented("evaluations")
    assert set(evaluations) == set(METHODS.fd)
    for name, formula in evaluations.items():  # `k + 1`, `2k`, ... with k = arity d
        python = re.sub(r"(\d)k", r"\1 * k", formula.strip("`"))
        for arity, d in ((1, 1), (1, 3), (2, 3), (3, 2), (4, 3)):
            expected = eval(python, {"k": arity * d})
            assert METHODS[name].evaluations(arity, d) == expected, (name, arity, d, formula)


def test_forward_differences_count_the_base_evaluation_once():
    # an odd number of coordinates: k + 1, not k | 1
    assert METHODS["forward"].evaluations(1, 3) == 4
    assert METHODS["forward"].evaluations(3, 3) == 10
    assert METHODS["central"].evaluations(1, 3) == 6  # no base evaluation


def test_error_limits_are_those_of_docs_ci():
    text = (DOCS / "ci.md").read_text()
    documented = {}
    for label, name in (
        ("forward", "forward"),
        ("central", "central"),
        ("Richardson", "richardson"),
        ("complex-step", "complex"),
    ):
        value = re.search(rf"^\| {label} median error \| ≤ ([0-9e.-]+) \|", text, re.M).group(1)
        documented[name] = float(value)
    assert documented == {n: METHODS[n].error_limit for n in documented}
    # extrapolated (not in that table): between Richardson's and complex step's, as its
    # attainable error (~1e-14) sits between theirs
    assert METHODS["complex"].error_limit < METHODS["extrapolated"].error_limit < METHODS["richardson"].error_limit


def test_the_flags_of_each_method():
    flags = {
        n: (
            METHODS[n].base,
            METHODS[n].dtype is complex,
            METHODS[n].analytic_only,
            METHODS[n].adaptive_order,
            METHODS[n].binary_step,
        )
        for n in METHODS.fd
    }
    assert flags == {
        "forward": (True, False, False, False, False),
        "central": (False, False, False, False, False),
        "complex": (False, True, True, False, False),
        "richardson": (False, False, False, False, False),
        # picks its level per coordinate (its observed order is not judged) and steps by
        # powers of two (docs/report.md: "1/8 (rounded to a power of two)")
        "extrapolated": (False, False, False, True, True),
    }
    assert METHODS["symbolic"].exact and not METHODS["symbolic"].offsets


def test_the_extrapolation_stencil_is_five_central_pairs_halving_the_step_and_a_fallback():
    shift = quotients.FALLBACK_SHIFT
    h = [2.0**-i for i in range(quotients.EXTRAPOLATION_STEPS)] + [2.0**-shift, 2.0 ** -(shift + 1)]
    assert quotients.EXTRAPOLATION_STEPS == 5 and shift == 13
    assert METHODS["extrapolated"].offsets == tuple(o for s in h for o in (s, -s))
    # the smaller fallback pair's relative step, h / 2^14 with h = L/8 to a power of two,
    # brackets central differences' own (eps^(1/3) ~ 6.1e-6)
    low, high = 0.125 / 2**0.5 / 2**14, 0.125 * 2**0.5 / 2**14
    assert low < METHODS["central"].default_step < high
    assert METHODS["extrapolated"].default_step == 0.125


def test_full_table_weights_reach_order_ten_at_a_large_step():
    # at h = 1/2 the central pairs err by ~h^2 / 6; only the full Richardson table of the
    # right ratios (4^level) brings exp' down to rounding
    m = METHODS["extrapolated"]
    x, h = 0.3, 0.5
    D = np.dot(m.weights, np.exp(x + np.array(m.offsets) * h)) / h
    assert abs(D - math.exp(x)) < 1e-13


FACTS = dict(
    name="half",
    label="half",
    color="k",
    marker="o",
    offsets=(1.0,),
    weights=(1.0,),
    base=True,
    base_weight=-1.0,
    default_step=1e-8,
    order=1,
    error_limit=1e-5,
    combine=quotients.forward,
)
"""A forward-difference method with every fact given."""


def _fd(**changes):
    return Method(**{**FACTS, **changes})


@pytest.mark.parametrize(
    "changes, problem",
    [
        ({"offsets": (), "weights": ()}, "offsets"),
        ({"weights": (1.0, 2.0)}, "weights matching the offsets"),
        ({"weights": ()}, "weights matching the offsets"),
        ({"offsets": (1.0, -1.0)}, "weights matching the offsets"),
        ({"default_step": 0.0}, "a positive finite default_step"),
        ({"default_step": -1e-8}, "a positive finite default_step"),
        ({"default_step": math.inf}, "a positive finite default_step"),
        ({"default_step": math.nan}, "a positive finite default_step"),
        ({"order": 0}, "a positive order"),
        ({"order": -1}, "a positive order"),
        ({"error_limit": 0.0}, "a positive finite error_limit"),
        ({"error_limit": -1e-5}, "a positive finite error_limit"),
        ({"error_limit": math.inf}, "a positive finite error_limit"),
        ({"error_limit": math.nan}, "a positive finite error_limit"),
        ({"combine": None}, "a combine function"),
    ],
)
def test_a_method_lacking_one_fact_is_refused_naming_it(changes, problem):
    with pytest.raises(ValueError, match=rf"^gradient method 'half' needs {re.escape(problem)}$"):
        _fd(**changes)


@pytest.mark.parametrize("left_out", ["default_step", "order", "error_limit", "combine"])
def test_a_fact_left_out_is_refused_not_defaulted(left_out):
    # the defaults (NaN, 0, None) are no value an FD method may have: downstream code would
    # skip it silently (no theory limit, no default step)
    base = {k: v for k, v in FACTS.items() if k != left_out}
    with pytest.raises(
        ValueError,
        match=rf"^gradient method 'half' needs [a-z ]*{left_out}"
        if left_out != "combine"
        else "needs a combine function$",
    ):
        Method(**base)


def test_a_method_lacking_several_facts_names_each_in_order():
    with pytest.raises(ValueError, match="needs a positive order, a positive finite error_limit, a combine function$"):
        _fd(order=0, error_limit=0.0, combine=None)


def test_the_smallest_facts_are_accepted():
    m = _fd(default_step=5e-324, order=1, error_limit=5e-324)
    assert m.default_step == 5e-324 and m.evaluations(2, 3) == 7
    assert Method("exact", "exact", color="k", marker="", exact=True).exact  # no stencil needed


def test_legends_and_styles():
    assert METHODS["symbolic"].legend == "exact (symbolic)"
    assert METHODS["forward"].legend == "forward"
    assert METHODS.legend("symbolic") == "exact (symbolic)" and METHODS.legend("central") == "central"
    assert METHODS.legend("newer") == "newer"  # a method of another version: its name
    assert METHODS.style("central") == {"color": "#1f77b4", "marker": "s", "linestyle": "-"}
    assert METHODS.style("symbolic") == {"color": "black", "marker": "", "linestyle": "--"}
    assert METHODS.style("newer") == {"color": "grey", "marker": "x", "linestyle": "-"}


def test_the_table_keeps_finite_differences_first_and_the_exact_method_last():
    assert tuple(METHODS) == ("forward", "central", "complex", "richardson", "extrapolated", "symbolic")
    assert METHODS.fd == ("forward", "central", "complex", "richardson", "extrapolated")
    assert len(METHODS) == 6 and "symbolic" in METHODS and "backward" not in METHODS
    table = MethodTable((METHODS["symbolic"], METHODS["central"]))
    late = _fd()
    table.register(late)
    assert tuple(table) == ("central", "half", "symbolic") and table.fd == ("central", "half")
    assert repr(table) == "MethodTable(central, half, symbolic)"
    assert table.unknown("x") == "unknown gradient method 'x'; choose from central, half, symbolic"
    table.unregister("half")
    assert tuple(table) == ("central", "symbolic") and table.fd == ("central",)
    with pytest.raises(KeyError):
        table["half"]


def test_only_a_method_can_be_registered():
    table = MethodTable(())
    for bad in ("central", {"name": "x"}, None):
        with pytest.raises(TypeError, match="a gradient method must be a Method, got"):
            table.register(bad)
    assert len(table) == 0 and table.fd == ()
    with pytest.raises(ValueError, match="gradient method 'central' is already registered"):
        MethodTable((METHODS["central"], METHODS["central"]))


def test_a_method_is_frozen_and_hashable():
    import dataclasses

    m = METHODS["central"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.default_step = 1e-3  # every reader shares the one table entry
    assert m.default_step == METHODS["central"].default_step
    assert len({m, METHODS["forward"], m}) == 2
