"""The paper's figures: Fig. 8 (planned trajectories), Fig. 9 (Case I vs II), tracking-error plots.

* :func:`figure_fig8` — the preoperative planner's feasible trajectories (thin lines) and
  the chosen one (a tube) rendered in the scene, from a ``plan.json``.
* :func:`figure_fig9` — two runs side by side, (a) Case I and (b) Case II: insertion point
  (red), initial target (green), final target (blue), the needle path and the tracked path.
* :func:`figure_errors` — matplotlib plot of tracking error [mm] against insertion depth
  [mm] for both cases (matplotlib is the optional ``plots`` extra).

Every output is written atomically; PNG unless the ``out`` suffix says otherwise
(``errors`` also writes ``.pdf``/``.svg``).  Units: mm, world = needle frame.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from ccs_mj.core.errors import UserError
from ccs_mj.core.runlog import atomic_write_bytes
from ccs_mj.render.cameras import check_camera
from ccs_mj.render.decorations import Style
from ccs_mj.render.hud import _font, case_label
from ccs_mj.render.mpl import pyplot
from ccs_mj.render.paths import arc_points, load_plan, padded, trajectory_points  # noqa: F401  (re-exported)
from ccs_mj.render.replay import HIDDEN_GROUP, RunReplay
from ccs_mj.render.rundata import RunData, load_run, scene_run
from ccs_mj.render.sidecar import fig9_caption, plan_numbers, run_numbers, write_sidecar

DEFAULT_DIR = Path("renders/figures")
_M = 1.0e-3
INSERTION_RGBA = (0.95, 0.1, 0.1, 1.0)
INITIAL_TARGET_RGBA = (0.1, 0.85, 0.2, 1.0)
FINAL_TARGET_RGBA = (0.15, 0.3, 1.0, 1.0)
BEST_RGBA = (1.0, 0.55, 0.05, 1.0)
FEASIBLE_RGBA = (0.2, 0.45, 0.95, 0.55)


def _save_image(img: np.ndarray | Image.Image, out: Path) -> Path:
    im = Image.fromarray(img) if isinstance(img, np.ndarray) else img
    buf = io.BytesIO()
    im.save(buf, format=(out.suffix.lstrip(".") or "png").upper().replace("JPG", "JPEG"))
    atomic_write_bytes(out, buf.getvalue())
    return out


def _marker_r(replay: RunReplay, px: float = 6.0, min_mm: float = 1.5) -> float:
    return max(min_mm * _M, px * replay._pixel_m())


def figure_fig8(plan_path: Path | str, out: Path | str | None = None, scenario: str | None = None,
                target_index: int | None = None, camera: str = "workspace", width: int = 1280,
                height: int = 960) -> Path:
    """Fig. 8: feasible trajectories (thin blue) and the chosen one (orange tube) in the scene.

    The scene (obstacles, target) comes from ``scenario``/``target_index``, else from the
    plan's own ``scenario`` and ``target`` (or ``target_index``) keys, else ``paper`` / 1.
    """
    check_camera(camera)
    plan = load_plan(plan_path)
    out = Path(out) if out else DEFAULT_DIR / "fig8.png"
    trajs = plan["trajectories"]
    valid = [trajectory_points(tr) for tr in trajs if tr.get("valid", True)]
    best_i = plan.get("best")
    best = trajectory_points(trajs[int(best_i)]) if isinstance(best_i, int) and 0 <= best_i < len(trajs) else None
    tgt = int(target_index or plan.get("target_index") or plan.get("target") or 1)
    run = scene_run(scenario or plan.get("scenario") or "paper", tgt)
    style = Style(candidate_rgba=FEASIBLE_RGBA, candidate_px=1.0, max_candidates=max(1, len(valid)))
    with RunReplay(run, (width, height), camera, candidates=padded(valid), style=style) as rp:
        rp.pose(0)
        rp._grow_target()
        rp.renderer.update(rp.sim.data, rp.camera(0))
        rp.decorate(0)
        if best is not None and len(best) > 1:
            rp.renderer.add_tube(best * _M, max(rp.shaft_radius_m(), 1.6 * rp._pixel_m()), BEST_RGBA, 0.3)
        rp.renderer.add_sphere(run.tip[0] * _M, _marker_r(rp), INSERTION_RGBA, 0.3)
        img = rp.renderer.render()
    numbers = plan_numbers(plan, run)
    title = f"Fig. 8  {numbers['feasible']} feasible trajectories" + (
        ", chosen one in orange" if best is not None else "")
    _save_image(_caption(img, title), out)
    write_sidecar(out, {"figure": "fig8", "caption": title, **numbers})
    return out


def caption_lines(text: str, width_px: int, font: object, margin_px: int) -> list[str]:
    """``text`` broken at its triple-space separators (else at spaces) into lines that fit
    ``width_px`` with ``margin_px`` on each side."""
    def fits(s: str) -> bool:
        return font.getbbox(s)[2] + 2 * margin_px <= width_px  # type: ignore[attr-defined]

    lines: list[str] = []
    for sep in ("   ", " "):
        lines, cur = [], ""
        for part in text.split(sep):
            cand = part if not cur else cur + sep + part
            if fits(cand) or not cur:
                cur = cand
            else:
                lines.append(cur)
                cur = part
        lines.append(cur)
        if all(fits(ln) for ln in lines):
            break
    return lines


def _caption(img: np.ndarray, text: str) -> np.ndarray:
    """``text`` on a dark band at the top of ``img``, wrapped to the image's width."""
    im = Image.fromarray(img)
    size = max(12, img.shape[0] // 32)
    d = ImageDraw.Draw(im, "RGBA")
    font = _font(size)
    lines = caption_lines(text, img.shape[1], font, size // 2)
    line_h = int(size * 1.3)
    w = max(font.getbbox(ln)[2] for ln in lines)
    d.rectangle([0, 0, min(img.shape[1], w + size), size // 4 + line_h * len(lines) + size // 4],
                fill=(0, 0, 0, 150))
    for k, ln in enumerate(lines):
        d.text((size // 2, size // 4 + k * line_h), ln, fill=(255, 255, 255, 255), font=font)
    return np.asarray(im)


def _fig9_panel(run: RunData, label: str, camera: str, width: int, height: int) -> tuple[np.ndarray, dict]:
    with RunReplay(run, (width, height), camera) as rp:
        i = run.n - 1
        tgt_geom = rp._target_geom
        if tgt_geom >= 0:  # the blue/green markers replace the mocap target
            rp.sim.model.geom_group[tgt_geom] = HIDDEN_GROUP
        rp.pose(i)
        rp.renderer.update(rp.sim.data, rp.camera(i))
        rp.decorate(i)
        r = _marker_r(rp)
        rp.renderer.add_sphere(run.tip[0] * _M, r, INSERTION_RGBA, 0.3)
        rp.renderer.add_sphere(run.target[0] * _M, r, INITIAL_TARGET_RGBA, 0.3)
        rp.renderer.add_sphere(run.target[-1] * _M, r, FINAL_TARGET_RGBA, 0.3)
        img = rp.renderer.render()
    numbers = run_numbers(run, label)
    numbers["caption"] = fig9_caption(numbers)
    return _caption(img, numbers["caption"]), numbers


def figure_fig9(run_a: Path | str, run_b: Path | str, out: Path | str | None = None, camera: str = "workspace",
                width: int = 960, height: int = 720) -> Path:
    """Fig. 9: (a) Case I and (b) Case II side by side (insertion red, initial target green, final blue)."""
    check_camera(camera)
    out = Path(out) if out else DEFAULT_DIR / "fig9.png"
    panels, numbers = [], []
    for tag, rd in (("(a)", run_a), ("(b)", run_b)):
        run = load_run(rd).insertion()  # judged at arrival, as the paper does
        case = run.summary.get("case")
        img, num = _fig9_panel(run, f"{tag} {case_label(case)}" if case else f"{tag} {Path(rd).name}", camera,
                               width, height)
        panels.append(img)
        numbers.append({"run_dir": str(rd), **num})
    _save_image(np.concatenate(panels, axis=1), out)
    write_sidecar(out, {"figure": "fig9", "panels": numbers})
    return out


def figure_errors(run_a: Path | str, run_b: Path | str, out: Path | str | None = None) -> Path:
    """Tracking error |tip − desired| [mm] against insertion depth s [mm] for two runs (matplotlib)."""
    plt = pyplot("the 'errors' figure")
    out = Path(out) if out else DEFAULT_DIR / "errors.png"
    fig, ax = plt.subplots(figsize=(7.0, 3.8), dpi=120)
    disturb_depths: set[float] = set()
    numbers = []
    try:
        for rd in (run_a, run_b):
            run = load_run(rd).insertion()
            err = run.tracking_error()
            if err is None:
                raise UserError(f"{rd}: the log has no 'desired' array, so there is no tracking error to plot "
                                "(open-loop run?)")
            case = run.summary.get("case")
            name = case_label(case) if case else Path(rd).name
            numbers.append({"run_dir": str(rd), **run_numbers(run, name)})
            (line,) = ax.plot(run.joints[:, 0], err, lw=1.2, label=name)
            if run.replan_t.size:  # replans as a rug of ticks under the curve
                depth = run.joints[np.atleast_1d(run.index_at(run.replan_t)), 0]
                ax.plot(depth, np.zeros_like(depth), "|", ms=7, color=line.get_color(), alpha=0.5,
                        label=f"replans ({run.replan_t.size})")
            disturb_depths.update(numbers[-1]["disturbance_depths_mm"])
        for k, dpt in enumerate(sorted(disturb_depths)):
            ax.axvline(dpt, color="0.5", lw=0.8, ls="--", label="disturbance" if k == 0 else None)
        ax.set_xlabel("insertion depth s [mm]")
        ax.set_ylabel("tracking error [mm]")
        ax.grid(True, alpha=0.3)
        ax.legend()
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format=out.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    atomic_write_bytes(out, buf.getvalue())
    write_sidecar(out, {"figure": "errors", "x": "insertion depth s [mm]", "y": "tracking error [mm]",
                        "runs": numbers, "disturbance_depths_mm": sorted(disturb_depths)})
    return out
