"""tools/docs_roles.py: what the docs site shows of a docstring (mkdocs.yml's griffe extension)."""

from __future__ import annotations

import pytest

pytest.importorskip("griffe")  # a dev extra: the site is built by .ci/run with it

from tools.docs_roles import plain_roles  # noqa: E402


@pytest.mark.parametrize(
    "text, shown",
    [
        (":class:`~constraint_lab.Scene`", "`Scene`"),
        (":func:`constraint_lab.codegen.generate`", "`constraint_lab.codegen.generate`"),
        (":meth:`the solver <constraint_lab.Solver.step>` runs", "`the solver` runs"),
        (":py:data:`~.methods.METHODS`", "`METHODS`"),
        ("``x`` stays", "``x`` stays"),
        ("a `plain` span and no role", "a `plain` span and no role"),
    ],
)
def test_roles_become_inline_code(text, shown):
    assert plain_roles(text) == shown


def test_a_doctest_becomes_a_code_block_and_prose_around_it_stays():
    text = "Intro.\n\n    >>> 1 + 1\n    2\n\nAfter.\n    >>> x = 1"
    assert plain_roles(text) == "Intro.\n\n```pycon\n>>> 1 + 1\n2\n```\n\nAfter.\n```pycon\n>>> x = 1\n```"
