"""The scenario suite as a benchmark: a medium suite's Case II runs on 2 local processes.

``run(quick)`` returns rows for ``ccs-mj bench --only suite`` (not in the default bench: the full
suite takes minutes): the wall time of the 100-scene Case II suite (target < 10 min on 2 cores),
the replan latency over every replan of every run (median < 5 ms, p99 <= 10 ms), and the outcomes
(no collision; every run reached or aborted_unsafe). Quick: 4 scenes, extrapolated.
Scenes: ``ccs-mj suite generate --level medium --count N --seed 0``.
"""

from __future__ import annotations

import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from ccs_mj.core.workers import WORKER_ENV

Row = dict[str, Any]


def _mark_worker() -> None:
    """Each pool process is one of this benchmark's workers: no pool of its own (parallel_trees)."""
    import os

    os.environ[WORKER_ENV] = "1"


def _row(name: str, value: float, unit: str, target: str, holds: bool | None) -> Row:
    return {"name": name, "value": value, "unit": unit, "target": target, "holds": holds}


def run(quick: bool = False, count: int | None = None, workers: int = 2) -> list[Row]:
    from ccs_mj.experiments.suite import case2_replan_times
    from ccs_mj.scenario.suite import generate

    n = count or (4 if quick else 100)
    with tempfile.TemporaryDirectory() as tmp:
        generate("medium", n, 0, Path(tmp))
        paths = sorted(str(p) for p in Path(tmp).glob("medium-*.toml"))
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=workers, initializer=_mark_worker) as ex:
            results = list(ex.map(case2_replan_times, paths))
        wall = time.perf_counter() - t0
    times = np.concatenate([np.asarray(r[0], float) for r in results]) if results else np.zeros(0)
    outcomes = [r[1] for r in results]
    collided = sum(r[2] for r in results)
    per100 = wall * 100.0 / n
    safe = sum(o in ("reached", "aborted_unsafe") for o in outcomes)
    return [
        _row(f"medium suite, {n} Case II runs on {workers} processes (wall)", wall, "s", "info", None),
        _row("  the same for 100 scenes (measured or extrapolated)", per100 / 60.0, "min", "< 10 min",
             per100 < 600.0),
        _row(f"suite replan latency median ({times.size} replans)", float(np.median(times)), "ms", "< 5 ms",
             float(np.median(times)) < 5.0),
        _row("suite replan latency p99", float(np.percentile(times, 99)), "ms", "<= 10 ms",
             float(np.percentile(times, 99)) <= 10.0),
        _row("suite runs reached or aborted_unsafe", 100.0 * safe / n, "%", "100 %", safe == n),
        _row("suite runs collided (tip or shaft)", float(collided), "count", "0", collided == 0),
    ]


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--count", type=int, default=None)
    a = p.parse_args()
    for r in run(a.quick, a.count):
        print(f"{r['name']:<60} {r['value']:>10.3g} {r['unit']:<6} {r['target']:<10} {r['holds']}")
