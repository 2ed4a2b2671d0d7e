"""Plugin sources a new user writes (shared by the trap tests)."""

SPRING = '''
import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=2)
def spring(a, b, rest):
    """A spring of length rest."""
    return ops.norm(a - b) - rest


@cl.hookimpl
def constraint_lab_constraints():
    return [spring]
'''


CRASHES = """
import constraint_lab as cl
from constraint_lab import ops


@cl.constraint(arity=2, dims=(2,))
def crashy(a, b, rest):
    raise RuntimeError("my bug")


@cl.hookimpl
def constraint_lab_constraints():
    return [crashy]
"""
