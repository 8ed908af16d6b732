"""Planned trajectories as point lists: circular arcs of ``plan.json``/``trajectories.json``.

Segment format (mm, unit tangents, curvature 1/mm): ``{"start", "start_tangent", "end",
"end_tangent", "curvature", "plane_angle", "length"}`` and optionally ``"normal"``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ccs_mj.errors import UserError


def arc_points(start: Sequence[float], tangent: Sequence[float], end: Sequence[float], curvature: float,
               length: float, step_mm: float = 1.0, normal: Sequence[float] | None = None) -> np.ndarray:
    """Points [mm] along one planned circular arc (K × 3, first = ``start``).

    p(s) = p + (sin ρs / ρ) t + ((1 − cos ρs) / ρ) n, with n = (d − (t·d) t)/|d − (t·d) t| and
    d = end − start (or the segment's own unit ``normal`` when given); a straight line when
    ρ ≈ 0 or ``end`` lies on the tangent line.  ``length`` NaN/≤0 → |end − start|.
    """
    p, t, e = (np.asarray(v, float).reshape(3) for v in (start, tangent, end))
    t = t / np.linalg.norm(t)
    rho, length = float(curvature), float(length)
    if not (math.isfinite(length) and length > 0):
        length = float(np.linalg.norm(e - p))
    s = np.linspace(0.0, length, max(8, int(math.ceil(length / step_mm)) + 1))
    d = e - p
    perp = d - np.dot(t, d) * t if normal is None else np.asarray(normal, float).reshape(3)
    perp = perp - np.dot(t, perp) * t
    nrm = float(np.linalg.norm(perp))
    if abs(rho) < 1e-9 or nrm < 1e-9:
        return p + s[:, None] * t
    n = perp / nrm
    return p + (np.sin(rho * s) / rho)[:, None] * t + ((1.0 - np.cos(rho * s)) / rho)[:, None] * n


def trajectory_points(traj: dict[str, Any], step_mm: float = 1.0) -> np.ndarray:
    """Densified points [mm] of one ``plan.json`` trajectory (its segments joined)."""
    pts = []
    for k, seg in enumerate(traj.get("segments", [])):
        try:
            a = arc_points(seg["start"], seg["start_tangent"], seg["end"], seg.get("curvature", 0.0),
                           seg.get("length", float("nan")), step_mm, seg.get("normal"))
        except (KeyError, TypeError, ValueError) as exc:
            raise UserError(f"plan.json: segment {k} is malformed ({exc}); expected keys start, start_tangent, "
                            "end, end_tangent, curvature, plane_angle, length") from exc
        pts.append(a if not pts else a[1:])
    return np.vstack(pts) if pts else np.zeros((0, 3))


def padded(polylines: list[np.ndarray]) -> np.ndarray:
    """Stack polylines into K × P × 3 [mm], NaN-padded."""
    if not polylines:
        return np.zeros((0, 1, 3))
    p = max(len(x) for x in polylines)
    out = np.full((len(polylines), p, 3), np.nan)
    for k, x in enumerate(polylines):
        out[k, : len(x)] = x
    return out
