"""The interactive viewer (``ccs-mj view``): clear failure without a display; a replay under Xvfb.

The Xvfb test starts a virtual X server (``apt-get install xvfb``), replays a short synthetic
run in MuJoCo's viewer for about a second in a subprocess, grabs the window's screen with
Pillow (``ImageGrab.grab(xdisplay=...)``) and checks it shows the scene, not a blank window.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ccs_mj.core.errors import UserError
from ccs_mj.render.synthetic import write_synthetic_run
from ccs_mj.render.viewer import KEY_END, KEY_HOME, KEY_RIGHT, KEY_SPACE, KEY_UP, PlayState, view_run

_CHILD = r"""
import os, sys, time
import numpy as np
from PIL import ImageGrab
from ccs_mj.render.viewer import view_run
shots = []
t0 = time.perf_counter()
def on_frame(v, i):  # the latest screen after the window has settled
    if time.perf_counter() - t0 > 0.6 or not shots:
        shots[:] = [np.asarray(ImageGrab.grab(xdisplay=os.environ["DISPLAY"]))]
n = view_run(sys.argv[1], max_wall_s=float(sys.argv[2]), on_frame=on_frame)
img = shots[-1]
np.save(sys.argv[3], img)
from PIL import Image; Image.fromarray(img).save(sys.argv[3] + ".png")
print("frames", n, flush=True)
"""


def test_no_display_fails_at_once(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    t0 = time.perf_counter()
    with pytest.raises(UserError, match="xvfb-run") as ei:
        view_run(tmp_path)
    assert "ccs-mj render" in str(ei.value) and time.perf_counter() - t0 < 1.0


def test_play_state_keys():
    st = PlayState(0.0, 100.0, 0.0, speed=5.0)
    st.advance(2.0)
    assert st.t == 10.0
    st.key(KEY_SPACE)
    st.advance(2.0)
    assert not st.playing and st.t == 10.0
    st.key(KEY_UP)
    assert st.speed == 10.0
    st.key(KEY_RIGHT)
    assert st.step == 1
    st.key(KEY_END)
    assert st.t == 100.0
    st.key(KEY_HOME)
    assert st.t == 0.0


def _free_display() -> int:
    for n in range(90, 120):
        if not Path(f"/tmp/.X11-unix/X{n}").exists() and not Path(f"/tmp/.X{n}-lock").exists():
            return n
    pytest.skip("no free X display number")


@pytest.fixture(scope="module")
def xdisplay():
    """A virtual X server for this module's tests (skips with the reason when there is none)."""
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb; .ci/run installs it when it can)")
    try:
        import glfw  # noqa: F401
        import mujoco.viewer  # noqa: F401
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"mujoco.viewer unavailable: {exc}")
    n = _free_display()
    server = subprocess.Popen([xvfb, f":{n}", "-screen", "0", "800x600x24", "-nolisten", "tcp"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(50):
            if Path(f"/tmp/.X11-unix/X{n}").exists():
                break
            time.sleep(0.1)
        else:
            pytest.skip("Xvfb did not start")
        yield f":{n}"
    finally:
        server.terminate()
        server.wait(timeout=10)


@pytest.mark.render
def test_viewer_under_xvfb(tmp_path, xdisplay):
    run_dir = write_synthetic_run(tmp_path / "r", duration_s=10.0, rate_hz=20.0)
    shot = tmp_path / "shot.npy"
    env = dict(os.environ, DISPLAY=xdisplay)
    p = subprocess.run([sys.executable, "-c", _CHILD, str(run_dir), "1.2", str(shot)], env=env,
                       capture_output=True, text=True, timeout=90)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "frames" in p.stdout
    img = np.load(shot)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    # Not blank: many distinct colours and real contrast (sky, table, tissue, obstacles, text).
    assert img.std() > 15, img.std()
    colours = np.unique(img[::4, ::4, :3].reshape(-1, 3), axis=0)
    assert len(colours) > 50, len(colours)
    # The red obstacles are in view.
    px = img[..., :3].astype(int)
    assert ((px[..., 0] > 150) & (px[..., 1] < 90) & (px[..., 2] < 90)).sum() > 5


_LIVE_CHILD = r"""
import sys, threading, time
from ccs_mj.render.synthetic import write_synthetic_run
from ccs_mj.render.viewer import view_live
run_dir = sys.argv[1]
def grow():  # the "simulation": a first checkpoint, then a longer log
    write_synthetic_run(run_dir, duration_s=10.0, rate_hz=20.0)
    time.sleep(0.6)
    write_synthetic_run(run_dir, duration_s=20.0, rate_hz=20.0)
threading.Thread(target=grow, daemon=True).start()
seen = []
n = view_live(run_dir, max_wall_s=2.0, on_frame=lambda v, i: seen.append(i), poll_s=0.1)
print("frames", n, "max", max(seen), flush=True)
"""


@pytest.mark.render
def test_view_live_follows_a_growing_log(tmp_path, xdisplay):
    env = dict(os.environ, DISPLAY=xdisplay)
    p = subprocess.run([sys.executable, "-c", _LIVE_CHILD, str(tmp_path / "live")], env=env,
                       capture_output=True, text=True, timeout=90)
    assert p.returncode == 0, p.stderr[-2000:]
    words = p.stdout.split()
    assert int(words[words.index("max") + 1]) == 400, p.stdout  # the newest sample of the grown log
