"""Package layout that pyproject.toml cannot express: the repository's ``plugins/`` folder
(the standard constraint library) ships inside the wheel as ``constraint_lab.library``, so
installing adds no top-level ``plugins`` import name.  The player's page template, script and
style (``constraint_lab/reports/player_assets/``) and the Warp backend's native code
(``constraint_lab/solver/warp/native/``) are package data, and so is
``constraint_lab/py.typed``: the package's annotations are checked (mypy, ``.ci/run``), so type
checkers of the projects that use it may read them (PEP 561)."""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["constraint_lab", "constraint_lab.*"]) + ["constraint_lab.library"],
    package_dir={"constraint_lab.library": "plugins"},
    package_data={
        "constraint_lab": ["py.typed"],
        "constraint_lab.reports": ["player_assets/*.html", "player_assets/*.js", "player_assets/*.css"],
        "constraint_lab.solver.warp": ["native/*.h"],
    },
)
