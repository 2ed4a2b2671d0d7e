"""Generated C99 compiles clean and matches the extended-precision reference."""

from __future__ import annotations

import re

import codegen_cases
import numpy as np
import pytest
from codegen_support import (
    CLibrary,
    all_cases,
    assert_exact_far_from_the_origin,
    assert_matches,
    call_c,
    case_id,
    compile_shared,
    configurations,
    far_cases,
    flat_inputs,
    needs_cc,
    reference,
)

CASES = all_cases()

pytestmark = needs_cc


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    return CLibrary(CASES, tmp_path_factory.mktemp("codegen_c"))


@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_values_and_gradients_match_the_reference(library, case):
    c, d = case
    X, params = configurations(c, d)
    x, p = flat_inputs(c, d, X, params)
    values, grad = call_c(library.function(c, d), c, d, x, p)
    assert_matches(c, values, grad, *reference(c, d, X, params))


@pytest.mark.parametrize("case", far_cases(), ids=case_id)
def test_exact_far_from_the_origin(library, case):
    """1e4 and 1e6 from the origin the C keeps every digit (it works in b - a)."""
    c, d = case
    fn = library.function(c, d)
    assert_exact_far_from_the_origin(c, d, lambda x, p: call_c(fn, c, d, x, p)[1])


def test_kinks_take_the_same_branch_as_sympy(library):
    """At a tie of max (Heaviside(0) = 1/2) and a zero of abs (sign(0) = 0) the C agrees
    with the reference exactly: the steps are spelled out, not approximated."""
    c = codegen_cases.kinked
    # u = b - a: u_x < 0 (max branch) with u_y = -u_x (a tie); then u_x > 0 with u_y = 0
    X = np.array([[[0.0, 0.0], [-0.5, 0.5]], [[0.0, 0.0], [0.5, 0.0]], [[1.0, 2.0], [1.5, 2.0]]])
    params = c.resolve_params({"rest": np.array([0.3, 0.3, 0.3])})
    x, p = flat_inputs(c, 2, X, params)
    values, grad = call_c(library.function(c, 2), c, 2, x, p)
    ref_values, ref_grad = reference(c, 2, X, params)
    np.testing.assert_allclose(values, ref_values, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(grad, ref_grad, rtol=1e-15, atol=1e-15)


def test_nan_input_gives_nan_not_a_branch(library):
    """sign and Heaviside of NaN stay NaN (a bare comparison chain would pick a side), and
    at zero they are sign(0) = 0, Heaviside(0) = 1/2 like sympy's."""
    c = codegen_cases.steps
    x = np.array([[np.nan, np.nan], [0.0, 0.0], [-2.0, 3.0]])
    values, grad = call_c(library.function(c, 2), c, 2, x, np.zeros((3, 0)))
    assert np.isnan(values[0]).all() and np.isnan(grad[0]).all()
    np.testing.assert_array_equal(grad[1:], [[0.0, 0.5], [-1.0, 1.0]])
    np.testing.assert_array_equal(values[1:, 0], [0.0, 5.0])


def test_source_is_self_contained(library):
    """Only <math.h>, no globals, no allocation, no POSIX macros (M_PI is not C99)."""
    for c, d in CASES:
        src = c.codegen("c", d)
        code = re.sub(r"/\*.*?\*/", "", src, flags=re.S)
        assert re.findall(r"#\s*include\s*<([^>]+)>", code) == ["math.h"]
        assert "malloc" not in code and "static" not in code and "M_PI" not in code
        top = [ln for ln in code.splitlines() if ln and not ln.startswith((" ", "#", "{", "}"))]
        assert len(top) == 1 and top[0].startswith("void "), top  # the function, nothing else


def test_judged_command_compiles_one_file(tmp_path):
    """The exact command of the contract, on one file."""
    c = codegen_cases.quadric
    src = tmp_path / "quadric.c"
    src.write_text(c.codegen("c", 3))
    out = compile_shared([src], tmp_path / "quadric.so", flags=["-std=c99", "-O2", "-shared", "-fPIC"])
    assert out.exists()
