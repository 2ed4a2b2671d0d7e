"""version.py: the one version string, the same one every layer records."""

from __future__ import annotations

from importlib.metadata import version

import constraint_lab as cl
from constraint_lab.version import __version__


def test_the_package_and_every_layer_read_one_version():
    from constraint_lab.codegen import program
    from constraint_lab.harness import document

    assert cl.__version__ == __version__ == version("constraint-lab")  # installed (-e) in the test env
    assert program.__version__ is document.__version__ is __version__
