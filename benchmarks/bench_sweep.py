"""Sweep throughput and resume: a 200-run Case II sweep on 1 vs 2 local workers and on ``--dask local``.

Run ``python benchmarks/bench_sweep.py [--quick] [--runs N] [--no-resume] [--no-dask]``;
``run(quick)`` returns rows {name, value, unit, target, holds} for ``ccs-mj bench --only sweep``
(not part of the default bench: the full run takes about half an hour on 2 cores).

* rate = runs / wall time of ``ccs_mj.experiments.sweep.run`` from call to return (pool or cluster start-up,
  every job, the results table), each configuration into a fresh folder;
* 1 worker runs in this process; 2 workers are a ``ProcessPoolExecutor``; Dask is a
  ``LocalCluster(n_workers=2, threads_per_worker=1, processes=True)``;
* the 1-minute load average is sampled during each phase and reported: on a shared machine a
  load above the phase's own workers means other work took cores and the rates are not clean;
* resume: ``python -m ccs_mj.experiments.sweep`` in a subprocess (2 workers) is killed with SIGKILL once half
  the rows are on disk, the sweep is rerun, and its table is compared with the 2-worker table
  (all columns but timings, worker and time stamps).

Targets: 2 workers >= 1.8x the rate of 1; Dask within 10 % of the pool; the rerun runs only the
jobs without a row and ends with a table equal to the uninterrupted one.
Full: paper scenario, Case II, targets 1-2 x seeds 0-99. Quick: 20 runs of 30 s simulated.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
Row = dict[str, Any]


def sweep_text(runs: int, quick: bool) -> str:
    """The benchmark's sweep file: Case II on the paper scenario, targets 1 and 2, runs/2 seeds each."""
    text = (f'name = "bench-sweep"\nscenario = "paper"\ncases = ["intraop"]\ntargets = [1, 2]\n'
            f"seeds = {{ start = 0, count = {max(1, runs // 2)} }}\n")
    if quick:
        text += '[set]\n"sim.max_time" = 30.0\n"planner.trees_static" = 50\n'
    return text


def row(name: str, value: float | None, unit: str, target: str, holds: bool | None) -> Row:
    return {"name": name, "value": value, "unit": unit, "target": target, "holds": holds}


LOADS: dict[str, float] = {}  # phase → mean 1-min load average while it ran (the machine is shared)


def _loadavg() -> float:
    try:
        return float(Path("/proc/loadavg").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return float("nan")


def timed_sweep(path: Path, out: Path, phase: str, **kw: Any) -> tuple[float, Any]:
    """(wall seconds, table) of one sweep into a fresh folder; records the machine's load meanwhile."""
    import threading

    from ccs_mj.experiments.sweep import run as run_sweep

    samples: list[float] = []
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(5.0):
            samples.append(_loadavg())

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    t0 = time.perf_counter()
    try:
        df = run_sweep(path, out_dir=out, progress="lines", **kw)
    finally:
        stop.set()
        th.join()
    LOADS[phase] = sum(samples) / len(samples) if samples else _loadavg()
    return time.perf_counter() - t0, df


def resume_demo(path: Path, work: Path, reference: Any, n: int) -> list[Row]:
    """SIGKILL a 2-worker sweep halfway, rerun it, compare the final table with ``reference``."""
    from ccs_mj.experiments.sweep.table import comparable, load_rows

    out = work / "resume"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen([sys.executable, "-m", "ccs_mj.experiments.sweep", str(path), "--out", str(out),
                             "--workers", "2",
                             "--progress", "off"], cwd=ROOT, env=env)
    try:
        while len(load_rows(out)[0] if out.is_dir() else {}) < n // 2 and proc.poll() is None:
            time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    kept = len(load_rows(out)[0])
    _, df = timed_sweep(path, out, "resume", workers=2)
    session = json.loads((out / "sweep.json").read_text())["sessions"][-1]
    equal = comparable(df).equals(comparable(reference))
    return [row("resume: rows on disk after SIGKILL of the parent", kept, "rows", "info", None),
            row("resume: jobs the rerun ran (expected: the rest)", session["to_run"], "jobs", f"= {n - kept}",
                session["to_run"] == n - kept),
            row("resume: final table equals the uninterrupted one (but timings)", float(equal), "bool", "= 1", equal)]


def run(quick: bool = False, runs: int | None = None, resume: bool = True, dask: bool = True) -> list[Row]:
    """Measure; ``quick``: 20 short runs (the numbers are not representative).

    The code version is pinned while it runs (``CCS_MJ_CODE_VERSION``): a commit to the checkout in
    the meantime must not make the resumed sweep recompute the rows it already has.
    """
    from ccs_mj.experiments.sweep.project import CODE_VERSION_ENV, code_version

    old = os.environ.get(CODE_VERSION_ENV)
    os.environ[CODE_VERSION_ENV] = code_version()
    try:
        return _measure(quick, runs or (20 if quick else 200), resume, dask)
    finally:
        if old is None:
            os.environ.pop(CODE_VERSION_ENV, None)
        else:
            os.environ[CODE_VERSION_ENV] = old


def _measure(quick: bool, n: int, resume: bool, dask: bool) -> list[Row]:
    LOADS.clear()
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        work = Path(tmp)
        path = work / "bench-sweep.toml"
        path.write_text(sweep_text(n, quick))
        label = f"{2 * max(1, n // 2)} Case II runs" + (" (quick: 30 s simulated)" if quick else "")
        t1, _ = timed_sweep(path, work / "w1", "1 worker", workers=1)
        t2, ref = timed_sweep(path, work / "w2", "2 workers", workers=2)
        m = len(ref)
        r1, r2 = m / t1, m / t2
        rows += [row(f"sweep, 1 worker (in-process), {label}", r1, "runs/s", "info", None),
                 row("sweep, 2 workers (process pool)", r2, "runs/s", "info", None),
                 row("sweep speed-up, 2 vs 1 workers", r2 / r1, "x", ">= 1.8x", r2 / r1 >= 1.8)]
        if dask:
            try:
                import distributed  # noqa: F401
            except ImportError:
                rows.append(row("sweep --dask local: skipped, pip install 'ccs-mj[dask]'", None, "", "info", None))
            else:
                td, dfd = timed_sweep(path, work / "dask", "dask", dask="local", workers=2)
                rd = len(dfd) / td
                rows += [row("sweep --dask local, 2 workers", rd, "runs/s", "info", None),
                         row("sweep rate Dask / process pool", rd / r2, "ratio", ">= 0.9", rd / r2 >= 0.9)]
        if resume:
            rows += resume_demo(path, work, ref, m)
    rows += [row(f"load average during '{phase}' (its own workers: {1 if phase == '1 worker' else 2})", load,
                 "", "info", None) for phase, load in LOADS.items()]
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="20 short runs (seconds to a minute)")
    ap.add_argument("--runs", type=int, default=None, help="number of runs (default 200, quick 20)")
    ap.add_argument("--no-resume", action="store_true", help="skip the SIGKILL/resume demonstration")
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask LocalCluster measurement")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows to this JSON file")
    a = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    from ccs_mj.tools.bench import format_table

    t0 = time.perf_counter()
    rows = run(a.quick, a.runs, resume=not a.no_resume, dask=not a.no_dask)
    print(format_table(rows))
    print(f"(benchmark wall time {time.perf_counter() - t0:.1f} s)")
    if a.json:
        a.json.write_text(json.dumps({"rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
