"""Ctrl-C of a sweep on a Dask LocalCluster: the one-line resume hint, not Dask's shutdown tracebacks."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SWEEP = """\
name = "interrupt"
kind = "run"
scenario = "paper"
cases = ["intraop"]
targets = [1]
seeds = { start = 0, count = 40 }  # many more than finish before the signal, on any machine
"""


def test_ctrl_c_of_a_dask_local_sweep_prints_the_resume_hint_only(tmp_path: Path) -> None:
    pytest.importorskip("distributed", reason="Dask distributed is not installed (pip install 'ccs-mj[dask]')")
    (tmp_path / "sw.toml").write_text(SWEEP)
    cmd = [sys.executable, "-m", "ccs_mj", "sweep", str(tmp_path / "sw.toml"), "--dask", "local", "--workers", "2",
           "--out", str(tmp_path / "out"), "--progress", "lines"]
    # its own process group, signalled as a whole: what a terminal's Ctrl-C does (workers included)
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True,
                         env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    lines: list[str] = []
    try:
        deadline = time.monotonic() + 240
        assert p.stderr is not None
        for line in p.stderr:  # wait until a run has finished: the others are running in the workers
            lines.append(line)
            if re.match(r"sweep interrupt: ([1-9]|[1-3][0-9])/40 runs", line) or time.monotonic() > deadline:
                break
        assert lines and re.match(r"sweep interrupt: ([1-9]|[1-3][0-9])/40 runs", lines[-1]), "".join(lines)
        os.killpg(p.pid, signal.SIGINT)
        rest = p.stderr.read()
        p.wait(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    after = [ln for ln in rest.splitlines() if ln.strip() and not ln.startswith("sweep interrupt: ")]
    assert p.returncode == 130
    assert "Traceback" not in rest and "distributed." not in rest, rest
    assert len(after) == 1 and "interrupted" in after[0] and "rerun the same command to resume" in after[0], rest
