"""Sweeps across processes: SIGKILL and resume, SIGTERM, a worker that dies, a real Dask LocalCluster."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest

import ccs_mj.experiments.sweep as sweep
from ccs_mj.experiments.sweep import jobs, spec
from ccs_mj.experiments.sweep.project import CODE_VERSION_ENV
from ccs_mj.experiments.sweep.table import comparable, load_rows

ROOT = Path(__file__).resolve().parents[1]

# 12 open-loop insertions of 40 mm (≈ 0.3 s each): three targets, two seeds, two curvature gains.
OPEN_LOOP_SWEEP = """
name = "resume-test"
scenario = "paper"
cases = ["open-loop"]
targets = "all"
seeds = [0, 1]

[run]
open_loop = "2.0,90"
length = 40.0

[overrides]
"needle.k" = [2.5e-3, 3.0e-3]
"""
N_JOBS = 12


def start(path: Path, out: Path, *options: str) -> subprocess.Popen:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.Popen([sys.executable, "-m", "ccs_mj.experiments.sweep", str(path), "--out", str(out),
                             "--progress", "lines", *options], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def interrupt(path: Path, out: Path, workers: int, rows: int,
              sig: signal.Signals) -> tuple[subprocess.Popen, list[int]]:
    """Start the sweep CLI in a subprocess, send it ``sig`` once ``rows`` rows are on disk; (process, its workers)."""
    proc = start(path, out, "--workers", str(workers))
    wait_rows(proc, out, rows)
    workers_pids = children(proc.pid)
    proc.send_signal(sig)
    return proc, workers_pids


def children(pid: int) -> list[int]:
    """Live processes whose parent is ``pid`` (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, ppid = stat.read_text().rsplit(")", 1)[1].split()[:2]
        except (OSError, ValueError):
            continue
        if int(ppid) == pid and state != "Z":
            out.append(int(stat.parent.name))
    return out


def gone(pids: list[int], timeout: float = 5.0) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if not [p for p in pids if Path(f"/proc/{p}").exists() and "Z" not in _state(p)]:
            return True
        time.sleep(0.1)
    return False


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "Z"


def wait_rows(proc: subprocess.Popen, out: Path, n: int, timeout: float = 60.0) -> int:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        have = len(load_rows(out)[0]) if out.is_dir() else 0
        if have >= n:
            return have
        if proc.poll() is not None:
            pytest.fail(f"the sweep ended early ({proc.returncode}): {proc.stderr.read() if proc.stderr else ''}")
        time.sleep(0.05)
    proc.kill()
    pytest.fail(f"fewer than {n} rows after {timeout} s")


@pytest.fixture(scope="module", autouse=True)
def pinned_code_version() -> Iterator[None]:
    """Others commit to this checkout while the tests run: pin the version rows are made by."""
    old = os.environ.get(CODE_VERSION_ENV)
    os.environ[CODE_VERSION_ENV] = "test-version"
    yield
    if old is None:
        del os.environ[CODE_VERSION_ENV]
    else:
        os.environ[CODE_VERSION_ENV] = old


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, pd.DataFrame]:
    """The sweep file and its uninterrupted table (2 local processes)."""
    d = tmp_path_factory.mktemp("ref")
    path = d / "open-loop.toml"
    path.write_text(OPEN_LOOP_SWEEP)
    return path, sweep.run(path, out_dir=d / "out", workers=2, progress="off")


def test_sigkill_of_the_parent_then_resume(reference: tuple[Path, pd.DataFrame], tmp_path: Path) -> None:
    path, ref = reference
    out = tmp_path / "out"
    proc, pool = interrupt(path, out, 2, 4, signal.SIGKILL)
    proc.wait(timeout=30)
    assert len(pool) >= 2 and gone(pool), "the pool workers of the killed sweep are still running"
    kept = len(load_rows(out)[0])
    assert 4 <= kept < N_JOBS, kept
    df = sweep.run(path, out_dir=out, workers=2, progress="off")
    sessions = json.loads((out / "sweep.json").read_text())["sessions"]
    assert sessions[0]["status"] == "running"  # the killed session never got to say more
    assert sessions[-1]["to_run"] == N_JOBS - kept and sessions[-1]["kept"] == kept
    assert sessions[-1]["status"] == "complete"
    pd.testing.assert_frame_equal(comparable(df), comparable(ref))
    on_disk = pd.read_parquet(out / "results.parquet")
    pd.testing.assert_frame_equal(comparable(on_disk), comparable(ref))
    assert pd.read_csv(out / "results.csv").shape == ref.shape
    assert not list((out / "parts").glob("*.json"))
    again = sweep.run(path, out_dir=out, workers=2, progress="off")  # idempotent: nothing left to run
    assert json.loads((out / "sweep.json").read_text())["sessions"][-1]["to_run"] == 0
    pd.testing.assert_frame_equal(again, df)


def test_sigterm_stops_the_pool_and_keeps_the_rows(reference: tuple[Path, pd.DataFrame], tmp_path: Path) -> None:
    path, ref = reference
    out = tmp_path / "out"
    proc, pool = interrupt(path, out, 2, 2, signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert "rerun the same command to resume" in err and gone(pool)
    on_disk = pd.read_parquet(out / "results.parquet")  # consolidated on the way out
    assert 2 <= len(on_disk) <= N_JOBS and not list((out / "parts").glob("*.json"))
    assert json.loads((out / "sweep.json").read_text())["sessions"][-1]["status"] == "interrupted"
    ref_rows = comparable(ref).set_index("key").loc[on_disk["key"]].reset_index()
    pd.testing.assert_frame_equal(comparable(on_disk), ref_rows[comparable(on_disk).columns], check_dtype=False)


@pytest.mark.skipif(multiprocessing.get_start_method() != "fork",
                    reason="the fake job is patched in this process and reaches the pool workers only by fork")
def test_a_worker_that_dies_is_retried_alone(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    marker = tmp_path / "died-once"

    test_process = os.getpid()

    def die() -> None:
        if os.getpid() == test_process:  # a job run inline must never take pytest down with it
            raise RuntimeError("the job ran in the test process, not in a pool worker")
        os.kill(os.getpid(), signal.SIGKILL)

    def fake_run_case(sc: object, target: int, seed: int, case: str, **kw: object) -> dict:
        if seed == 1 and not marker.exists():  # dies the first time only
            marker.touch()
            die()
        if seed == 2:  # dies every time
            die()
        return {"value": 10 * seed}

    monkeypatch.setattr(jobs, "run_case", fake_run_case)
    sw = spec.make("paper", cases=["open-loop"], targets=[1], seeds=[0, 1, 2, 3, 4], run={"open_loop": "1,0"})
    df = sweep.run(sw, out_dir=tmp_path / "out", workers=2, progress="off")
    assert df["status"].tolist() == ["ok", "ok", "error", "ok", "ok"]
    assert df["value"].tolist()[:2] == [0, 10] and df["value"].tolist()[3:] == [30, 40]
    assert "died each time it ran" in df["error"].iloc[2]


def test_dask_local_cluster_equals_the_process_pool(reference: tuple[Path, pd.DataFrame], tmp_path: Path) -> None:
    pytest.importorskip("distributed", reason="Dask distributed is not installed (pip install 'ccs-mj[dask]')")
    path, ref = reference
    df = sweep.run(path, out_dir=tmp_path / "out", dask="local", workers=2, progress="off")
    pd.testing.assert_frame_equal(comparable(df), comparable(ref))
    pids = {w.rsplit(":", 1)[1] for w in df["worker"]}
    assert str(os.getpid()) not in pids and len(pids) == 2  # both cluster workers ran jobs, not this process
