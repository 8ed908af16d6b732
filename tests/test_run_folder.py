"""Run folders: default names that follow the run, a run marker, nothing deleted that a run did not write,
one writer at a time, clean errors for output paths that cannot work, a full disk and an interruption."""

from __future__ import annotations

import errno
import fcntl
import json
import os
from pathlib import Path

import pytest

from ccs_mj.app.runner import default_out
from ccs_mj.cli.entry import main
from ccs_mj.core.run_folder import LOCK, MARKER, read_marker

QUICK = ["run", "--open-loop", "3,0", "--length", "3", "--no-video"]


def _err_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ": error: " in ln]
    assert len(lines) == 1, err
    return lines[0]


def _user_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name not in (MARKER, LOCK))


# --- default folder names ----------------------------------------------------------------------------------


def test_the_main_job_keeps_its_folder_and_every_option_that_changes_the_run_changes_it():
    assert default_out("paper", "intraop", 1, 0) == Path("renders/paper-intraop-t1-s0")
    assert default_out("paper", "intraop", 1, 0, rest={"open_loop": None, "set": [], "scenario_file": None}) \
        == Path("renders/paper-intraop-t1-s0")  # defaults add nothing
    names = {default_out("paper", "intraop", 1, 0).name,
             default_out("paper", "intraop", 1, 0, static=True).name,
             default_out("paper", "intraop", 1, 0, disturbances=False).name,
             default_out("paper", "intraop", 1, 0, static=True, disturbances=False).name,
             default_out("paper", "preop", 1, 0).name, default_out("paper", "intraop", 2, 0).name,
             default_out("paper", "intraop", 1, 1).name,
             default_out("paper", "open-loop", 1, 0, rest={"open_loop": "3,90"}).name,
             default_out("paper", "open-loop", 1, 0, rest={"open_loop": "3,90", "length": 5.0}).name,
             default_out("paper", "intraop", 1, 0, rest={"set": ["needle.k=2.5e-3"]}).name,
             default_out("paper", "intraop", 1, 0, rest={"planner_class": "p.py:P"}).name,
             default_out("paper", "intraop", 1, 0, rest={"scenario_file": "/x/paper.toml"}).name}
    assert len(names) == 12
    assert default_out("paper", "intraop", 1, 0, static=True, disturbances=False).name \
        == "paper-intraop-t1-s0-static-nodist"


def test_readme_static_run_does_not_touch_the_main_jobs_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    main_job = tmp_path / "renders" / "paper-intraop-t1-s0"
    main_job.mkdir(parents=True)
    (main_job / "video.mp4").write_text("the main job's video")
    assert main(["run", "--case", "open-loop", "--open-loop", "3,0", "--length", "3", "--static",
                 "--no-disturbance", "--no-video"]) == 0
    assert (main_job / "video.mp4").read_text() == "the main job's video"
    out = capsys.readouterr().out
    written = [ln for ln in out.splitlines() if ln.startswith("wrote ")][0]
    assert "paper-open-loop-t1-s0-static-nodist-" in written


def test_a_hostile_scenario_name_stays_one_folder_under_renders(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    from ccs_mj.scenario.schema import resolve

    text = resolve("paper").read_text()
    for name in ("../../escaped", "a/b\\\\c", "\\u0000nul", "x" * 400, "\\u001b[2J\\u001b[31mFAKE"):
        path = tmp_path / "s.toml"
        path.write_text(text.replace('name = "paper"', f'name = "{name}"', 1))
        assert main(["run", "--scenario", str(path), *QUICK[1:]]) == 0, capsys.readouterr().err
        out = capsys.readouterr().out
        assert "\x1b" not in out and "\x00" not in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["renders", "s.toml"]  # nothing outside renders/
    runs = list((tmp_path / "renders").iterdir())
    assert len(runs) == 5 and all(len(p.name) < 120 and p.is_dir() for p in runs)
    assert all((p / "log.npz").is_file() for p in runs)


# --- the run marker -----------------------------------------------------------------------------------------


def test_the_same_run_replaces_only_its_own_files(tmp_path, capsys):
    out = tmp_path / "run"
    argv = [*QUICK, "--out", str(out)]
    assert main(argv) == 0
    marker = read_marker(out)
    assert marker["status"] == "complete"
    assert marker["files"] == ["log.npz", "scenario.json", "summary.json"]
    (out / "video-holiday.mp4").write_text("mine")
    (out / "notes.txt").write_text("mine")
    first = (out / "summary.json").stat().st_mtime_ns
    assert main(argv) == 0
    assert _user_files(out) == ["log.npz", "notes.txt", "scenario.json", "summary.json", "video-holiday.mp4"]
    assert (out / "summary.json").stat().st_mtime_ns >= first


def test_another_run_into_the_folder_is_refused_and_deletes_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    assert main([*QUICK, "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert main([*QUICK, "--static", "--out", str(out)]) == 2
    assert "holds the outputs of another run" in _err_line(capsys)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


def test_a_folder_without_a_marker_is_never_emptied(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "video-holiday.mp4").write_text("mine")
    (out / "video.gif").write_text("mine")
    assert main([*QUICK, "--out", str(out)]) == 0  # new names only: the run writes beside them
    assert (out / "video-holiday.mp4").read_text() == "mine" and (out / "video.gif").read_text() == "mine"
    other = tmp_path / "other"
    other.mkdir()
    (other / "summary.json").write_text("{}")  # a name the run writes, not written by it
    assert main([*QUICK, "--out", str(other)]) == 2
    line = _err_line(capsys)
    assert "summary.json" in line and MARKER in line
    assert _user_files(other) == ["summary.json"] and (other / "summary.json").read_text() == "{}"


def test_render_adds_its_video_to_the_run_marker(tmp_path, capsys):
    from ccs_mj.render.video import FrameSink, render_run  # noqa: F401  (the render extra is there)

    out = tmp_path / "run"
    assert main([*QUICK, "--out", str(out)]) == 0
    pytest.importorskip("imageio")
    try:
        path = render_run(out, fmt="gif", width=64, height=48, duration_s=0.1, fps=10, layout="single")
    except Exception as exc:  # no GL on this machine
        pytest.skip(f"offscreen rendering unavailable: {exc}")
    assert path.name in read_marker(out)["files"]
    assert main([*QUICK, "--out", str(out)]) == 0  # the same run again: its video goes with its log
    assert not path.exists()


# --- output paths that cannot work -------------------------------------------------------------------------


def _dangling(tmp_path: Path) -> str:
    link = tmp_path / "dangling"
    link.symlink_to(tmp_path / "nowhere")
    return str(link)


def _loop(tmp_path: Path) -> str:
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    return str(tmp_path / "a" / "run")


@pytest.mark.parametrize("make, fragment", [
    (lambda t: "", "empty path"),
    (lambda t: "/", "root of the file system"),
    (lambda t: str(t / ".." / ".." / ".." / ".." / ".." / ".." / ".." / ".." / ".."), "root of the file system"),
    (_dangling, "symbolic link"),
    (_loop, "symbolic link"),
    (lambda t: str(t / ("x" * 300)), "300 bytes long"),
    (lambda t: str(t / "ok" / ("y" * 300) / "run"), "300 bytes long"),
], ids=["empty", "root", "root-by-dots", "dangling-symlink", "symlink-loop", "long-component", "long-inner"])
def test_an_output_path_that_cannot_work_is_refused_cleanly(tmp_path, capsys, make, fragment):
    try:
        code = main([*QUICK, "--out", make(tmp_path)])
    except SystemExit as exc:  # argparse refuses the empty path itself
        code = exc.code
    assert code == 2
    assert fragment in _err_line(capsys)
    assert not list(Path("/").glob("log.npz"))


# --- one writer at a time ----------------------------------------------------------------------------------


def test_a_second_run_into_a_locked_folder_exits_2(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    with open(out / LOCK, "a+") as held:  # the test holds the lock, as a running 'ccs-mj run' does
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.write("4242")
        held.flush()
        assert main([*QUICK, "--out", str(out)]) == 2
        line = _err_line(capsys)
        assert "another run (pid 4242) is writing this folder" in line
        assert not (out / "log.npz").exists()
    assert main([*QUICK, "--out", str(out)]) == 0  # released: the run goes ahead


# --- a full disk, an interruption --------------------------------------------------------------------------


@pytest.mark.parametrize("nth", [1, 2, 3, 4, 5])  # the marker, scenario.json, log, summary, marker
def test_a_full_disk_is_one_line_and_leaves_no_half_written_pair(tmp_path, capsys, monkeypatch, nth):
    import ccs_mj.core.runlog as runlog

    out = tmp_path / "run"
    calls = {"n": 0}
    real_fsync = os.fsync

    def full(fd):
        calls["n"] += 1
        if calls["n"] >= nth:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_fsync(fd)

    monkeypatch.setattr(runlog.os, "fsync", full)
    assert main([*QUICK, "--out", str(out)]) == 2
    line = _err_line(capsys)
    assert "No space left on device" in line and "free some space" in line
    names = [p.name for p in out.iterdir()] if out.exists() else []
    assert not [n for n in names if n.endswith(".tmp")], names  # no temporary file left behind
    monkeypatch.undo()
    if (out / "log.npz").exists() and (out / "summary.json").exists():
        from ccs_mj.core.errors import UserError
        from ccs_mj.core.runlog import load_log

        try:
            _, summary = load_log(out)  # a pair read back is a pair from one moment
        except UserError as exc:
            assert "different moments" in str(exc)
        else:
            assert summary["log_sha256"]


def test_an_interrupted_run_exits_130_and_says_interrupted(tmp_path, capsys, monkeypatch):
    import ccs_mj.sim.cosim as cosim

    ticks = {"n": 0}
    real = cosim.Cosim.step

    def step(self, command):
        ticks["n"] += 1
        if ticks["n"] == 50:
            raise KeyboardInterrupt
        return real(self, command)

    monkeypatch.setattr(cosim.Cosim, "step", step)
    out = tmp_path / "run"
    assert main([*QUICK, "--out", str(out)]) == 130
    assert "interrupted" in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "interrupted" and summary["complete"] is False
    assert read_marker(out)["status"] == "interrupted"
