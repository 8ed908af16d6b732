"""matplotlib, imported lazily on the ``Agg`` backend (it is the optional ``plots`` extra).

:func:`pyplot` returns ``matplotlib.pyplot`` or raises a :class:`~ccs_mj.core.errors.UserError` that
says how to install it; :func:`save_figure` writes a figure atomically in the format of its
suffix (PNG, PDF, SVG).  No GL and no MuJoCo here, so the experiments can plot without them.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from ccs_mj.core.errors import UserError
from ccs_mj.core.runlog import atomic_write_bytes


def pyplot(what: str) -> Any:
    """``matplotlib.pyplot`` on the Agg backend, or a UserError naming ``what`` needs it and the fix."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise UserError(f"{what} needs matplotlib: pip install 'ccs-mj[plots]'") from exc
    return plt


def save_figure(fig: Any, path: Path | str, dpi: int = 110) -> Path:
    """Write ``fig`` to ``path`` atomically, in the format its suffix names (default PNG)."""
    path = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", dpi=dpi)
    atomic_write_bytes(path, buf.getvalue())
    return path
