"""One results row per job: how a run's ``summary.json`` becomes flat, typed columns.

Nested dicts flatten to dotted names (``tracking_error_mm.mean``, ``preop_plan.status``);
lists (``tip_final``, ``disturbances_applied``) are kept as compact JSON strings under their
own name; ``None`` stays missing (null); numpy scalars become Python scalars; empty dicts
(``mujoco_warnings`` when there were none) give no column. The summary's ``scenario``,
``seed``, ``case`` and ``target_index`` are the row's identity columns and are not repeated.
"""

from __future__ import annotations

import json
import math
from typing import Any

# Identity columns first (in this order), then parameters, then the summary, then these.
IDENTITY = ("key", "job", "sweep", "kind", "scenario", "scenario_hash", "case", "target", "seed", "variant",
            "trees", "repeat", "run.static", "run.disturbances", "run.open_loop", "run.length")
STATUS = ("status", "error")
META = ("job_wall_s", "worker", "finished_at", "code_version", "ccs_mj_version", "git_rev", "schema_version")
# Columns that differ between two runs of the same job (timings, where and when it ran).
VOLATILE = ("job_wall_s", "worker", "finished_at", "wall_time_s", "realtime_factor", "setup_time_s", "time_s",
            "replan_ms.median", "replan_ms.p95", "replan_ms.max", "preop_plan.time_s")
_DUPLICATES = ("scenario", "seed", "case", "target_index", "provenance")  # provenance: the row has its own META columns


def scalar(v: Any) -> Any:
    """A table cell: numbers, strings, booleans and None as they are; lists and dicts as JSON."""
    if hasattr(v, "item") and not isinstance(v, list | tuple | dict):  # numpy scalar
        v = v.item()
    if v is None or isinstance(v, bool | int | str):
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    return json.dumps(_jsonable(v), separators=(",", ":"))


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if hasattr(v, "tolist"):
        return _jsonable(v.tolist())
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}, "c": [1, 2]}`` → ``{"a.b": 1, "c": "[1,2]"}``."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        else:
            out[name] = scalar(v)
    return out


def summary_columns(summary: dict[str, Any]) -> dict[str, Any]:
    """The flattened summary without the keys that duplicate the row's identity."""
    return flatten({k: v for k, v in summary.items() if k not in _DUPLICATES})


def column_order(columns: list[str], parameters: tuple[str, ...]) -> list[str]:
    """Identity, parameters (sweep order), status, summary (sorted by name), meta."""
    present = set(columns)
    fixed = set(IDENTITY) | set(STATUS) | set(META) | set(parameters)
    head = [c for c in IDENTITY if c in present] + [c for c in parameters if c in present]
    head += [c for c in STATUS if c in present]
    body = sorted(c for c in present if c not in fixed)
    return head + body + [c for c in META if c in present]
