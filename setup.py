"""Package list only (metadata lives in pyproject.toml).

Every package under ``ccs_mj/`` is found automatically; the repository's top-level folders
``controllers/`` and ``models/`` are installed under the project's namespace as
``ccs_mj.controllers`` and ``ccs_mj.models`` (a top-level ``controllers`` package would collide in
site-packages). pyproject's ``[tool.setuptools.packages.find]`` cannot map a folder from outside
``ccs_mj/`` into it, hence this file.
"""

from setuptools import find_packages, setup

MAPPED = {"ccs_mj.controllers": "controllers", "ccs_mj.models": "models"}

setup(
    packages=[*find_packages(include=["ccs_mj", "ccs_mj.*"]), *MAPPED],
    package_dir=MAPPED,
)
