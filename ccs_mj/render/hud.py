"""Heads-up text burnt into frames (Pillow): time, depth, tracking error, replans.

The text is drawn once per frame into a small RGBA patch and alpha-blended into the
top-left corner of the frame in place, so the cost does not grow with the frame size.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from ccs_mj.render.renderer import RunData


@lru_cache(maxsize=8)
def _font(size_px: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=size_px)
    except TypeError:  # Pillow < 10.1 (no scalable default font)
        return ImageFont.load_default()


def hud_lines(run: RunData, i: int, title: str | None = None) -> list[str]:
    """HUD text of sample ``i``: title, time [s], depth (cannula s) [mm], tracking error [mm], replans."""
    t = float(run.t[i])
    lines = [title] if title else []
    lines.append(f"t {t:7.1f} s    depth {float(run.joints[i, 0]):6.1f} mm")
    err = run.tracking_error()
    if err is not None:
        e = float(err[i])
        lines.append("tracking error " + (f"{e:5.2f} mm" if math.isfinite(e) else "  -- mm"))
    if run.desired is not None or run.replan_t.size:
        lines.append(f"replans {run.replans_until(t)}")
    return lines


def run_title(run: RunData) -> str:
    """One-line description from ``summary.json`` (scenario, case, target)."""
    s = run.summary
    parts = [str(s["scenario"])] if s.get("scenario") else []
    if s.get("case"):
        parts.append(f"Case {s['case']}")
    if s.get("target_index"):
        parts.append(f"target {s['target_index']}")
    return "  ".join(parts)


def draw_hud(frame: np.ndarray, lines: list[str], scale: float = 1.0) -> np.ndarray:
    """Blend ``lines`` (white on translucent black) into the top-left of ``frame`` (H×W×3 uint8), in place."""
    if not lines:
        return frame
    h, w = frame.shape[:2]
    size = max(10, int(round(14 * scale * h / 480)))
    font = _font(size)
    pad, gap = max(3, size // 3), max(2, size // 4)
    widths = [font.getbbox(line)[2] for line in lines]
    pw = min(w, max(widths) + 2 * pad)
    ph = min(h, len(lines) * (size + gap) + 2 * pad - gap)
    patch = Image.new("RGBA", (pw, ph), (0, 0, 0, 140))
    draw = ImageDraw.Draw(patch)
    for k, line in enumerate(lines):
        draw.text((pad, pad + k * (size + gap)), line, fill=(255, 255, 255, 255), font=font)
    rgba = np.asarray(patch, dtype=np.float32)
    alpha = rgba[..., 3:4] / 255.0
    region = frame[:ph, :pw].astype(np.float32)
    frame[:ph, :pw] = (rgba[..., :3] * alpha + region * (1.0 - alpha) + 0.5).astype(np.uint8)
    return frame
