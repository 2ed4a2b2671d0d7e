"""The XPBD solver: :class:`Scene` (particles and constraint instances), :class:`Solver`
(time stepping and projection), the schemes (:mod:`.schemes`), the graph coloring
(:mod:`.coloring`) and the per-block kernel, the backend seam (:mod:`.kernel`)."""

from .kernel import Block, NumpyKernel
from .scene import ConstraintGroup, Scene
from .schemes import SCHEMES
from .solver import Solver

__all__ = ["Block", "ConstraintGroup", "NumpyKernel", "SCHEMES", "Scene", "Solver"]
