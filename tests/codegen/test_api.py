"""``c.codegen(lang, dim)``: defaults, identifiers, and the errors a caller can act on."""

from __future__ import annotations

import re

import codegen_cases
import numpy as np
import pytest
from codegen_support import function_name

import constraint_lab as cl
from constraint_lab.codegen import LANGUAGES, CodegenError, generate


def test_dim_defaults_to_the_last_declared():
    c = codegen_cases.pair_rows
    assert c.codegen() == c.codegen("c", 3) == generate(c, "c", 3)
    assert "2 points in 3D" in c.codegen("python")


@pytest.mark.parametrize("lang", list(LANGUAGES))
def test_header_documents_the_layout(lang):
    src = codegen_cases.pair_rows.codegen(lang, 2)
    assert "Two rows and a vector param" in src  # the docstring
    assert "2 points in 2D (declared dims: 2, 3); 2 rows" in src
    assert re.search(r"param axis = p\[(\.\.\., )?0(\.\.1|:2)\]; param rest = p\[(\.\.\., )?2\]", src)
    assert "dC_r/dx[j] at grad[4*r + j]" in src


@pytest.mark.parametrize(
    ("c", "lang", "expected"),
    [
        (codegen_cases.clash, "c", "sin_"),  # math.h's sin
        (codegen_cases.clash, "python", "sin"),  # fine in Python
        (codegen_cases.builtin_names, "c", "abs_"),  # a GCC builtin
        (codegen_cases.builtin_names, "python", "abs_"),  # the numpy module calls abs()
        (codegen_cases.soft_min, "c", "soft_min_2"),
        (codegen_cases.soft_min, "python", "soft_min_2"),
    ],
)
def test_constraint_names_become_identifiers(c, lang, expected):
    assert function_name(c.codegen(lang, c.dims[0]), lang) == expected


def test_inputs_that_clash_are_renamed():
    src = codegen_cases.clash.codegen("c", 2)
    for line in (
        "const double c_ = p[0];",
        "const double grad_ = p[1];",
        "const double t0 = p[2];",
        "const double fmax_ = p[3];",
        "const double pow_ = p[4];",
        "const double exp_ = p[5];",
    ):
        assert line in src
    assert re.search(r"const double t_0 = ", src)  # temporaries step around the param t0
    py = codegen_cases.clash.codegen("python", 2)
    assert "numpy_ = p[..., 6]" in py and "shape_ = p[..., 7]" in py
    py = codegen_cases.builtin_names.codegen("python", 2)
    assert "max_ = p[..., 0]" in py and "int_ = p[..., 1]" in py
    assert "const double int_ = p[1];" in codegen_cases.builtin_names.codegen("c", 2)


def test_function_override():
    src = codegen_cases.quadric.codegen("c", 2, function="quadric_2d")
    assert function_name(src, "c") == "quadric_2d"
    for bad in ("for", "fabs", "2d", "a-b", "x"):
        with pytest.raises(ValueError, match="cannot name the generated C99 function"):
            codegen_cases.quadric.codegen("c", 2, function=bad)


def test_untraceable_raises_not_traceable():
    with pytest.raises(cl.NotTraceable, match="untraceable.*Python branch"):
        codegen_cases.untraceable.codegen("c")


def test_undeclared_dim_and_unknown_language():
    with pytest.raises(cl.ConstraintError, match="'soft-min.2' is declared for dims 2, not 3"):
        codegen_cases.soft_min.codegen("c", 3)
    with pytest.raises(ValueError, match="unknown codegen language 'fortran'; choose from c, python"):
        codegen_cases.quadric.codegen("fortran")


def test_expression_without_a_c_equivalent_is_codegen_error():
    @cl.constraint(arity=1, dims=(2,))
    def special(a):  # traced only: a sympy function no C library has
        import numpy as np
        import sympy

        # elementwise over the traced batch of one configuration, as ops does it
        return np.frompyfunc(lambda x: sympy.besselj(0, x), 1, 1)(a[..., 0])

    with pytest.raises(CodegenError, match="'special' cannot be written as C99: .*besselj") as info:
        special.codegen("c")
    assert isinstance(info.value, cl.NotTraceable)


def test_param_named_like_a_coordinate_is_its_own_input():
    """The tracer keeps a param named 'a_x' distinct from coordinate x of point 'a'."""

    @cl.constraint(arity=1, dims=(2,))
    def aliased(a, a_x):
        return a[..., 0] - a_x

    namespace: dict = {}
    exec(aliased.codegen("python"), namespace)
    c, grad = namespace["aliased"](np.array([2.0, 5.0]), np.array([0.5]))
    np.testing.assert_allclose(c, [1.5])
    np.testing.assert_allclose(grad, [1.0, 0.0])


def test_source_does_not_depend_on_what_ran_before():
    """Regenerating gives the same bytes (sympy's Dummy symbols would sort by a global count)."""
    import sympy

    from constraint_lab.codegen.program import program

    first = [codegen_cases.gated.codegen(lang, 2) for lang in LANGUAGES]
    program.cache_clear()
    _ = [sympy.Dummy() for _ in range(97)]
    assert [codegen_cases.gated.codegen(lang, 2) for lang in LANGUAGES] == first


def test_shared_condition_is_an_int_in_c():
    src = codegen_cases.gated.codegen("c", 2)
    assert re.search(r"const int t\d+ = .*&&", src)


def test_sympy_failing_past_the_tracer_is_not_traceable():
    """floor has no derivative sympy can print: one NotTraceable, not a printer exception."""

    @cl.constraint(arity=1, dims=(2,))
    def stepped(a):  # traced only
        import sympy

        return sympy.floor(a[0]) * a[1]

    with pytest.raises(cl.NotTraceable, match="'stepped'"):
        stepped.codegen("c")


def _named(*names: str) -> cl.Registry:
    """A registry of one-line springs under ``names`` (plugin sources named after them)."""

    def make(name):
        @cl.constraint(arity=2, name=name, dims=(2,))
        def spring(a, b, rest):
            return cl.ops.norm(a - b) - rest

        return spring

    reg = cl.load(plugins_dir=False, entry_points=False)
    return {name: make(name) for name in names} | {"distance": reg["distance"]}


@pytest.mark.parametrize("lang", list(LANGUAGES))
@pytest.mark.parametrize("names", [("spring-v1", "spring.v1", "spring_v1"), ("hinge.2", "hinge-2"), ("a-b_c", "a_b-c")])
def test_default_function_names_are_one_constraint_s_each(lang, names):
    """Names that become one identifier (``-`` and ``.`` are ``_``): the constraint whose name
    is the identifier keeps it; every other is refused, told which constraint takes it and to
    give --function -- never two functions of one name, silently."""
    registry = _named(*names)
    ident = LANGUAGES[lang].function_name(names[0])
    for name in names:
        c = registry[name]
        if name == ident:
            assert re.search(rf"\b{re.escape(ident)}\(", generate(c, lang, registry=registry))
            continue
        with pytest.raises(ValueError) as caught:
            generate(c, lang, registry=registry)
        owner = ident if ident in names else next(n for n in names if n != name)
        assert str(caught.value) == (
            f"constraint '{name}' would generate the {LANGUAGES[lang].label} function {ident}, which "
            f"constraint '{owner}' generates too (two functions of one name do not link in one engine); "
            "name this one with --function IDENT"
        )
        assert re.search(r"\bmine\(", generate(c, lang, function="mine", registry=registry))


def test_a_name_the_language_reserves_clashes_only_where_it_is_reserved():
    """``sin`` is ``sin_`` in C (math.h's sin) and ``sin`` in Python: beside a constraint
    named ``sin_`` it clashes in C only."""
    registry = _named("sin", "sin_")
    with pytest.raises(
        ValueError, match="constraint 'sin' would generate the C99 function sin_, which constraint 'sin_'"
    ):
        generate(registry["sin"], "c", registry=registry)
    assert "def sin(" in generate(registry["sin"], "python", registry=registry)
    assert "void sin_(" in generate(registry["sin_"], "c", registry=registry)
