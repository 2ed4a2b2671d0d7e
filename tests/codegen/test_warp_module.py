"""The generated Warp module: matches the 40-digit reference, self-contained, its ``@wp.func``s
callable from a user's own kernel.

Warp compiles one module at a time (seconds each), so every case goes into ONE module: the
generated sources, each with its own function name, concatenated into one file, plus a user
kernel that calls the ``@wp.func``s directly.  The compiled module is disk-cached by Warp.
The sources come from the printer itself (:func:`printed`): ``c.codegen("warp")`` would build
and run each one on its own first (``codegen.check``), a compile per case; that it returns
the printer's text is tested once here, the check itself in ``test_check.py``.
"""

from __future__ import annotations

import ast
import importlib.util
import sys

import codegen_cases
import numpy as np
import pytest
from codegen_support import (
    all_cases,
    assert_batch_matches_the_reference,
    assert_exact_far_from_the_origin,
    assert_matches,
    case_id,
    configurations,
    far_cases,
    flat_inputs,
    reference,
)

import constraint_lab as cl
from constraint_lab.codegen import warp_module
from constraint_lab.codegen.program import identifier

wp = pytest.importorskip("warp")
pytestmark = pytest.mark.xdist_group("warp")  # with -n --dist loadgroup one worker compiles
# the Warp modules (once each) instead of every worker compiling all of them at once

CASES = all_cases()


def printed(c: cl.Constraint, d: int, function: str | None = None) -> str:
    """What ``c.codegen("warp", d, function=...)`` returns once its check has passed."""
    return warp_module.render(warp_module.make(c, d, function))


USER_KERNEL = '''

@wp.kernel
def user_kernel(x: wp.array(dtype={f}_x), p: wp.array(dtype={f}_p), c: wp.array(dtype={f}_c),
                grad: wp.array(dtype={f}_grad)):
    """How a user calls the functions from their own kernel: value and gradient apart."""
    i = wp.tid()
    c[i] = {f}_value(x[i], p[i])
    grad[i] = {f}_gradient(x[i], p[i])
'''


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """``(module, names)``: every case in one imported module; ``names[(name, d)]`` is its
    function's name."""
    wp.config.quiet = True
    taken: set[str] = set()
    names, parts = {}, []
    for c, d in CASES:
        names[c.name, d] = identifier(f"{c.name}_{d}d", taken, ascii_only=True)
        parts.append(printed(c, d, function=names[c.name, d]))
    parts.append(USER_KERNEL.format(f=names["pair_rows", 3]))
    path = tmp_path_factory.mktemp("warp_codegen") / "cl_codegen_cases.py"
    path.write_text("\n\n".join(parts))
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module  # Warp resolves a kernel's module by name
    spec.loader.exec_module(module)
    yield module, names
    sys.modules.pop(path.stem, None)


@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_values_and_gradients_match_the_reference(generated, case):
    module, names = generated
    c, d = case
    assert_batch_matches_the_reference(getattr(module, names[c.name, d]), c, d)


@pytest.mark.parametrize("case", far_cases(), ids=case_id)
def test_exact_far_from_the_origin(generated, case):
    """1e4 and 1e6 from the origin the Warp functions keep every digit (they work in b - a)."""
    module, names = generated
    c, d = case
    fn = getattr(module, names[c.name, d])
    assert_exact_far_from_the_origin(c, d, lambda x, p: fn(x, p)[1])


def test_the_generated_module_compiles_for_cuda(generated):
    """``codegen --lang warp`` ships a constraint into a GPU engine: the module of every case
    (each one's batch kernel, and a user's kernel calling the funcs) compiles to PTX with
    Warp's bundled NVRTC, on this machine without a GPU (:mod:`warp_cuda`)."""
    from warp_cuda import cuda_kernel_names, nvrtc_arch

    arch = nvrtc_arch()
    if arch is None:
        pytest.skip("this Warp has no NVRTC to compile for CUDA")
    module, names = generated
    kernels = cuda_kernel_names(module.__name__, arch)
    assert {f"{f}_kernel" for f in names.values()} | {"user_kernel"} <= kernels


def test_only_warp_and_numpy_are_imported():
    for c, d in CASES:
        tree = ast.parse(printed(c, d))
        imports = [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))]
        assert sorted(a.name for n in imports for a in n.names) == ["numpy", "warp"], c.name


def test_source_is_deterministic():
    """The same (constraint, dim) always gives the same text: Warp's kernel cache keys on it."""
    c = codegen_cases.every_op
    assert c.codegen("warp", 3) == c.codegen("warp", 3) == printed(c, 3)


def test_funcs_from_a_user_kernel(generated):
    """``f_value`` and ``f_gradient`` called from another kernel agree with ``f``."""
    module, names = generated
    f = names["pair_rows", 3]
    c, d = codegen_cases.pair_rows, 3
    X, params = configurations(c, d)
    x, p = flat_inputs(c, d, X, params)
    n = len(x)
    out_c = wp.empty(n, dtype=getattr(module, f + "_c"))
    out_g = wp.empty(n, dtype=getattr(module, f + "_grad"))
    wp.launch(
        module.user_kernel,
        dim=n,
        inputs=[
            wp.array(x, dtype=getattr(module, f + "_x")),
            wp.array(p, dtype=getattr(module, f + "_p")),
            out_c,
            out_g,
        ],
    )
    values, grad = getattr(module, f)(x, p)
    np.testing.assert_array_equal(out_c.numpy(), values)
    np.testing.assert_array_equal(out_g.numpy(), grad)


def test_leading_axes_broadcast_params_and_one_configuration(generated):
    module, names = generated
    c, d = codegen_cases.pair_rows, 3
    fn = getattr(module, names[c.name, d])
    X, params = configurations(c, d)
    x, p = flat_inputs(c, d, X[:6], {k: np.asarray(v)[:6] for k, v in params.items()})
    p_shared = p[0]
    values, grad = fn(x.reshape(2, 3, -1), p_shared)
    assert values.shape == (2, 3, 2) and grad.shape == (2, 3, 2 * 2 * d)
    shared = {"axis": p_shared[:d], "rest": p_shared[d]}
    assert_matches(c, values.reshape(6, -1), grad.reshape(6, -1), *reference(c, d, X[:6], shared))
    one_value, one_grad = fn(x[4], p_shared)
    assert one_value.shape == (2,) and np.array_equal(one_grad, grad[1, 1])
    empty_value, empty_grad = fn(np.zeros((0, 2 * d)), p_shared)
    assert empty_value.shape == (0, 2) and empty_grad.shape == (0, 4 * d)


def test_no_params_accepts_none(generated):
    module, names = generated
    c = codegen_cases.soft_min
    X, params = configurations(c, 2)
    x, _ = flat_inputs(c, 2, X, params)
    values, grad = getattr(module, names[c.name, 2])(x, None)
    assert_matches(c, values, grad, *reference(c, 2, X, params))


def test_wrong_shapes_are_one_sentence(generated):
    module, names = generated
    fn = getattr(module, names["quadric", 2])
    with pytest.raises(
        ValueError, match=r"quadric_2d: x must be shaped \(\.\.\., 4\) \(2 points in 2D\), got \(5, 3\)"
    ):
        fn(np.zeros((5, 3)), np.zeros(5))
    with pytest.raises(ValueError, match=r"p must be shaped \(\.\.\., 5\)"):
        fn(np.zeros((5, 4)), np.zeros((5, 4)))


def test_steps_at_zero_and_nan(generated):
    """sign(0) = 0, Heaviside(0) = 1/2 as in sympy; NaN stays NaN (as in the other languages)."""
    module, names = generated
    fn = getattr(module, names["steps", 2])
    values, grad = fn(np.array([[0.0, 0.0], [-2.0, 3.0], [np.nan, np.nan]]))
    np.testing.assert_array_equal(grad[:2], [[0.0, 0.5], [-1.0, 1.0]])
    np.testing.assert_array_equal(values[:2, 0], [0.0, 5.0])
    assert np.isnan(values[2]).all() and np.isnan(grad[2]).all()


def test_untraceable_is_not_traceable():
    with pytest.raises(cl.NotTraceable, match="'untraceable' cannot be traced"):
        codegen_cases.untraceable.codegen("warp", 2)
