"""binding.py: the one place that tells the constraint's delegates who does their work, and
keeps ``import constraint_lab`` free of sympy."""

from __future__ import annotations

import subprocess
import sys

from constraint_lab.authoring import delegates
from constraint_lab.binding import bind_delegates


def test_binding_again_changes_nothing():
    before = [d._function for d in delegates.DELEGATES]
    bind_delegates()
    assert [d._function for d in delegates.DELEGATES] == before


def test_import_constraint_lab_loads_no_sympy_and_binds_everything():
    code = (
        "import sys, constraint_lab\n"
        "from constraint_lab.authoring.delegates import DELEGATES\n"
        "assert 'sympy' not in sys.modules, 'sympy loaded by import constraint_lab'\n"
        "assert all('unbound' not in repr(d) for d in DELEGATES)\n"
        "import numpy as np\n"
        "c = constraint_lab.load(plugins_dir=False, entry_points=False)['distance']\n"
        "print(c.codegen('c', 2).count('grad[3] = '))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "1"
