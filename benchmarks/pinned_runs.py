"""Six reference runs whose logs a refactor must leave bit for bit as they were.

    python benchmarks/pinned_runs.py capture DIR    # write DIR/<name>.npz, one per run
    python benchmarks/pinned_runs.py compare DIR    # rerun and compare with DIR, array by array

The runs: the paper scenario's Case II and Case I (target 1, seed 0), the paper-sensed scenario's
Case II, two medium suite scenes' Case II (suite seed 0, scenes 3 and 7), and an open-loop arc.
``compare --prefix`` compares only the first rows of each per-tick array that the captured log
has (for a change that appends rows after the insertion, e.g. dwell and retraction) and the
event arrays up to the captured log's last time. Exit status 1 on any difference, with the
run, the key and the first differing row.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ccs_mj.app.runner import run
from ccs_mj.scenario import schema as S
from ccs_mj.scenario import suite


def _suite_scene(index: int) -> S.Scenario:
    lv = suite.level("medium")
    docs = suite.scenes(lv, index + 1, 0, np.random.default_rng(0))
    return S.from_dict(docs[index], source=f"suite medium seed 0 scene {index}", name=docs[index]["name"])


def runs() -> dict:
    """name → a function that runs it and returns the log (a dict of arrays)."""
    return {
        "paper-intraop": lambda: run("paper", 1, 0, "intraop").log,
        "paper-preop": lambda: run("paper", 1, 0, "preop").log,
        "paper-sensed-intraop": lambda: run("paper-sensed", 1, 0, "intraop").log,
        "suite-medium-3": lambda: run(_suite_scene(3), 1, 0, "intraop").log,
        "suite-medium-7": lambda: run(_suite_scene(7), 1, 0, "intraop").log,
        "open-loop": lambda: run("paper", 1, 0, "open-loop", open_loop="3.0,60", length=120.0).log,
    }


def _per_tick(log: dict, n: int) -> set[str]:
    return {k for k, v in log.items() if np.ndim(v) >= 1 and len(v) == n}


def compare(old: dict, new: dict, prefix: bool) -> list[str]:
    """The differences of ``new`` from ``old``, one line each (empty: bit for bit equal)."""
    out = []
    n = len(old["t"])
    ticks = _per_tick(old, n)
    for key in sorted(set(old) | set(new)):
        if key not in new or key not in old:
            if prefix and key in new:
                continue  # a new column of the appended phase
            out.append(f"{key}: only in the {'captured' if key in old else 'new'} log")
            continue
        a, b = np.asarray(old[key]), np.asarray(new[key])
        if prefix and key in ticks:
            b = b[:n]
        elif prefix and key.endswith("_t") and b.ndim == 1 and n:
            b = b[b <= old["t"][-1]]
        if a.shape != b.shape:
            out.append(f"{key}: shape {a.shape} captured, {b.shape} now")
            continue
        same = (a == b) | (np.isnan(a) & np.isnan(b)) if a.dtype.kind == "f" else a == b
        if not np.all(same):
            row = int(np.argwhere(~np.asarray(same))[0][0]) if a.ndim else 0
            out.append(f"{key}: differs first at row {row}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("mode", choices=("capture", "compare"))
    p.add_argument("dir", type=Path)
    p.add_argument("--only", default="", help="comma-separated run names (default: all six)")
    p.add_argument("--prefix", action="store_true", help="compare the captured rows only (appended phases)")
    a = p.parse_args(argv)
    todo = runs()
    if a.only:
        todo = {k: v for k, v in todo.items() if k in a.only.split(",")}
    a.dir.mkdir(parents=True, exist_ok=True)
    bad = 0
    for name, fn in todo.items():
        log = {k: np.asarray(v) for k, v in fn().items()}
        path = a.dir / f"{name}.npz"
        if a.mode == "capture":
            np.savez(path, **log)
            print(f"{name}: captured {len(log['t'])} ticks -> {path}")
            continue
        with np.load(path) as f:
            old = {k: f[k] for k in f.files}
        diffs = compare(old, log, a.prefix)
        bad += bool(diffs)
        print(f"{name}: {'bit for bit equal' if not diffs else 'DIFFERS'} ({len(old['t'])} -> {len(log['t'])} ticks)")
        for d in diffs:
            print(f"  {d}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
