"""Render benchmarks: frames/s of render + HUD + H.264 encode at 640×480, and the default video.

Run ``MUJOCO_GL=egl python benchmarks/bench_render.py [--quick] [--run RUN_DIR]``;
``run(quick)`` returns rows {name, value, unit, target, holds} for ``ccs-mj bench``.
Targets: ≥ 60 frames/s render + encode at 640×480; the default video (20 s at 30 fps = 600
frames) of a full 185 s run in < 15 s.  Without ``--run`` a synthetic 185 s log sampled at
100 Hz (the co-simulation's control rate) is used.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from ccs_mj.render.hud import draw_hud, hud_lines, run_title  # noqa: E402
from ccs_mj.render.replay import RunReplay, frame_times  # noqa: E402
from ccs_mj.render.rundata import load_run  # noqa: E402
from ccs_mj.render.synthetic import write_synthetic_run  # noqa: E402
from ccs_mj.render.video import FrameSink, render_run  # noqa: E402

FPS_TARGET = 60.0
VIDEO_TARGET_S = 15.0


def _fps(run_dir: Path, tmp: Path, n_frames: int, camera: str = "iso", encode: bool = True) -> float:
    """Frames/s of replay + HUD (+ MP4 encode) at 640×480 (after one warm-up frame)."""
    run = load_run(run_dir)
    times = frame_times(float(run.t[0]), float(run.t[-1]), n_frames)
    idx = np.atleast_1d(run.index_at(times))
    title = run_title(run)
    with RunReplay(run, (640, 480), camera) as rp:
        rp.frame(int(idx[0]))
        if not encode:
            t0 = time.perf_counter()
            for i in idx:
                draw_hud(rp.frame(int(i)), hud_lines(run, int(i), title))
            return n_frames / (time.perf_counter() - t0)
        with FrameSink(tmp / f"fps_{camera}.mp4", "mp4", 30) as sink:
            t0 = time.perf_counter()
            for i in idx:
                f = rp.frame(int(i))
                draw_hud(f, hud_lines(run, int(i), title))
                sink.append(f)
            # the encoder drains when the sink closes; that is included
        return n_frames / (time.perf_counter() - t0)


def run(quick: bool = False, run_dir: Path | str | None = None) -> list[dict]:
    """Measure; ``quick`` uses 120 frames for the fps figure and skips the full video."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_render_") as td:
        tmp = Path(td)
        rd = Path(run_dir) if run_dir else write_synthetic_run(tmp / "run", duration_s=185.0, rate_hz=100.0)
        for cam in (("iso",) if quick else ("iso", "follow")):
            fps = _fps(rd, tmp, 120 if quick else 300, cam)
            rows.append({"name": f"render+encode 640x480 ({cam} camera)", "value": fps, "unit": "frames/s",
                         "target": f">= {FPS_TARGET:.0f}", "holds": fps >= FPS_TARGET})
        fps = _fps(rd, tmp, 120 if quick else 300, "iso", encode=False)
        rows.append({"name": "render only (no encode), 640x480 iso", "value": fps, "unit": "frames/s",
                     "target": "(info)", "holds": True})
        if not quick:
            t0 = time.perf_counter()
            render_run(rd, tmp / "video.mp4", progress=False)
            dt = time.perf_counter() - t0
            rows.append({"name": "default video of a 185 s run (600 frames, incl. load)", "value": dt,
                         "unit": "s", "target": f"< {VIDEO_TARGET_S:.0f} s", "holds": dt < VIDEO_TARGET_S})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames, no full video")
    ap.add_argument("--run", type=Path, default=None, help="a real run directory instead of the synthetic log")
    a = ap.parse_args()
    for r in run(a.quick, a.run):
        print(f"{r['name']:<58} {r['value']:8.2f} {r['unit']:<9} target {r['target']:<7} "
              f"{'ok' if r['holds'] else 'MISSED'}")


if __name__ == "__main__":
    main()
