"""``codegen.check``: every generator runs what it prints before it returns it.

The wrong programs here are made the way the bug that motivated the check made them -- the
tracer naming two params' symbols alike (``k[0]`` and ``k_0``), so that the trace itself is
wrong -- and by editing a correct source, so that only the printed program is; each must be
refused naming the constraint and the language, in every language this machine can run.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
import sympy
from codegen_support import call_c, compile_shared, flat_inputs, load_python, needs_cc

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.cli import main
from constraint_lab.codegen import check
from constraint_lab.codegen.check import GeneratedCodeMismatch
from constraint_lab.gradients import symbolic

HAS_WARP = importlib.util.find_spec("warp") is not None
needs_warp = [pytest.mark.skipif(not HAS_WARP, reason="warp is not installed"), pytest.mark.xdist_group("warp")]
LANGUAGES = ["python", pytest.param("c", marks=needs_cc), pytest.param("warp", marks=needs_warp)]
LABEL = {"python": "numpy", "c": "C99", "warp": "Warp"}


def vector_and_element():
    """A fresh constraint (the trace cache is per constraint object) with the params that
    collided: the vector ``k`` (elements ``k_0 k_1 k_2``) and the scalar ``k_0``."""

    @cl.constraint(arity=2, dims=(3,))
    def kk(a, b, k: cl.Vector, k_0: cl.Scalar):
        return ops.dot(b - a, k) - k_0

    return kk


@pytest.fixture
def colliding_tracer(monkeypatch):
    """The tracer before symbols were made unique: a name is used as it is, taken or not."""
    monkeypatch.setattr(symbolic, "_symbol", lambda name, taken: sympy.Symbol(name, real=True))


def random_inputs(c, d, rng, n=7):
    X = rng.normal(size=(n, c.arity, d))
    params = {p: rng.normal(size=(n, *spec.resolved_shape(d))) for p, spec in c.param_specs.items()}
    return X, params


@pytest.mark.parametrize("lang", LANGUAGES)
def test_colliding_param_names_generate_code_that_computes_c_error(lang, rng, tmp_path):
    """What the user saw: ``codegen --lang python`` computing -5 where c.error gives -1, C
    that did not compile, Warp dying in clang.  Now each language's program, run here
    independently of the check, gives c.error's values and the exact gradient."""
    c = vector_and_element()
    source = c.codegen(lang, 3)
    X, params = random_inputs(c, 3, rng)
    x, p = flat_inputs(c, 3, X, params)
    if lang == "python":
        values, grad = load_python(source, tmp_path / "kk.py")(x, p)
    elif lang == "c":
        (tmp_path / "kk.c").write_text(source)
        lib = compile_shared([tmp_path / "kk.c"], tmp_path / "kk.so")
        import ctypes

        fn = ctypes.CDLL(str(lib)).kk
        fn.restype = None
        fn.argtypes = [ctypes.POINTER(ctypes.c_double)] * 4
        values, grad = call_c(fn, c, 3, x, p)
    else:
        values, grad = check.run_warp(source, check_kernel(c), x, p)
    np.testing.assert_allclose(values[:, 0], c.error(X, **params), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(grad.reshape(X.shape), c.gradient(X, method="symbolic", **params), rtol=1e-13)


def check_kernel(c):
    from constraint_lab.codegen import warp_module

    return warp_module.make(c, 3, None)


@pytest.mark.parametrize("lang", LANGUAGES)
def test_a_wrong_trace_is_refused_naming_the_constraint_and_language(lang, colliding_tracer):
    with pytest.raises(GeneratedCodeMismatch) as caught:
        vector_and_element().codegen(lang, 3)
    message = str(caught.value)
    assert message.startswith(f"constraint 'kk' (3D): the generated {LABEL[lang]} code ")
    assert message.endswith("; it was not written (a bug of constraint_lab)")
    if lang == "c":  # two inputs printed under one name
        assert "does not compile" in message and "redefinition" in message
    else:
        assert "computes C = " in message and "where c.error gives" in message and "(at 4 of 4 poses)" in message


def test_codegen_refuses_with_exit_4_one_line_and_no_file(colliding_tracer, tmp_path, monkeypatch, capsys):
    plugin = tmp_path / "kk.py"
    plugin.write_text(
        "import constraint_lab as cl\nfrom constraint_lab import ops\n\n"
        "@cl.constraint(arity=2, dims=(3,))\ndef kk(a, b, k: cl.Vector, k_0: cl.Scalar):\n"
        "    return ops.dot(b - a, k) - k_0\n\n@cl.hookimpl\ndef constraint_lab_constraints():\n    return [kk]\n"
    )
    monkeypatch.chdir(tmp_path)
    code = main(["--no-entry-points", "--plugin", str(plugin), "codegen", "kk", "--lang", "python", "--out", "out.py"])
    out, err = capsys.readouterr()
    assert code == 4 and out == ""
    lines = err.strip().splitlines()
    assert (
        len(lines) == 1 and "GeneratedCodeMismatch: constraint 'kk' (3D): the generated numpy code computes" in lines[0]
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kk.py"]


def test_a_printed_gradient_that_is_off_is_refused():
    """The trace is right, the printed program is not: a gradient entry with its sign flipped."""
    c = vector_and_element()
    from constraint_lab.codegen import numpy_module

    k = numpy_module.make_kernel(c, 3, None, numpy_module.LANGUAGE, numpy_module.RESERVED, ascii_only=False)
    source = numpy_module.render(k)
    assert "grad[..., 4] = k_1" in source
    with pytest.raises(GeneratedCodeMismatch, match=r"computes dC/dx\[4\] = .* where the exact gradient is "):
        check.checked(k, source.replace("grad[..., 4] = k_1", "grad[..., 4] = -k_1"), "numpy", check.run_python)
    with pytest.raises(GeneratedCodeMismatch, match="returns C shaped"):
        check.checked(k, source, "numpy", lambda *a: (np.zeros((4, 2)), np.zeros((4, 6))))
    assert check.checked(k, source, "numpy", check.run_python) == source


def test_a_function_that_mixes_its_batch_is_its_error_not_ours():
    """No trace can reproduce a function whose configurations depend on each other: that is
    the constraint's error (exit 2), with the harness's sentence, not an internal error."""

    @cl.constraint(arity=2, dims=(2,))
    def mixing(a, b, rest):
        return ops.norm(b - a) - rest + 0.1 * (a[..., 0] - a[..., 0].mean())

    with pytest.raises(cl.ConstraintError, match="mixing' mixes the configurations of its batch"):
        mixing.codegen("python")


def test_a_function_that_loses_digits_far_from_the_origin_is_not_blamed():
    """Its sampler puts the poses 1e4 from the origin, where the expanded form loses about
    eight digits that the generated code (written in b - a) keeps: agreeing with the exact
    value while the function agrees with it to the report's trace tolerance passes."""

    def far(rng, n, d):
        return 1e4 + rng.normal(size=(n, 2, d))

    @cl.constraint(arity=2, dims=(2,), sampler=far)
    def expanded(a, b, rest):
        return ops.sqrt(ops.dot(b, b) - 2 * ops.dot(a, b) + ops.dot(a, a)) - rest

    assert "def expanded(" in expanded.codegen("python")


def test_params_that_cannot_be_solved_from_a_pose_are_drawn(colliding_tracer):
    """The harness cannot solve ``k_0`` from a pose (C depends on it only through a
    condition); the check then draws the params, and still catches the wrong trace."""

    @cl.constraint(arity=2, dims=(3,))
    def gated(a, b, k: cl.Vector, k_0: cl.Scalar):
        return ops.where(k_0 > 1, ops.dot(b - a, k), b[..., 1] - a[..., 1])

    from constraint_lab.harness.sampling import draw_samples

    with pytest.raises(cl.ConstraintError, match="no value of 'k_0' makes C = 0"):
        draw_samples(gated, 3, check.POSES, check.SEED)

    with pytest.raises(GeneratedCodeMismatch, match="constraint 'gated' \\(3D\\)"):
        gated.codegen("python")


def test_without_a_c_compiler_the_source_is_returned_unchecked(colliding_tracer, monkeypatch):
    monkeypatch.setattr(check, "c_compiler", lambda: None)
    assert "void kk(" in vector_and_element().codegen("c", 3)


@needs_cc
def test_a_compiler_that_builds_nothing_is_no_toolchain(colliding_tracer, monkeypatch):
    monkeypatch.setenv("CC", "false")  # found on PATH, exits 1 for every file
    check._c_toolchain_works.cache_clear()
    try:
        assert "void kk(" in vector_and_element().codegen("c", 3)
    finally:
        check._c_toolchain_works.cache_clear()


@needs_cc
def test_the_compiler_is_cc_unless_cc_names_another(monkeypatch):
    monkeypatch.setenv("CC", "cc -O0")
    assert check.c_compiler() == ["cc", "-O0"]
    monkeypatch.setenv("CC", "no-such-compiler-here")
    assert check.c_compiler()[0] in ("cc", "gcc", "clang")
