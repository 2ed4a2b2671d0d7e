"""Plugin file sources shared by the discovery and reliability tests."""

GOOD_PLUGIN = '''
import constraint_lab as cl
from constraint_lab import ops

@cl.constraint(arity=2)
def {name}(a, b, rest):
    """A constraint that works."""
    return ops.norm(a - b) - rest

@cl.hookimpl
def constraint_lab_constraints():
    return [{name}]
'''
