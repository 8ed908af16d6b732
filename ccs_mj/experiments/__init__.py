"""Experiments: the sweep engine and shipped sweeps, Table 2, the planner, sensing and suite experiments.

``ccs_mj.experiments`` was one module until its layer became this folder; its names are
forwarded to ``ccs_mj.experiments.table2`` for one release, with a DeprecationWarning.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def __getattr__(name: str) -> Any:
    # a submodule of this package is never a forwarded name (the import system asks for it first)
    here = Path(__file__).parent
    if name.startswith("__") or (here / f"{name}.py").exists() or (here / name).is_dir():
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import warnings

    from ccs_mj.experiments import table2 as moved

    try:
        value = getattr(moved, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    warnings.warn(f"ccs_mj.experiments.{name} moved to ccs_mj.experiments.table2.{name}",
                  DeprecationWarning, stacklevel=2)
    return value
