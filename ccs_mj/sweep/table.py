"""The results table of a sweep folder: ``results.parquet``, ``results.csv`` and ``parts/``.

Rows are keyed by run key. A finished row is written at once as ``parts/<key>.json``
(atomically), so even a SIGKILL of the sweep loses no finished run. Every few seconds and at
the end the rows are consolidated into ``results.parquet`` and ``results.csv`` (each written
to a temporary file and renamed), after which the folded-in part files are deleted. Reading a
folder takes ``results.parquet`` and then any part files (a part wins: it is newer).

One sweep process writes a folder at a time (``.sweep.lock``, released when it exits, even
when killed; it holds the writer's pid).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import time
from pathlib import Path
from typing import Any

from ccs_mj.sweep.project import UserError, atomic_write_bytes, atomic_write_json, unit_of
from ccs_mj.sweep.rows import column_order

PANDAS_MISSING = ("sweeps need pandas and pyarrow for their results table, which are not installed: "
                  "pip install 'ccs-mj[sweep]' (or pip install pandas pyarrow)")


def _pandas() -> Any:
    try:
        import pandas as pd
        import pyarrow  # noqa: F401  (the Parquet engine)
    except ImportError:
        raise UserError(PANDAS_MISSING) from None
    return pd


def _missing(v: Any) -> bool:
    if v is None:
        return True
    if isinstance(v, float):
        return not math.isfinite(v)
    try:
        import pandas as pd

        return bool(v is pd.NA or v is pd.NaT)
    except ImportError:
        return False


def _native(v: Any) -> Any:
    """A cell read back from Parquet as the value a fresh row holds (None for missing, Python scalars)."""
    if _missing(v):
        return None
    return v.item() if hasattr(v, "item") else v


class ResultsStore:
    """All rows of a sweep folder (or of an in-memory sweep when ``out_dir`` is None)."""

    def __init__(self, out_dir: Path | None, parameters: tuple[str, ...] = ()) -> None:
        self.dir = Path(out_dir) if out_dir is not None else None
        self.parameters = parameters
        self.rows: dict[str, dict[str, Any]] = {}
        self._pending_parts: list[Path] = []
        self._lock: Any = None
        self.last_flush_s = 0.0
        if self.dir is not None:
            self.dir.mkdir(parents=True, exist_ok=True)
            self._acquire_lock()
            self._load()

    # --- folder ---------------------------------------------------------------------------------

    @property
    def parquet_path(self) -> Path:
        assert self.dir is not None
        return self.dir / "results.parquet"

    @property
    def parts_dir(self) -> Path:
        assert self.dir is not None
        return self.dir / "parts"

    def _acquire_lock(self) -> None:
        """A POSIX record lock (``lockf``): held by this process only (forked workers do not inherit
        it) and released by the kernel when the process ends, even by SIGKILL."""
        import fcntl

        assert self.dir is not None
        f = open(self.dir / ".sweep.lock", "a+")  # noqa: SIM115  (held until close())
        try:
            fcntl.lockf(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            holder = f.read().strip() or "?"
            f.close()
            raise UserError(f"{self.dir}: another sweep (pid {holder}) is writing this folder; wait for it to "
                            "finish or use another --out") from None
        f.seek(0)
        f.truncate()
        f.write(str(os.getpid()))
        f.flush()
        self._lock = f

    def close(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def _load(self) -> None:
        self.rows, self._pending_parts = load_rows(self.dir)

    # --- rows -----------------------------------------------------------------------------------

    def add(self, row: dict[str, Any]) -> None:
        """Record a finished row (and write its part file at once)."""
        key = str(row["key"])
        self.rows[key] = row
        if self.dir is not None:
            part = self.parts_dir / f"{key}.json"
            atomic_write_json(part, row)
            self._pending_parts.append(part)

    def frame(self, order: list[str] | None = None) -> Any:
        """The rows as a DataFrame: ``order``'s keys first (in that order), then the rest by job and key."""
        pd = _pandas()
        rank = {k: i for i, k in enumerate(order or [])}
        keys = sorted(self.rows, key=lambda k: (rank.get(k, len(rank)), self.rows[k].get("job") or 0, k))
        cols: dict[str, None] = {}
        for k in keys:
            cols.update(dict.fromkeys(self.rows[k]))
        names = column_order(list(cols), self.parameters)
        recs = [[self.rows[k].get(c) for c in names] for k in keys]
        df = _arrow_safe(pd.DataFrame.from_records(recs, columns=names))
        df.attrs["units"] = column_units(names)
        return df

    def flush(self, order: list[str] | None = None) -> None:
        """Consolidate into results.parquet and results.csv (atomically); fold in the part files."""
        if self.dir is None:
            return
        t0 = time.perf_counter()
        df = self.frame(order)
        atomic_write_bytes(self.parquet_path, parquet_bytes(df))
        atomic_write_bytes(self.dir / "results.csv", df.to_csv(index=False).encode())
        for p in self._pending_parts:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(p)
        self._pending_parts = []
        self.last_flush_s = time.perf_counter() - t0


def column_units(columns: list[str]) -> dict[str, str]:
    """Column → unit of the columns whose unit is known (:func:`ccs_mj.units.unit_of`: scenario keys such as
    ``needle.k`` [mm^-2], summary fields such as ``target_error_mm`` [mm] or ``replan_ms.p95`` [ms])."""
    return {c: u for c in columns if (u := unit_of(c)) is not None}


def parquet_bytes(df: Any) -> bytes:
    """``df`` as Parquet, each column's unit in its field metadata (``{b"unit": b"mm"}``)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    units = column_units([str(c) for c in df.columns])
    schema = pa.schema([f.with_metadata({b"unit": units[f.name].encode()}) if f.name in units else f
                        for f in table.schema], metadata=table.schema.metadata)
    buf = io.BytesIO()
    pq.write_table(table.cast(schema), buf)
    return buf.getvalue()


def _arrow_safe(df: Any) -> Any:
    """Object columns that mix types (e.g. numbers and strings) become strings, so Parquet can store them."""
    for c in df.columns:
        if df[c].dtype != object:
            continue
        types = {type(v) for v in df[c] if v is not None}
        if len(types - {bool}) > 1 or (bool in types and len(types) > 1):
            df[c] = [None if v is None else str(v) for v in df[c]]
    return df


def load_rows(out_dir: Path) -> tuple[dict[str, dict[str, Any]], list[Path]]:
    """Rows of a folder by key (results.parquet, then parts/ over it) and the part files read."""
    pd = _pandas()
    out = Path(out_dir)
    rows: dict[str, dict[str, Any]] = {}
    if (out / "results.parquet").is_file():
        # one read of the whole file: pyarrow opens a path more than once, and a sweep that is running
        # may replace the file in between (each version is whole: written aside, then renamed)
        data = io.BytesIO((out / "results.parquet").read_bytes())
        for rec in pd.read_parquet(data).to_dict("records"):
            row = {str(k): _native(v) for k, v in rec.items()}
            rows[str(row["key"])] = row
    parts = sorted((out / "parts").glob("*.json")) if (out / "parts").is_dir() else []
    read_parts = []
    for p in parts:
        with contextlib.suppress(OSError, json.JSONDecodeError):  # written atomically: only if damaged
            row = json.loads(p.read_text())
            rows[str(row["key"])] = row
            read_parts.append(p)
    return rows, read_parts


def read(out_dir: Path) -> Any:
    """The table of a sweep folder, including rows not yet consolidated (``parts/``)."""
    out = Path(out_dir)
    if not (out / "results.parquet").is_file() and not (out / "parts").is_dir():
        raise UserError(f"{out}: no sweep results here (results.parquet or parts/); run 'ccs-mj sweep' first")
    store = ResultsStore(None)
    store.rows = load_rows(out)[0]
    return store.frame()


def comparable(df: Any) -> Any:
    """``df`` without the columns that differ between two runs of the same jobs (timings, where, when).

    Two sweeps of the same jobs with the same code give equal ``comparable`` tables (this is how
    the resume test and benchmark compare an interrupted and resumed sweep with an uninterrupted one).
    """
    from ccs_mj.sweep.rows import VOLATILE

    return df.drop(columns=[c for c in VOLATILE if c in df.columns]).reset_index(drop=True)
