"""Scenarios: the TOML schema, the built-in files, dotted-key overrides, the suite generator.

``ccs_mj.scenario`` was one module until its layer became this folder; its names are
forwarded to ``ccs_mj.scenario.schema`` for one release, with a DeprecationWarning.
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

    from ccs_mj.scenario import schema as moved

    try:
        value = getattr(moved, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    warnings.warn(f"ccs_mj.scenario.{name} moved to ccs_mj.scenario.schema.{name}",
                  DeprecationWarning, stacklevel=2)
    return value
