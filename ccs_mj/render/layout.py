"""The composed video frame: close-up, overview, legend and strip charts in one picture.

Default 1280×720 layout (:class:`Layout`, pixel boxes ``(x, y, width, height)``)::

    +-----------------------------+---------------+
    | close-up (follow camera,    | overview (iso)|
    | tip, obstacles nearby, path | robot, tissue |
    | tracked, trajectory so far, +---------------+
    | target; HUD text)           | legend        |
    +-----------------------------+---------------+
    | strip charts vs depth: tracking error, clearance, δ, θ; events; cursor    |
    +---------------------------------------------------------------------------+

:class:`ComposedReplay` renders a frame of a run as one ``H×W×3`` uint8 array; the two 3-D
panels are two :class:`~ccs_mj.render.replay.RunReplay` (a GL context each), the charts and
legend are drawn once and blitted (:mod:`ccs_mj.render.charts`).  :meth:`ComposedReplay.project_mm`
maps world points [mm] to pixels of the composed frame (close-up panel by default).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from ccs_mj.render.charts import StripCharts, draw_legend
from ccs_mj.render.decorations import Style
from ccs_mj.render.hud import draw_hud, hud_lines, run_title
from ccs_mj.render.paths import Tracked
from ccs_mj.render.replay import RunReplay
from ccs_mj.render.rundata import RunData

Box = tuple[int, int, int, int]  # x, y, width, height [px]
LAYOUTS = ("composed", "single")


@dataclass(frozen=True)
class Layout:
    """Panel boxes of a composed frame of ``width × height`` px (proportions of the 1280×720 default)."""

    width: int = 1280
    height: int = 720
    closeup: Box = field(init=False)
    overview: Box = field(init=False)
    legend: Box = field(init=False)
    charts: Box = field(init=False)

    def __post_init__(self) -> None:
        w, h = int(self.width), int(self.height)
        cw = _even(0.6 * w)
        ch = _even(0.6 * h)
        oh = _even(min(ch * 2 // 3, (w - cw) * 9 / 16))
        object.__setattr__(self, "closeup", (0, 0, cw, ch))
        object.__setattr__(self, "overview", (cw, 0, w - cw, oh))
        object.__setattr__(self, "legend", (cw, oh, w - cw, ch - oh))
        object.__setattr__(self, "charts", (0, ch, w, h - ch))


def _even(v: float) -> int:
    return max(2, int(v) // 2 * 2)


def _view(frame: np.ndarray, box: Box) -> np.ndarray:
    x, y, w, h = box
    return frame[y:y + h, x:x + w]


class ComposedReplay:
    """Composed frames of ``run`` (see module docstring); use as a context manager.

    ``overview_camera`` is the camera of the overview panel (``iso``); ``timings`` collects
    seconds per panel (``closeup``, ``overview``, ``charts``, ``hud``) when not None.
    ``overview_every`` = k renders the overview on every k-th call of :meth:`frame` only and
    repeats it in between (the wide shot changes little from frame to frame; k = 2 saves
    about a third of the GL time).
    """

    def __init__(self, run: RunData, size: tuple[int, int] = (1280, 720), *, overview_camera: str = "iso",
                 trajectory: np.ndarray | Tracked | None = None, candidates: np.ndarray | None = None,
                 style: Style | None = None, msaa: int = 0, hud: bool = True,
                 timings: dict[str, float] | None = None, overview_every: int = 1) -> None:
        self.run = run
        self.layout = Layout(*size)
        L = self.layout
        self.hud = hud
        self.timings = timings
        self._title = run_title(run)
        # The charts and legend first (no GL): an error there leaves no GL context behind.
        fpx = max(8, int(round(12 * L.height / 720)))
        self.charts = StripCharts(run, *L.charts[2:], font_px=fpx)
        self.legend = draw_legend(L.legend[2], L.legend[3], run, self.charts.events, font_px=fpx,
                                  title="legend")
        kw = dict(trajectory=trajectory, candidates=candidates, style=style, msaa=msaa)
        self.closeup = RunReplay(run, L.closeup[2:], "follow", **kw)
        try:
            self.overview = RunReplay(run, L.overview[2:], overview_camera, **kw)
        except BaseException:
            self.closeup.close()
            raise
        self.overview_every = max(1, int(overview_every))
        self._calls = 0
        self._overview_img: np.ndarray | None = None

    def __enter__(self) -> ComposedReplay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.closeup.close()
        self.overview.close()

    def _tick(self, key: str, t0: float) -> float:
        t1 = time.perf_counter()
        if self.timings is not None:
            self.timings[key] = self.timings.get(key, 0.0) + t1 - t0
        return t1

    def frame(self, i: int) -> np.ndarray:
        """The composed frame of sample ``i`` (a new H×W×3 uint8 array)."""
        return self._compose(i, lambda: self.closeup.frame(i), lambda: self.overview.frame(i))

    def frames(self, indices: Iterable[int]) -> Iterator[np.ndarray]:
        """The composed frames of the samples ``indices``, pixel for pixel those of :meth:`frame`, each
        panel pipelined (:meth:`RunReplay.frames <ccs_mj.render.replay.RunReplay.frames>`: while a frame
        is handled, the panels' scenes and :meth:`project_mm` are already the next sample's)."""
        idx = [int(i) for i in indices]
        due = [k for k in range(len(idx)) if self._overview_due(k)]
        close = self.closeup.frames(idx)
        over = self.overview.frames([idx[k] for k in due])
        for i in idx:
            yield self._compose(i, lambda: next(close), lambda: next(over))

    def _overview_due(self, ahead: int = 0) -> bool:
        """Whether the overview is rendered at the call ``ahead`` calls from now."""
        return (self._overview_img is None and ahead == 0) or (self._calls + ahead) % self.overview_every == 0

    def _compose(self, i: int, closeup: Callable[[], np.ndarray], overview: Callable[[], np.ndarray]) -> np.ndarray:
        L = self.layout
        out = np.empty((L.height, L.width, 3), dtype=np.uint8)
        t0 = time.perf_counter()
        _view(out, L.closeup)[...] = closeup()
        t0 = self._tick("closeup", t0)
        if self._overview_due():
            self._overview_img = overview()
        self._calls += 1
        _view(out, L.overview)[...] = self._overview_img
        t0 = self._tick("overview", t0)
        self.charts.blit(_view(out, L.charts), i)
        _view(out, L.legend)[...] = self.legend
        t0 = self._tick("charts", t0)
        if self.hud:
            draw_hud(_view(out, L.closeup), hud_lines(self.run, i, self._title))
            self._tick("hud", t0)
        return out

    def project_mm(self, points_mm: np.ndarray, panel: str = "closeup") -> np.ndarray:
        """Pixel ``(column, row)`` in the composed frame of world points [mm] (last rendered frame)."""
        rp = self.closeup if panel == "closeup" else self.overview
        box = self.layout.closeup if panel == "closeup" else self.layout.overview
        return rp.project_mm(points_mm) + np.array([box[0], box[1]], dtype=float)
