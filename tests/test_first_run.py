"""A first run: the base install has what the main job needs, every output's needs are checked before the
simulation, the kernels' compile says so once, and the run shows its progress on a terminal only."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from ccs_mj.cli.entry import main
from ccs_mj.tools.warmup import CACHED, COMPILING, kernels_cached

ROOT = Path(__file__).resolve().parents[1]
QUICK = ["run", "--open-loop", "3,0", "--length", "3"]


def test_the_base_install_has_the_video_writer_and_the_progress_bar():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = {d.split(">")[0].split("<")[0].split("=")[0].strip() for d in project["dependencies"]}
    assert {"imageio-ffmpeg", "tqdm"} <= core
    assert "video" in project["optional-dependencies"]  # README's '.[video]' stays installable


def test_a_missing_mp4_writer_is_refused_before_the_simulation(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails as if it were not installed
    out = tmp_path / "run"
    assert main([*QUICK, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "imageio-ffmpeg" in err and "--no-video" in err and "Traceback" not in err
    assert not out.exists()  # nothing was simulated, no folder was made


def test_a_missing_gl_backend_is_refused_before_the_simulation(tmp_path, capsys, monkeypatch):
    import ccs_mj.render.gl as gl

    def no_gl(width, height):
        raise gl.GLUnavailable("could not create an OpenGL context (egl: test). " + gl.INSTALL_HINT)

    monkeypatch.setattr(gl, "create_context", no_gl)
    out = tmp_path / "run"
    assert main([*QUICK, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "apt-get install libegl1" in err and "Traceback" not in err
    assert not out.exists()


def test_kernels_are_cached_after_the_session_warmup_and_not_in_an_empty_cache(tmp_path):
    assert kernels_cached() is True  # tests/conftest.py warmed them up
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "empty-cache")}
    code = "from ccs_mj.tools.warmup import kernels_cached; print(kernels_cached())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_warmup_says_the_kernels_are_compiled(capsys):
    assert main(["warmup"]) == 0
    assert capsys.readouterr().out.strip() == CACHED
    assert main(["warmup", "--quiet"]) == 0
    assert capsys.readouterr().out == ""


def test_a_cold_cache_prints_one_line_before_the_run(tmp_path, capsys, monkeypatch):
    import ccs_mj.planning.kernel_cache as kernel_cache

    monkeypatch.setattr(kernel_cache, "kernels_cached", lambda: False)
    assert main([*QUICK, "--no-video", "--out", str(tmp_path / "a")]) == 0
    assert capsys.readouterr().err.splitlines() == [COMPILING]
    assert main([*QUICK, "--no-video", "--quiet", "--out", str(tmp_path / "b")]) == 0
    assert capsys.readouterr().err == ""


def test_progress_shows_on_a_terminal_only_and_not_with_quiet(tmp_path, capsys, monkeypatch):
    assert main([*QUICK, "--no-video", "--out", str(tmp_path / "a")]) == 0
    assert capsys.readouterr().err == ""  # not a terminal: nothing
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert main([*QUICK, "--no-video", "--out", str(tmp_path / "b")]) == 0
    err = capsys.readouterr().err
    assert "open-loop:" in err and "/3.0 mm" in err
    assert main([*QUICK, "--no-video", "--quiet", "--out", str(tmp_path / "c")]) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("argv", [["warmup", "--help"], ["run", "--help"]])
def test_help_names_warmup_and_quiet(argv, capsys):
    with pytest.raises(SystemExit):
        main(argv)
    out = capsys.readouterr().out
    assert ("--quiet" in out)
