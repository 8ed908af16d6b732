"""Render benchmarks: frames/s of render + H.264 encode (composed 1280×720 and single 640×480), default videos.

Run ``MUJOCO_GL=egl python benchmarks/bench_render.py [--quick] [--run RUN_DIR]``;
``run(quick)`` returns rows {name, value, unit, target, holds} for ``ccs-mj bench``.
Targets: the composed default frame (close-up, overview, legend, strip charts; 1280×720)
rendered + encoded at ≥ 45 frames/s and the default composed video (20 s at 30 fps = 600
frames) of a full 185 s run in < 20 s, with the time per panel as info rows; ≥ 60 frames/s
render + encode of a single 640×480 camera and its 600-frame video in < 15 s.  Without
``--run`` a synthetic 185 s log sampled at 100 Hz (the co-simulation's control rate) is used.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from ccs_mj.render.replay import RunReplay, frame_times  # noqa: E402
from ccs_mj.render.rundata import load_run  # noqa: E402
from ccs_mj.render.synthetic import write_synthetic_run  # noqa: E402
from ccs_mj.render.video import FrameSink, iter_frames, render_run  # noqa: E402

FPS_TARGET = 60.0
FPS_TARGET_ISO = 120.0  # render + encode of the iso camera at 640x480 on this CPU (software EGL)
VIDEO_TARGET_S = 15.0
COMPOSED_FPS_TARGET = 45.0
COMPOSED_VIDEO_TARGET_S = 20.0


def _composed_fps(run_dir: Path, tmp: Path, n_frames: int) -> tuple[float, dict[str, float]]:
    """Frames/s of the composed 1280×720 frame + MP4 encode, and ms per frame of each panel."""
    from ccs_mj.render.layout import ComposedReplay
    from ccs_mj.render.paths import load_trajectories

    run = load_run(run_dir)
    idx = np.atleast_1d(run.index_at(frame_times(float(run.t[0]), float(run.t[-1]), n_frames)))
    timings: dict[str, float] = {}
    tracked, _ = load_trajectories(run_dir)
    with ComposedReplay(run, (1280, 720), trajectory=tracked, overview_every=2) as comp:
        comp.frame(int(idx[0]))
        timings.clear()
        comp.timings = timings
        with FrameSink(tmp / "fps_composed.mp4", "mp4", 30) as sink:
            t0 = time.perf_counter()
            for f in comp.frames(idx):  # what render_run does: pipelined panels
                t1 = time.perf_counter()
                sink.append(f)
                timings["encode handoff"] = timings.get("encode handoff", 0.0) + time.perf_counter() - t1
        dt = time.perf_counter() - t0
    return n_frames / dt, {k: 1000.0 * v / n_frames for k, v in timings.items()}


def _fps(run_dir: Path, tmp: Path, n_frames: int, camera: str = "iso", encode: bool = True) -> float:
    """Frames/s of replay + HUD (+ MP4 encode) at 640×480 (after one warm-up frame)."""
    run = load_run(run_dir)
    times = frame_times(float(run.t[0]), float(run.t[-1]), n_frames)
    idx = np.atleast_1d(run.index_at(times))
    with RunReplay(run, (640, 480), camera) as rp:
        rp.frame(int(idx[0]))
        if not encode:
            t0 = time.perf_counter()
            for _ in iter_frames(rp, times):
                pass
            return n_frames / (time.perf_counter() - t0)
        with FrameSink(tmp / f"fps_{camera}.mp4", "mp4", 30) as sink:
            t0 = time.perf_counter()
            for f in iter_frames(rp, times):  # what render_run does: pipelined frames + HUD
                sink.append(f)
            # the encoder drains when the sink closes; that is included
        return n_frames / (time.perf_counter() - t0)


def run(quick: bool = False, run_dir: Path | str | None = None) -> list[dict]:
    """Measure; ``quick`` uses 120 frames for the fps figure and skips the full video."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_render_") as td:
        tmp = Path(td)
        rd = Path(run_dir) if run_dir else write_synthetic_run(tmp / "run", duration_s=185.0, rate_hz=100.0)
        fps, split = _composed_fps(rd, tmp, 60 if quick else 300)
        rows.append({"name": "composed render+encode 1280x720", "value": fps, "unit": "frames/s",
                     "target": f">= {COMPOSED_FPS_TARGET:.0f}", "holds": fps >= COMPOSED_FPS_TARGET})
        labels = {"closeup": "close-up 768x432", "overview": "overview 512x288 (every 2nd frame)",
                  "charts": "charts + legend blit", "hud": "HUD text", "encode handoff": "encoder queue wait"}
        for k, v in split.items():
            rows.append({"name": f"  composed frame: {labels.get(k, k)}", "value": v, "unit": "ms/frame",
                         "target": "(info)", "holds": None})
        if not quick:
            t0 = time.perf_counter()
            render_run(rd, tmp / "video.mp4", progress=False)
            dt = time.perf_counter() - t0
            rows.append({"name": "default composed video of a 185 s run", "value": dt, "unit": "s",
                         "target": f"< {COMPOSED_VIDEO_TARGET_S:.0f} s", "holds": dt < COMPOSED_VIDEO_TARGET_S})
        for cam in (("iso",) if quick else ("iso", "follow")):
            # median of 3: the software renderer's rate varies by ~10 % from one pass to the next
            fps = float(np.median([_fps(rd, tmp, 120 if quick else 300, cam) for _ in range(1 if quick else 3)]))
            goal = FPS_TARGET_ISO if cam == "iso" else FPS_TARGET
            rows.append({"name": f"render+encode 640x480 ({cam} camera, median of {1 if quick else 3})", "value": fps,
                         "unit": "frames/s",
                         "target": f">= {goal:.0f}", "holds": fps >= goal})
        fps = _fps(rd, tmp, 120 if quick else 300, "iso", encode=False)
        rows.append({"name": "render only (no encode), 640x480 iso", "value": fps, "unit": "frames/s",
                     "target": "(info)", "holds": True})
        if not quick:
            t0 = time.perf_counter()
            render_run(rd, tmp / "video-iso.mp4", progress=False, layout="single")
            dt = time.perf_counter() - t0
            rows.append({"name": "single-camera iso video of a 185 s run (600 frames, incl. load)", "value": dt,
                         "unit": "s", "target": f"< {VIDEO_TARGET_S:.0f} s", "holds": dt < VIDEO_TARGET_S})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames, no full video")
    ap.add_argument("--run", type=Path, default=None, help="a real run directory instead of the synthetic log")
    a = ap.parse_args()
    for r in run(a.quick, a.run):
        st = "info" if r["holds"] is None else "ok" if r["holds"] else "MISSED"
        print(f"{r['name']:<58} {r['value']:8.2f} {r['unit']:<9} target {r['target']:<7} {st}")


if __name__ == "__main__":
    main()
