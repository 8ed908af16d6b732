"""Each camera's video gets its own file name: single-camera videos never overwrite each other
or the composed ``video.mp4``."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from ccs_mj.cli.entry import main  # noqa: E402
from ccs_mj.render.cameras import CAMERAS  # noqa: E402
from ccs_mj.render.synthetic import write_synthetic_run  # noqa: E402
from ccs_mj.render.video import default_output  # noqa: E402


def test_default_names_differ_per_camera_and_format(tmp_path):
    names = {default_output(tmp_path, fmt, "single", cam).name for cam in CAMERAS for fmt in ("mp4", "gif", "png")}
    assert len(names) == 3 * len(CAMERAS)
    assert default_output(tmp_path, "mp4", "single", "follow").name == "video-follow.mp4"
    assert default_output(tmp_path, "gif", "single", "top").name == "video-top.gif"
    assert default_output(tmp_path, "png", "single", "side").name == "frames-side"
    assert default_output(tmp_path, "mp4", "composed", "follow").name == "video.mp4"  # the overview's camera


@pytest.mark.render
def test_render_single_follow_writes_video_follow(tmp_path, capsys):
    run_dir = write_synthetic_run(tmp_path / "r", duration_s=6.0, rate_hz=10.0)
    small = ["--width", "96", "--height", "64", "--fps", "4", "--duration", "0.5"]
    assert main(["render", str(run_dir), "--layout", "single", "--camera", "follow", *small]) == 0
    assert Path(capsys.readouterr().out.strip()) == run_dir / "video-follow.mp4"
    assert main(["render", str(run_dir), "--layout", "single", "--camera", "top", *small]) == 0
    assert Path(capsys.readouterr().out.strip()) == run_dir / "video-top.mp4"
    follow, top = (run_dir / "video-follow.mp4").read_bytes(), (run_dir / "video-top.mp4").read_bytes()
    assert follow[4:8] == b"ftyp" and top[4:8] == b"ftyp" and follow != top
    assert not (run_dir / "video.mp4").exists()
