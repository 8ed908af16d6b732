"""A damaged sweep folder resumes from whatever is intact, says what it dropped, and rebuilds its table;
another sweep's folder is refused (the tables would merge)."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import pandas as pd
import pytest

from ccs_mj.experiments import sweep
from ccs_mj.experiments.sweep.project import UserError
from ccs_mj.experiments.sweep.table import comparable

# three open-loop insertions of 5 mm (a few hundredths of a second each)
SWEEP = """
name = "damage"
scenario = "paper"
cases = ["open-loop"]
targets = [1]
seeds = [0, 1, 2]

[run]
open_loop = "2.0,90"
length = 5.0
"""


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, pd.DataFrame]:
    d = tmp_path_factory.mktemp("damage")
    (d / "damage.toml").write_text(SWEEP)
    out = d / "ref"
    df = sweep.run(sweep.load(d / "damage.toml"), out_dir=out, progress="off")
    assert list(df["status"]) == ["ok"] * 3
    return d / "damage.toml", out, df


def _damaged(reference: tuple[Path, Path, pd.DataFrame], tmp_path: Path, damage: Callable[[Path, list[str]], None]
             ) -> tuple[Path, pd.DataFrame]:
    _, ref, _ = reference
    out = tmp_path / "out"
    shutil.copytree(ref, out)
    keys = list(pd.read_parquet(ref / "results.parquet")["key"])
    damage(out, keys)
    return out, pd.DataFrame()


def _resume(reference: tuple[Path, Path, pd.DataFrame], out: Path, capsys: pytest.CaptureFixture[str]
            ) -> tuple[pd.DataFrame, str]:
    path, _, ref_df = reference
    df = sweep.run(sweep.load(path), out_dir=out, progress="off")
    err = " ".join(capsys.readouterr().err.split())
    assert "Traceback" not in err
    pd.testing.assert_frame_equal(comparable(df), comparable(ref_df), check_dtype=False)
    again = pd.read_parquet(out / "results.parquet")  # the table is rebuilt, whole
    pd.testing.assert_frame_equal(comparable(again), comparable(ref_df), check_dtype=False)
    assert not list((out / "parts").glob("*.json"))  # every part folded in; a damaged one set aside
    return df, err


def _truncate(p: Path, keep: float = 0.5) -> None:
    data = p.read_bytes()
    p.write_bytes(data[: int(len(data) * keep)])


def _part(out: Path, name: str, text: str) -> None:
    (out / "parts").mkdir(exist_ok=True)
    (out / "parts" / f"{name}.json").write_text(text)


DAMAGE: dict[str, tuple[Callable[[Path, list[str]], None], str, int]] = {
    # name: (damage, what the message says, jobs that rerun)
    "parquet truncated": (lambda o, k: _truncate(o / "results.parquet"), "results.parquet: unreadable", 0),
    "parquet garbage": (lambda o, k: (o / "results.parquet").write_bytes(b"\x00garbage" * 50),
                        "results.parquet: unreadable", 0),
    "parquet empty": (lambda o, k: (o / "results.parquet").write_bytes(b""), "results.parquet: unreadable", 0),
    "parquet deleted": (lambda o, k: (o / "results.parquet").unlink(), "results.parquet: missing", 0),
    "parquet and csv truncated": (lambda o, k: (_truncate(o / "results.parquet"), _truncate(o / "results.csv", 0.6)),
                                  "(truncated?): that row is dropped", 2),
    "parquet garbage, csv not text": (lambda o, k: ((o / "results.parquet").write_bytes(b"PAR1\xff"),
                                                    (o / "results.csv").write_bytes(b"\xff\xfe\x00bad")),
                                      "results.csv: unreadable", 3),
    "one part garbage": (lambda o, k: _part(o, k[1], '{"key": "'), "unreadable (JSONDecodeError", 0),
    "one part empty": (lambda o, k: _part(o, k[1], ""), "unreadable (JSONDecodeError", 0),
    "one part a list": (lambda o, k: _part(o, k[1], "[1, 2]"), "not a row of this table", 0),
    "one part without its key": (lambda o, k: _part(o, k[1], '{"status": "ok"}'), "not a row of this table", 0),
    "a part holding another key": (lambda o, k: _part(o, k[1], json.dumps({"key": "f" * 20, "status": "ok",
                                                                           "sweep": "damage", "job": 9})),
                                   f"holds the row of key {'f' * 20}", 0),
    "sweep.json garbage": (lambda o, k: (o / "sweep.json").write_text("{not json"), "sweep.json: unreadable", 0),
    "sweep.json a list": (lambda o, k: (o / "sweep.json").write_text("[]"), "not a sweep description", 0),
    "sweep.json sessions not a list": (lambda o, k: (o / "sweep.json").write_text('{"sessions": 3}'),
                                       "'sessions' is not a list", 0),
    "lock an empty folder": (lambda o, k: ((o / ".sweep.lock").unlink(), (o / ".sweep.lock").mkdir()), "", 0),
    "lock garbage": (lambda o, k: (o / ".sweep.lock").write_bytes(b"\xff\x00zz" * 10), "", 0),
}


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_a_damaged_folder_resumes_from_what_is_intact(reference, tmp_path, capsys, kind):
    damage, said, rerun = DAMAGE[kind]
    out, _ = _damaged(reference, tmp_path, damage)
    before = pd.read_parquet(reference[1] / "results.parquet")
    df, err = _resume(reference, out, capsys)
    assert said in err
    if said:
        assert err.count("sweep damage: ") >= 1  # one line per drop, then the sweep goes on
    reran = int((df["job_wall_s"].to_numpy() != before["job_wall_s"].to_numpy()).sum())
    assert reran == rerun  # only the rows lost everywhere rerun
    assert "f" * 20 not in set(df["key"])  # never a foreign row
    if "part" in kind:
        assert len(list((out / "parts").glob("*.damaged"))) == 1
        _, err = _resume(reference, out, capsys)
        assert said not in err  # said once


def test_a_lock_folder_with_files_is_a_clear_error(reference, tmp_path):
    out, _ = _damaged(reference, tmp_path, lambda o, k: ((o / ".sweep.lock").unlink(), (o / ".sweep.lock").mkdir(),
                                                          (o / ".sweep.lock" / "mine.txt").write_text("x")))
    with pytest.raises(UserError, match="is a folder with files in it"):
        sweep.run(sweep.load(reference[0]), out_dir=out, progress="off")
    assert (out / ".sweep.lock" / "mine.txt").read_text() == "x"  # not the sweep's: left alone


def test_parts_as_a_file_is_a_clear_error(reference, tmp_path):
    out, _ = _damaged(reference, tmp_path, lambda o, k: ((o / "parts").rmdir(), (o / "parts").write_text("x")))
    with pytest.raises(UserError, match="parts is a file"):
        sweep.run(sweep.load(reference[0]), out_dir=out, progress="off")


def test_another_sweeps_folder_is_refused(reference, tmp_path):
    out, _ = _damaged(reference, tmp_path, lambda o, k: None)
    other = tmp_path / "other.toml"
    other.write_text(SWEEP.replace('name = "damage"', 'name = "other"'))
    with pytest.raises(UserError, match="holds the results of sweep 'damage'.*own --out"):
        sweep.run(sweep.load(other), out_dir=out, progress="off")
    (out / "sweep.json").unlink()  # the rows still say whose they are
    with pytest.raises(UserError, match="holds the results of sweep 'damage'"):
        sweep.run(sweep.load(other), out_dir=out, progress="off")
    df = pd.read_parquet(out / "results.parquet")
    assert set(df["sweep"]) == {"damage"} and len(df) == 3  # untouched


def test_the_dry_run_reads_a_damaged_folder(reference, tmp_path, capsys):
    from ccs_mj.cli.entry import main

    out, _ = _damaged(reference, tmp_path, lambda o, k: _truncate(o / "results.parquet"))
    assert main(["sweep", str(reference[0]), "--dry-run", "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert "0 to run, 3 kept" in cap.out and "results.parquet: unreadable" in " ".join(cap.err.split())
