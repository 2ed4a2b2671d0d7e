"""The translation of Warp code into SIMD-lane C++ (solver/warp/translate.py).

That the translated lanes give the scalar kernel's bits is ``test_lanes.py`` (every standard
constraint, scheme and method).  Here: how each construct is written -- a condition the same in
every lane stays a C++ ``if``, a per-lane one becomes masked selects; loops are unrolled, and
``wp.static`` reads their variables; a constant argument is baked into its own lambda -- and that
a construct the translation has no form for is refused with one sentence naming the
constraint (its walks then run the scalar kernel: ``test_lanes.py``).
"""

import pytest

wp = pytest.importorskip("warp")
pytestmark = pytest.mark.xdist_group("warp")

from constraint_lab.codegen.program import CodegenError  # noqa: E402
from constraint_lab.solver.warp.translate import FLOAT, INT, LaneTranslation, LaneType, Value  # noqa: E402

F = wp.float64
V = LaneType(FLOAT, True)
Vec3 = wp.types.vector(length=3, dtype=wp.float64)
STEPS = (1.0, 2.0, 4.0)


def lanes(fn, *types: LaneType) -> tuple[LaneTranslation, str]:
    t = LaneTranslation("probe")
    call = t.call(fn, [Value(f"a{k}", tp) for k, tp in enumerate(types)])
    return t, "\n".join(t.lambdas) + "\n" + call.code


@wp.func
def clamp_per_lane(x: F, limit: F, mode: int):
    y = x
    if mode != 0:  # the same in every lane
        y = x * F(2.0)
    if y > limit:  # per lane
        y = limit
    else:
        y = -y
    return y


def test_a_condition_of_every_lane_stays_an_if_and_one_per_lane_becomes_selects():
    _, code = lanes(clamp_per_lane, V, V, LaneType(INT, False))
    assert "if ((a_mode != 0)) {" in code
    assert "v_y = L_where(" in code and "(~t" in code  # the else branch under the inverted mask
    assert "if ((v_y > a_limit))" not in code


@wp.func
def unrolled(x: Vec3):
    total = F(0.0)
    for k in range(3):
        total = total + x[k] * F(wp.static(STEPS[k]))
    return total


def test_loops_are_unrolled_and_static_reads_their_variable():
    _, code = lanes(unrolled, LaneType("vec", True, 3, FLOAT))
    assert "for (" not in code.split("return")[0].split("{", 1)[1]  # no C++ loop left
    assert "a_x.v[2] * 4.0" in code


@wp.func
def pick(x: Vec3, j: int):
    return x[j]


@wp.func
def picks(x: Vec3):
    return pick(x, 0) + pick(x, 2)


def test_a_constant_argument_is_baked_into_a_lambda_of_its_own():
    t, code = lanes(picks, LaneType("vec", True, 3, FLOAT))
    assert "a_x.v[0]" in code and "a_x.v[2]" in code
    assert sum(1 for lam in t.lambdas if "_pick = " in lam) == 2


@wp.func
def loops_until(x: F):
    y = x
    while y > F(1.0):
        y = y * F(0.5)
    return y


@wp.func
def returns_early(x: F):
    if x > F(0.0):
        return x
    return -x


@wp.func
def adds_atomically(a: wp.array(dtype=F), x: F):
    wp.atomic_add(a, 0, x)
    return x


@pytest.mark.parametrize(
    "fn, what",
    [
        (loops_until, "statement While"),
        (returns_early, "return inside a condition"),
        (adds_atomically, "Warp function wp.atomic_add"),
    ],
)
def test_what_the_translation_has_no_form_for_is_one_sentence(fn, what):
    args = [V] if fn is not adds_atomically else [LaneType("array", dtype=F), V]
    with pytest.raises(CodegenError) as err:
        lanes(fn, *args)
    assert str(err.value).startswith("constraint 'probe' cannot be written as Warp lanes: the lane translation has no ")
    assert what in str(err.value)
