"""Co-simulation speed: open-loop RTF, Case II RTF + time shares + replan latency, table2 estimate.

Run ``python benchmarks/bench_cosim.py [--quick]``; ``run(quick)`` returns rows
{name, value, unit, target, holds} (the implementation lives in :mod:`ccs_mj.tools.bench`, which
``ccs-mj bench`` uses). Targets: open-loop >= 100x, Case II >= 50x real time, replans median
< 5 ms / p99 < 20 ms, table2 (18 runs, 2 workers) < 2 min (extrapolated from single runs).
"""

from __future__ import annotations

import argparse
import time

from ccs_mj.tools.bench import RunTiming, bench_closed_loop, bench_open_loop, bench_table2, format_table


def run(quick: bool = False) -> list[dict]:
    runs: list[RunTiming] = []
    rows = bench_open_loop(quick)
    rows += bench_closed_loop(quick, runs)[0]
    rows += bench_table2(quick, runs)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    t0 = time.perf_counter()
    print(format_table(run(a.quick)))
    print(f"(benchmark wall time {time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
