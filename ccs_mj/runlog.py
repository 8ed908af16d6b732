"""Run logs: ``log.npz`` (time series) and ``summary.json`` (scalars), written atomically.

Every write goes to a temporary file in the target directory and is renamed into place
(``os.replace``), so a reader never sees a half-written file and an interrupted run keeps
the last complete checkpoint. Field names and units are documented in README.md.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same directory, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file ordinary permissions
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return _jsonable(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return None  # JSON has no NaN/inf; null means "not defined"
    return x


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON atomically; NaN/inf become null."""
    atomic_write_bytes(path, (json.dumps(_jsonable(obj), indent=2) + "\n").encode())


def atomic_write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write arrays to an uncompressed ``.npz`` atomically."""
    import io

    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


class Recorder:
    """Preallocated, growable column store for per-tick samples."""

    def __init__(self, shapes: dict[str, tuple[int, ...]], capacity: int = 1024) -> None:
        self._shapes = shapes
        self._n = 0
        self._cap = max(16, capacity)
        self._buf = {k: np.full((self._cap, *s), np.nan) for k, s in shapes.items()}

    def __len__(self) -> int:
        return self._n

    def append(self, **row: Any) -> None:
        if self._n == self._cap:
            self._cap *= 2
            for k, b in self._buf.items():
                nb = np.full((self._cap, *self._shapes[k]), np.nan)
                nb[: self._n] = b[: self._n]
                self._buf[k] = nb
        i = self._n
        for k, v in row.items():
            self._buf[k][i] = v
        self._n += 1

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: b[: self._n].copy() for k, b in self._buf.items()}


def load_log(run_dir: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read ``log.npz`` and ``summary.json`` of a run directory."""
    run_dir = Path(run_dir)
    log_path, sum_path = run_dir / "log.npz", run_dir / "summary.json"
    if not log_path.is_file():
        raise FileNotFoundError(f"{log_path} not found: is '{run_dir}' a run directory written by 'ccs-mj run'?")
    with np.load(log_path) as z:
        log = {k: z[k] for k in z.files}
    summary = json.loads(sum_path.read_text()) if sum_path.is_file() else {}
    return log, summary
