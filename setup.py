"""Package layout that pyproject.toml cannot express: the repository's ``plugins/`` folder
(the standard constraint library) ships inside the wheel as ``constraint_lab.library``, so
installing adds no top-level ``plugins`` import name."""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["constraint_lab", "constraint_lab.*"]) + ["constraint_lab.library"],
    package_dir={"constraint_lab.library": "plugins"},
)
