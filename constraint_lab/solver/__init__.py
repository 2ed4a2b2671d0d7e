"""The XPBD solver: :class:`Scene` (particles and constraint instances), :class:`Solver`
(time stepping and projection), the schemes (:mod:`.schemes`, registry :data:`SCHEMES`), the
graph coloring (:mod:`.coloring`), the per-block kernel (:mod:`.kernel`) and the backends that
run a plan (:mod:`.backends`, registry :data:`BACKENDS`): the seams a new scheme or a compiled
backend plugs into."""

from .backends import BACKENDS, Backend, NumpyBackend
from .kernel import Block, NumpyKernel
from .scene import ConstraintGroup, Scene
from .schemes import SCHEMES, Plan, Scheme
from .solver import Solver

__all__ = [
    "BACKENDS",
    "Backend",
    "Block",
    "ConstraintGroup",
    "NumpyBackend",
    "NumpyKernel",
    "Plan",
    "SCHEMES",
    "Scene",
    "Scheme",
    "Solver",
]
