"""``ccs-mj run --viewer``: a run shown live in MuJoCo's viewer.

Without a display the command fails at once, before any simulation, with the message of
``ccs-mj view``. Under Xvfb (the fixture of ``test_viewer.py``; skipped with the reason when Xvfb or
glfw is missing) a short open-loop run is co-simulated with :class:`LiveViewer` as its per-tick
callback in a subprocess: the window follows the run while it is simulated (the sample shown
grows), the last frame shows the last tick, and the screenshot shows the scene, not a blank window.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest
from test_viewer import xdisplay  # noqa: F401  (the Xvfb fixture)

from ccs_mj.cli.entry import main
from ccs_mj.render.viewer import NO_DISPLAY

_CHILD = r"""
import os, sys, time
import numpy as np
from PIL import ImageGrab
from ccs_mj.scenario import schema as S
from ccs_mj.render.rundata import scene_run
from ccs_mj.render.viewer import LiveViewer
from ccs_mj.app.runner import run
sc = S.load("paper")
seen, shots = [], []
def on_frame(v, i):
    seen.append(i)
def on_tick(tick, cmd):  # slow the simulation down a little so that the window shows it running
    lv.on_tick(tick, cmd)
    if tick.index % 20 == 0:
        time.sleep(0.01)
lv = LiveViewer(scene_run(sc, 1), title="live test", on_frame=on_frame)
res = run(sc, 1, 0, "open-loop", open_loop="3.0,90", length=12.0, on_tick=on_tick)
during = list(seen)
def grab(v, i):
    seen.append(i)
    shots[:] = [np.asarray(ImageGrab.grab(xdisplay=os.environ["DISPLAY"]))]
lv.on_frame = grab
lv.finish("finished", hold_s=0.8)
np.save(sys.argv[1], shots[-1])
print("ticks", len(res.log["t"]), "during", len(during), min(during), max(during), "last", seen[-1], flush=True)
"""


def test_run_viewer_without_display_fails_before_the_simulation(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    t0 = time.perf_counter()
    assert main(["run", "--viewer", "--no-video", "--out", str(tmp_path / "r")]) == 2
    assert time.perf_counter() - t0 < 5.0  # a run of the paper scenario takes longer
    err = capsys.readouterr().err
    assert NO_DISPLAY in err and "Traceback" not in err
    assert not (tmp_path / "r").exists()  # nothing was simulated or written


@pytest.mark.render
def test_live_viewer_under_xvfb(tmp_path, xdisplay):  # noqa: F811
    shot = tmp_path / "shot.npy"
    env = dict(os.environ, DISPLAY=xdisplay)
    p = subprocess.run([sys.executable, "-c", _CHILD, str(shot)], env=env, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    words = p.stdout.split()
    ticks = int(words[words.index("ticks") + 1])
    k = words.index("during")
    n_during, first, last_during = (int(w) for w in words[k + 1:k + 4])
    assert ticks > 1000  # 12 mm at 1 mm/s, 100 Hz
    assert n_during >= 3 and first < last_during  # the window followed the run while it was simulated
    assert int(words[words.index("last") + 1]) == ticks - 1  # and ends on its last tick
    img = np.load(shot)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    assert img.std() > 15, img.std()  # not blank: sky, table, tissue, obstacles, text
    colours = np.unique(img[::4, ::4, :3].reshape(-1, 3), axis=0)
    assert len(colours) > 50, len(colours)
    px = img[..., :3].astype(int)
    assert ((px[..., 0] > 150) & (px[..., 1] < 90) & (px[..., 2] < 90)).sum() > 5  # the red obstacles
