"""The numbers a figure draws, written beside it as JSON (``fig9.png`` → ``fig9.json``).

Each figure takes its captions, titles and labels from these dictionaries, so the picture and
its sidecar state the same numbers, and a test can compare them with the code's own results
(``summary.json``, the log).  Units: mm, s; points are world = needle frame [mm].
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ccs_mj.core.runlog import atomic_write_json
from ccs_mj.render.hud import case_label
from ccs_mj.render.paths import trajectory_points
from ccs_mj.render.rundata import RunData


def sidecar_path(image: Path | str) -> Path:
    """The sidecar of an image: same folder and name, suffix ``.json``."""
    return Path(image).with_suffix(".json")


def write_sidecar(image: Path | str, doc: dict[str, Any]) -> Path:
    """Write ``doc`` (plus the image's file name) beside ``image``; returns the JSON's path."""
    path = sidecar_path(image)
    atomic_write_json(path, {"image": Path(image).name, **doc})
    return path


def _pt(p: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(p, float)[:3]]


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def final_target_error_mm(run: RunData) -> float:
    """Distance of the final tip from the final target [mm]: ``summary.json``'s ``target_error_mm`` (the
    co-simulation's own number) when the run has it, else from the log's last sample."""
    v = run.summary.get("target_error_mm")
    if isinstance(v, int | float) and math.isfinite(v):
        return float(v)
    return float(np.linalg.norm(run.tip[-1, :3] - run.target[-1, :3]))


def run_numbers(run: RunData, label: str) -> dict[str, Any]:
    """What Fig. 9 and the errors plot draw of one run: its points, final target error, tracking error."""
    err = run.tracking_error()
    finite = err[np.isfinite(err)] if err is not None else np.zeros(0)
    case = run.summary.get("case")
    return {
        "label": label, "case": case, "case_label": case_label(case) if case else None,
        "insertion_point_mm": _pt(run.tip[0]), "tip_end_mm": _pt(run.tip[-1]),
        "initial_target_mm": _pt(run.target[0]), "final_target_mm": _pt(run.target[-1]),
        "final_target_error_mm": final_target_error_mm(run),
        "tracking_error_mm": None if finite.size == 0 else {
            "mean": float(finite.mean()), "max": float(finite.max()), "final": _finite(float(err[-1]))},
        "depth_mm": [float(run.joints[0, 0]), float(run.joints[-1, 0])],
        "replans": int(run.replan_t.size),
        "disturbance_depths_mm": sorted({round(float(d["depth_mm"]), 3) for d in
                                         run.summary.get("disturbances_applied") or []
                                         if isinstance(d, dict) and d.get("depth_mm") is not None}),
    }


def fig9_caption(numbers: dict[str, Any]) -> str:
    """The caption of a Fig. 9 panel, from :func:`run_numbers`."""
    text = f"{numbers['label']}   final target error {numbers['final_target_error_mm']:.2f} mm"
    if numbers["tracking_error_mm"] is not None:
        text += f"   mean tracking error {numbers['tracking_error_mm']['mean']:.2f} mm"
    return text


def plan_numbers(plan: dict[str, Any], scene: RunData) -> dict[str, Any]:
    """What Fig. 8 draws: feasible / all trajectories, the chosen one's ends, insertion point, target."""
    trajs = plan["trajectories"]
    valid = [tr for tr in trajs if tr.get("valid", True)]
    best_i = plan.get("best")
    best = trajectory_points(trajs[best_i]) if isinstance(best_i, int) and 0 <= best_i < len(trajs) else None
    return {
        "scenario": scene.summary.get("scenario"), "target_index": scene.summary.get("target_index"),
        "trajectories": len(trajs), "feasible": len(valid), "best": best_i if best is not None else None,
        "chosen_start_mm": None if best is None else _pt(best[0]),
        "chosen_end_mm": None if best is None else _pt(best[-1]),
        "chosen_cost": None if best is None or trajs[best_i].get("cost") is None else
        _finite(float(trajs[best_i]["cost"])),
        "insertion_point_mm": _pt(scene.tip[0]), "target_mm": _pt(scene.target[0]),
    }
