"""The version of constraint_lab that is running.

Reports, trajectories and generated code record it.  It is a foundation module of its own
(docs/architecture.md) so that every layer can read it without importing the package's
``__init__``, which sits at the top of the library.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("constraint-lab")
except PackageNotFoundError:  # running from a source checkout that was never installed
    __version__ = "0.0.0+source"

__all__ = ["__version__"]
