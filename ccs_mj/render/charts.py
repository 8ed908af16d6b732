"""Strip charts of a run against insertion depth, drawn with NumPy/Pillow (no matplotlib).

:class:`StripCharts` draws the static part once (axes, curves, event marks, labels) into an
RGB array; per frame :meth:`StripCharts.blit` copies it into the frame and draws the cursor
(a vertical line at the current depth and a dot on each curve), about a millisecond at
1280 px.  :func:`run_events` lists what happened where (replans, failed replans,
disturbances, pauses, an abort, a collision) with the colours of :data:`EVENT_COLORS`.

Strips: tracking error |tip − desired| [mm]; tip and shaft clearance [mm] (inf = no obstacle
near, clipped to :data:`CLEARANCE_CLIP_MM`); stylet offset δ [mm]; stylet angle θ [deg].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw

from ccs_mj.render.hud import _font
from ccs_mj.render.rundata import RunData

CLEARANCE_CLIP_MM = 10.0
BG = (22, 24, 30)
AXIS = (90, 95, 110)
TEXT = (225, 228, 235)
CURSOR = (255, 255, 255)
EVENT_COLORS: dict[str, tuple[int, int, int]] = {
    "replan": (60, 200, 255),
    "failed replan": (255, 80, 220),
    "disturbance": (255, 160, 40),
    "pause": (250, 230, 70),
    "abort": (255, 60, 60),
    "collision": (255, 30, 30),
}
CURVE_COLORS: dict[str, tuple[int, int, int]] = {
    "tracking error": (90, 230, 255),
    "tip clearance": (255, 215, 60),
    "shaft clearance": (200, 200, 215),
    "stylet offset": (140, 240, 120),
    "stylet angle": (240, 140, 240),
}


@dataclass(frozen=True)
class Event:
    kind: str  # a key of EVENT_COLORS
    t_s: float
    depth_mm: float
    label: str = ""


def pause_intervals(run: RunData, min_s: float = 0.5) -> list[tuple[int, int]]:
    """Index ranges where the insertion depth stood still for ≥ ``min_s`` (not at start or end)."""
    s = run.joints[:, 0]
    moving = np.abs(np.diff(s, prepend=s[0])) > 1e-6
    started = np.flatnonzero(s > s[0] + 0.5)
    if not started.size or run.n < 3:
        return []
    out, k, n = [], int(started[0]), run.n
    while k < n:
        if moving[k]:
            k += 1
            continue
        j = k
        while j < n and not moving[j]:
            j += 1
        if j < n and run.t[j - 1] - run.t[k] >= min_s:
            out.append((k, j - 1))
        k = j
    return out


def run_events(run: RunData) -> list[Event]:
    """Events of a run with their time [s] and depth [mm], in time order."""
    s, summ = run.joints[:, 0], run.summary
    depth_at = lambda t: float(s[int(run.index_at(t))])  # noqa: E731
    ev = [Event("replan", float(t), depth_at(t)) for t in run.replan_t]
    ev += [Event("failed replan", float(t), depth_at(t)) for t in run.replan_failed_t]
    for d in summ.get("disturbances_applied") or []:
        try:
            dd = float(d["depth_mm"])
        except (KeyError, TypeError, ValueError):
            continue
        k = int(np.clip(np.searchsorted(s, dd), 0, run.n - 1))
        ev.append(Event("disturbance", float(run.t[k]), dd))
    sup = summ.get("supervisor") or {}
    if (sup.get("pauses") or 0) > 0:
        ev += [Event("pause", float(run.t[a]), float(s[a]), f"{run.t[b] - run.t[a]:.1f} s")
               for a, b in pause_intervals(run)]
    if summ.get("stop_reason") == "aborted_unsafe" or summ.get("outcome") == "aborted_unsafe":
        ev.append(Event("abort", float(run.t[-1]), float(s[-1]), str(sup.get("abort_reason") or "unsafe")))
    col = summ.get("collision")
    if isinstance(col, dict) and col.get("t_s") is not None:
        t = float(col["t_s"])
        ev.append(Event("collision", t, depth_at(t), f"{col.get('part', '?')} / obstacle {col.get('obstacle', '?')}"))
    return sorted(ev, key=lambda e: e.t_s)


def _nice_max(v: float) -> float:
    if not (math.isfinite(v) and v > 0):
        return 1.0
    e = 10 ** math.floor(math.log10(v))
    for m in (1, 2, 2.5, 5, 10):
        if v <= m * e * 1.0001:
            return m * e
    return 10 * e


class StripCharts:
    """Stacked strip charts of ``run`` against depth, ``width × height`` px (see module docstring)."""

    def __init__(self, run: RunData, width: int, height: int, font_px: int = 12) -> None:
        self.run, self.width, self.height = run, int(width), int(height)
        self.depth = run.joints[:, 0].astype(float)
        self.events = run_events(run)
        err = run.tracking_error()
        strips: list[tuple[str, str, list[tuple[str, np.ndarray]], tuple[float, float]]] = []
        if err is not None:
            strips.append(("tracking error", "mm", [("tracking error", err)], (0.0, _nice_max(np.nanmax(err)))))
        clear = [(k, np.minimum(np.where(np.isfinite(v), v, CLEARANCE_CLIP_MM), CLEARANCE_CLIP_MM))
                 for k, v in (("tip clearance", run.tip_clearance), ("shaft clearance", run.shaft_clearance))
                 if v is not None]
        if clear:
            lo = min(0.0, float(np.nanmin([np.nanmin(v) for _, v in clear])))
            strips.append(("clearance", "mm", clear, (lo, CLEARANCE_CLIP_MM)))
        delta, theta = run.joints[:, 1], np.degrees(run.joints[:, 2])
        strips.append(("stylet offset", "mm", [("stylet offset", delta)], self._range(delta)))
        strips.append(("stylet angle", "deg", [("stylet angle", theta)], self._range(theta)))
        self.strips = strips
        self.font, self.font_px = _font(font_px), font_px
        self.left, self.right = int(8 * font_px), 12
        d0, d1 = float(np.nanmin(self.depth)), float(np.nanmax(self.depth))
        self.d0, self.d1 = d0, (d1 if d1 > d0 else d0 + 1.0)
        self.bottom = font_px + 8  # depth axis labels
        self.strip_h = (self.height - self.bottom) // len(strips)
        self.background = self._draw()
        # per-strip, per-curve pixel rows of every sample (for the cursor dots)
        self._rows = [[self._y(k, v) for _, v in curves] for k, (_, _, curves, _) in enumerate(strips)]
        self._cols = self._x(self.depth)

    @staticmethod
    def _range(v: np.ndarray) -> tuple[float, float]:
        lo, hi = float(np.nanmin(v)), float(np.nanmax(v))
        if not (math.isfinite(lo) and math.isfinite(hi)):
            return 0.0, 1.0
        pad = 0.1 * (hi - lo) if hi > lo else max(1.0, abs(hi) * 0.1)
        return lo - pad, hi + pad

    def _x(self, depth: np.ndarray) -> np.ndarray:
        w = self.width - self.left - self.right
        return self.left + (np.asarray(depth, float) - self.d0) / (self.d1 - self.d0) * (w - 1)

    def _y(self, k: int, v: np.ndarray) -> np.ndarray:
        lo, hi = self.strips[k][3]
        top, h = k * self.strip_h + 4, self.strip_h - 8
        with np.errstate(invalid="ignore"):
            return top + (1.0 - (np.clip(np.asarray(v, float), lo, hi) - lo) / (hi - lo)) * (h - 1)

    def _draw(self) -> np.ndarray:
        im = Image.new("RGB", (self.width, self.height), BG)
        dr = ImageDraw.Draw(im)
        x0, x1 = self.left, self.width - self.right
        for k, (title, unit, curves, (lo, hi)) in enumerate(self.strips):
            top, bot = k * self.strip_h + 4, (k + 1) * self.strip_h - 4
            if bot - top < 4:
                continue
            dr.rectangle([x0, top, x1, bot], outline=AXIS)
            dr.text((6, top), title, fill=TEXT, font=self.font)
            dr.text((6, top + self.font_px + 2), f"[{unit}]", fill=AXIS, font=self.font)
            dr.text((x0 + 4, top + 1), f"{hi:.3g}", fill=AXIS, font=self.font)
            dr.text((x0 + 4, bot - 1), f"{lo:.3g}", fill=AXIS, font=self.font, anchor="ld")
            if lo < 0 < hi:
                y = float(self._y(k, np.array([0.0]))[0])
                dr.line([(x0, y), (x1, y)], fill=(60, 64, 75))
            many = sum(e.kind == "replan" for e in self.events) > 20
            # replans first: a failed replan, a disturbance or a pause at the same pixel stays visible
            for e in sorted(self.events, key=lambda e: e.kind != "replan"):
                x = float(self._x(np.array([e.depth_mm]))[0])
                y1 = top + 6 if (many and e.kind == "replan") else bot - 1  # many replans: ticks at the top
                dr.line([(x, top + 1), (x, y1)], fill=EVENT_COLORS[e.kind], width=2 if e.kind in
                        ("collision", "abort") else 1)
            for name, v in curves:
                xs, ys = self._x(self.depth), self._y(k, v)
                ok = np.isfinite(xs) & np.isfinite(ys)
                keep = np.unique(np.linspace(0, len(xs) - 1, min(len(xs), 4 * self.width)).astype(int))
                keep = keep[ok[keep]]
                if keep.size > 1:
                    dr.line(list(zip(xs[keep].tolist(), ys[keep].tolist(), strict=True)), fill=CURVE_COLORS[name],
                            width=1)
        # depth axis
        yb = self.height - self.bottom + 2
        for d in np.linspace(self.d0, self.d1, 6):
            x = float(self._x(np.array([d]))[0])
            dr.text((x, yb), f"{d:.0f}", fill=AXIS, font=self.font, anchor="ma")
        dr.text((6, yb), "depth [mm]", fill=TEXT, font=self.font)
        return np.asarray(im, dtype=np.uint8).copy()

    def blit(self, out: np.ndarray, i: int) -> np.ndarray:
        """Copy the background into ``out`` (height × width × 3 view) and draw the cursor of sample ``i``."""
        out[...] = self.background
        c = self._cols[i]
        if not math.isfinite(c):
            return out
        c = int(round(c))
        out[:self.height - self.bottom, c] = CURSOR
        for k, (_, _, curves, _) in enumerate(self.strips):
            for (name, _), rows in zip(curves, self._rows[k], strict=True):
                r = rows[i]
                if math.isfinite(r):
                    r = int(round(r))
                    out[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3] = CURVE_COLORS[name]
        return out


def legend_items(run: RunData, events: list[Event]) -> list[tuple[tuple[int, int, int], str]]:
    """(colour, text) rows of the legend: scene colours, curves, and the events that occur."""
    items = [((255, 217, 26), "tip"), ((26, 242, 255), "desired point / history"),
             ((64, 128, 255), "trajectory being tracked"), ((224, 224, 242), "needle shaft")]
    items += [(CURVE_COLORS[k], k) for k in CURVE_COLORS]
    counts: dict[str, int] = {}
    for e in events:
        counts[e.kind] = counts.get(e.kind, 0) + 1
    for kind, col in EVENT_COLORS.items():
        if kind in counts:
            extra = next((e.label for e in events if e.kind == kind and e.label and kind in ("abort", "collision")), "")
            items.append((col, f"{kind} ({counts[kind]})" + (f": {extra}" if extra else "")))
    return items


def draw_legend(width: int, height: int, run: RunData, events: list[Event], font_px: int = 12,
                title: str = "") -> np.ndarray:
    """A static legend panel (height × width × 3 uint8): colour swatches in two columns."""
    im = Image.new("RGB", (width, height), BG)
    dr = ImageDraw.Draw(im)
    font = _font(font_px)
    y0 = 4
    if title:
        dr.text((8, y0), title, fill=TEXT, font=font)
        y0 += font_px + 6
    items = legend_items(run, events)
    outcome = run.summary.get("outcome")
    if outcome:
        items.append(((255, 255, 255), f"outcome: {outcome}"))
    rows = max(1, (height - y0) // (font_px + 5))
    col_w = width // 2
    for k, (col, text) in enumerate(items):
        cx, r = (k // rows) * col_w, k % rows
        if cx >= width:
            break
        y = y0 + r * (font_px + 5)
        dr.rectangle([cx + 8, y + 2, cx + 22, y + font_px - 1], fill=col)
        dr.text((cx + 28, y), text, fill=TEXT, font=font)
    return np.asarray(im, dtype=np.uint8).copy()
