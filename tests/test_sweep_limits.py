"""Sweep limits that hold before anything is built, a dry run that validates as a run would, and a full
disk that leaves a resumable folder."""

from __future__ import annotations

import errno
from pathlib import Path

import pandas as pd
import pytest

from ccs_mj.cli.entry import main
from ccs_mj.experiments import sweep
from ccs_mj.experiments.sweep import spec
from ccs_mj.experiments.sweep.jobs import expand, job_count
from ccs_mj.experiments.sweep.project import UserError
from ccs_mj.experiments.sweep.table import comparable

BASE = """
name = "limits"
scenario = "paper"
cases = ["open-loop"]
targets = [1]
seeds = [0, 1, 2]

[run]
open_loop = "2.0,90"
length = 5.0
"""


def _dry_run(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str) -> tuple[int, str]:
    path = tmp_path / "s.toml"
    path.write_text(text)
    rc = main(["sweep", str(path), "--dry-run", "--out", str(tmp_path / "out")])
    cap = capsys.readouterr()
    return rc, " ".join((cap.out + cap.err).split())


def test_a_huge_grid_is_refused_before_any_job_is_built(tmp_path, capsys):
    values = ", ".join(str(4.0 + i / 1000) for i in range(1000))
    text = BASE + "\n[overrides]\n" + "".join(f'"{k}" = [{values}]\n' for k in
                                              ("sim.max_time", "needle.speed", "needle.k", "needle.delta_max"))
    rc, out = _dry_run(tmp_path, capsys, text)
    assert rc == 2 and "Traceback" not in out
    assert "3,000,000,000,000 jobs" in out  # 1000^4 combinations x 3 seeds
    assert f"limit of {spec.MAX_JOBS:,}" in out and "s.toml" in out


@pytest.mark.parametrize(("edit", "needle"), [
    ('seeds = { start = 0, count = 1000000000 }', "[seeds.count] must be an integer in [1, 1000000]"),
    ('seeds = [0, 9223372036854775808]', "[seeds] entries must be integers >= 0 and <= 9223372036854775807"),
    ('seeds = { start = 9223372036854775807, count = 2 }', "beyond 9223372036854775807"),
])
def test_seeds_are_bounded(tmp_path, capsys, edit, needle):
    rc, out = _dry_run(tmp_path, capsys, BASE.replace("seeds = [0, 1, 2]", edit))
    assert rc == 2 and needle in out


PLAN = 'name = "p"\nscenario = "paper"\nkind = "plan"\ntargets = [1]\n\n[plan]\n'


@pytest.mark.parametrize(("text", "needle"), [
    (PLAN + "repeats = 100000000\n", "[plan.repeats] must be an integer in [1, 1,000,000]"),
    (PLAN + "trees = 1000000000\n", "[plan.trees] must be an integer in [1, 100,000]"),
    (BASE.replace("length = 5.0", "length = 1e308"), "[run.length] must be an insertion length in (0, 100000]"),
    (BASE.replace('open_loop = "2.0,90"', 'open_loop = "1e9,0"'), "DELTA_MM must be in [0, 100]"),
    (BASE + '\n[overrides]\n"needle.k" = [2.5e-3, 3e-3, 0.0025]\n', "lists the value 0.0025 twice"),
])
def test_the_dry_run_validates_every_value_as_a_run_would(tmp_path, capsys, text, needle):
    rc, out = _dry_run(tmp_path, capsys, text)
    assert rc == 2 and "Traceback" not in out
    assert needle in out


def test_zip_refuses_a_repeated_combination_but_not_a_repeated_value():
    over = {"needle.k": [2.5e-3, 2.5e-3, 3e-3], "sim.max_time": [4.0, 5.0, 4.0]}
    sw = spec.make("paper", cases=["open-loop"], targets=[1], mode="zip", overrides=over, run={"open_loop": "2,0"})
    assert job_count(sw) == 3 == len(expand(sw))
    over["sim.max_time"] = [4.0, 4.0, 5.0]
    with pytest.raises(UserError, match="combinations 1 and 2 of mode = \"zip\" are the same"):
        spec.make("paper", cases=["open-loop"], targets=[1], mode="zip", overrides=over, run={"open_loop": "2,0"})


def test_the_job_count_is_the_expansion():
    sw = spec.make("paper", cases=["open-loop", "preop"], seeds=[0, 1], run={"open_loop": "2,0"},
                   overrides={"needle.k": [2.5e-3, 3e-3], "sim.max_time": [4.0, 5.0, 6.0]})
    assert job_count(sw) == len(expand(sw)) == 2 * 3 * 3 * 2 * 2  # combinations x targets x seeds x cases


def test_a_full_disk_is_a_clean_message_and_a_resumable_folder(tmp_path, monkeypatch, capsys):
    import ccs_mj.experiments.sweep.table as table

    path = tmp_path / "s.toml"
    path.write_text(BASE)
    ref = sweep.run(sweep.load(path), progress="off")  # in memory: the rows a whole run gives
    real, calls = table.atomic_write_json, []

    def full(p: Path, obj: object) -> None:
        calls.append(p)
        if len(calls) > 1:  # the first part file is written, then the disk is full
            raise OSError(errno.ENOSPC, "No space left on device", str(p))
        real(p, obj)

    monkeypatch.setattr(table, "atomic_write_json", full)
    out = tmp_path / "out"
    rc = main(["sweep", str(path), "--workers", "1", "--out", str(out), "--progress", "off"])
    err = " ".join(capsys.readouterr().err.split())
    assert rc == 2 and "Traceback" not in err
    assert "the disk is full (No space left on device" in err and "rerun the same command to resume" in err
    monkeypatch.setattr(table, "atomic_write_json", real)
    kept = pd.read_parquet(out / "results.parquet")
    assert 1 <= len(kept) < 3  # the rows finished before the disk filled up, consolidated
    df = sweep.run(sweep.load(path), out_dir=out, progress="off")
    pd.testing.assert_frame_equal(comparable(df), comparable(ref), check_dtype=False)


def test_a_full_disk_while_the_table_is_consolidated(tmp_path, monkeypatch):
    import ccs_mj.experiments.sweep.table as table

    path = tmp_path / "s.toml"
    path.write_text(BASE)

    def full(p: Path, data: bytes) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(p))

    monkeypatch.setattr(table, "atomic_write_bytes", full)
    out = tmp_path / "out"
    with pytest.raises(UserError, match="the disk is full"):
        sweep.run(sweep.load(path), out_dir=out, progress="off")
    monkeypatch.undo()
    assert len(list((out / "parts").glob("*.json"))) == 3  # every finished row is on disk
    assert len(sweep.run(sweep.load(path), out_dir=out, progress="off")) == 3
