"""authoring/delegates.py: the constraint's upper-layer methods go through delegates that the
package binds on import (docs/architecture.md, "The rule")."""

from __future__ import annotations

import numpy as np
import pytest

import constraint_lab as cl
from constraint_lab import ops
from constraint_lab.authoring.delegates import DELEGATES, Delegate


@cl.constraint(arity=2)
def distance(a, b, rest):
    return ops.norm(a - b) - rest


def test_an_unbound_delegate_says_who_should_have_bound_it():
    d = Delegate("frobnicate", "frob")
    assert "unbound" in repr(d)
    with pytest.raises(RuntimeError) as info:
        d(1, 2)
    assert str(info.value) == (
        "Constraint.frobnicate is done by constraint_lab.frob, which constraint_lab/__init__.py "
        "binds on import; nothing has bound it"
    )


def test_a_bound_delegate_passes_its_arguments_through():
    d = Delegate("twice", "arith")
    d.bind(lambda x, *, k=1: 2 * x * k)
    assert d(3, k=5) == 30
    assert "<lambda>" in repr(d)


def test_import_constraint_lab_binds_every_delegate():
    assert [d.name for d in DELEGATES] == ["gradient", "symbolic", "nonanalytic", "codegen"]
    assert all("unbound" not in repr(d) for d in DELEGATES)


def test_the_methods_give_what_their_layers_give():
    """``c.gradient`` / ``c.symbolic`` / ``c.nonanalytic`` / ``c.codegen`` are thin: each is
    the layer's own function applied to the constraint."""
    from constraint_lab.codegen import generate
    from constraint_lab.gradients import gradient
    from constraint_lab.gradients.finite import nonanalytic_ops
    from constraint_lab.gradients.symbolic import traced

    X = np.array([[0.0, 0.0], [3.0, 4.0]])
    params = {"rest": np.array([1.0])}
    for method in ("central", None):
        np.testing.assert_array_equal(distance.gradient(X, method=method, rest=1.0), gradient(distance, X, params)[0])
    np.testing.assert_allclose(distance.gradient(X, rest=1.0), [[-0.6, -0.8], [0.6, 0.8]], rtol=1e-9)
    assert distance.symbolic(2) is traced(distance, 2)
    assert distance.nonanalytic == nonanalytic_ops(distance)
    assert distance.codegen("python", 2) == generate(distance, "python", 2)


def test_a_nan_gradient_names_the_default_method_when_none_was_given():
    @cl.constraint(arity=2)
    def cusp(a, b):
        return ops.sqrt(a[..., 0] - b[..., 0])  # C = 0 at a = b; a central step leaves the domain

    with pytest.raises(cl.ConstraintError, match="the central gradient is NaN or inf"):
        cusp.gradient(np.zeros((2, 2)), method=None)
