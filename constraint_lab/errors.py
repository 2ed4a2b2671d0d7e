"""The exceptions constraint_lab raises, one family per kind of bad input.

Every message is one sentence that names the constraint, plugin or file at fault, so the CLI
can print ``str(exc)`` as it is and map the family to an exit code.
"""

from __future__ import annotations

import os
import sys
from types import FrameType

_PACKAGE = os.path.dirname(os.path.abspath(__file__)) + os.sep


class ConstraintLabError(Exception):
    """Base class of every error constraint_lab raises on purpose."""


class ConstraintError(ConstraintLabError, ValueError):
    """A constraint's error function misbehaved: it raised, returned the wrong shape or dtype,
    or returned NaN/inf.  The message names the constraint."""

    def __init__(self, message: str, *, constraint: str | None = None):
        super().__init__(message)
        self.constraint = constraint


class SceneError(ConstraintLabError, ValueError):
    """A scene, its settings or a simulation of it is invalid: positions, masses, indices,
    compliance or params of a scene; bad solver settings (scheme, backend, device, iterations,
    time step, ...); an unknown scene name, a builder that fails or returns something that is
    not a scene; a solver that refuses to step.  Still a ``ValueError`` for callers that catch
    that; the CLI maps it to exit 2.  The message names the setting and the constraint or
    scene (and its plugin when it has one) at fault."""


class BackendError(SceneError):
    """A compiled backend cannot build its kernels on this machine: its kernel cache cannot be
    made or written (a read-only home, a full disk, a file-size limit), or an entry stays
    damaged.  Nothing about the scene or the settings: the message names the folder and what
    to do.  A :class:`SceneError`, exit 2 from the CLI."""


class NotTraceable(ConstraintLabError):
    """The error function cannot be traced with sympy (a Python branch on a value, a numpy call
    that rejects symbols, ...).  ``reason`` says why; finite differences still work."""

    def __init__(self, constraint: str, reason: str):
        super().__init__(f"constraint '{constraint}' cannot be traced with sympy: {reason}")
        self.constraint = constraint
        self.reason = reason


class PluginError(ConstraintLabError):
    """A plugin could not be loaded or one of its hooks failed.  ``source`` names the file,
    module or entry point."""

    def __init__(self, message: str, *, source: str | None = None):
        super().__init__(message)
        self.source = source


class DuplicateConstraintError(PluginError):
    """Two plugins registered a constraint (or scene) under one name; the message names both
    sources."""


class RankDeficientWarning(UserWarning):
    """A vector-valued constraint's block system ``J W J^T`` is singular (rows that are not
    independent, or that depend only on pinned particles): the solver skips those instances.
    Issued once per block, when the solver first projects it."""


class ComplexStepWarning(UserWarning):
    """A constraint used an op that is only piecewise analytic (abs, minimum, maximum, clip,
    where) under complex step: the derivative is right away from the kink, wrong on it."""


class OutputSizeWarning(UserWarning):
    """A file was written larger than the size it was asked to stay under (the player page of
    a very large scene, whose fixed part alone is larger): the warning and the file say how
    large it is."""


class StopMeasuring(BaseException):
    """Base of the exceptions constraint_lab raises to stop work (an entry's ``--timeout``).

    A ``BaseException``, like ``KeyboardInterrupt``, so that an error function's own
    ``except Exception`` cannot swallow it; the guards around user code let it through."""


PASS_THROUGH: tuple[type[BaseException], ...] = (KeyboardInterrupt, GeneratorExit, StopMeasuring)
"""What the guards around user code (error functions, samplers, scene builders) never turn
into a failure: Ctrl-C/SIGTERM and our own stop signals.  Every other exception user code
raises -- ``Exception``, ``SystemExit`` and any other ``BaseException`` subclass
(``asyncio.CancelledError``, ``pytest.fail``'s ``Failed``, a custom one) -- fails that
constraint or scene with one sentence, at the same boundary."""


def user_stacklevel() -> int:
    """The ``stacklevel`` for a ``warnings.warn`` in the calling function that names the
    first frame outside constraint_lab: the user's own line, however deep the call went
    (through ``Constraint.gradient``, a batch split into blocks, a solver scheme).

    >>> import warnings
    >>> with warnings.catch_warnings(record=True) as seen:
    ...     warnings.simplefilter("always")
    ...     warnings.warn("here", stacklevel=user_stacklevel())
    >>> seen[0].filename == __file__ or seen[0].filename.startswith("<doctest")
    True
    """
    frame: FrameType | None = sys._getframe(1)  # the function that will warn: stacklevel 1
    level = 1
    while frame is not None and frame.f_code.co_filename.startswith(_PACKAGE):
        frame = frame.f_back
        level += 1
    return level
