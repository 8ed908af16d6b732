"""What is measured and estimated: imaging, the tip EKF, obstacle-motion estimation, the sensed world model.

``ccs_mj.sensing`` was one module until its layer became this folder; its names are
forwarded to ``ccs_mj.sensing.sensing`` for one release, with a DeprecationWarning.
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

    from ccs_mj.sensing import sensing as moved

    try:
        value = getattr(moved, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    warnings.warn(f"ccs_mj.sensing.{name} moved to ccs_mj.sensing.sensing.{name}",
                  DeprecationWarning, stacklevel=2)
    return value
