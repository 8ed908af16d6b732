"""Independent trajectory checker.

Written separately from the planner's own checks (it does not import the planner's geometry,
validator, motion model or cost): it densely resamples every segment from its public fields
alone (start, start_tangent, normal, curvature, length) and tests, with its own formulas,

* self-consistency: unit tangent/normal, n ⊥ t, stored end/end_tangent = resampled end;
* tangent (and position) continuity at every junction (< 1e-9) and at the start state;
* curvature bounds ρ_min ≤ ρ ≤ ρ_max·cos(max |β| on the segment) (the derating policy);
* forward motion (tangent x > 0, x strictly increasing);
* |β|, |γ| ≤ max_angle; points inside the workspace;
* obstacle clearance ≥ r + needle radius + margin at samples every ``spacing`` mm;
  with a motion model (``problem.motion``) the clearance is time-aware and brute force: a
  sample at cumulative path arc length S is reached at τ = t_now + S/speed (exact arc-length
  timing, no depth bound); the obstacle states are evaluated at times every ≤ 0.25 s over
  [max(t_now, τ − slack), τ + slack] (plus the window ends and the zero crossing): before the
  obstacle's next zero crossing at P0 + A sin(2πτ/T)·direction, after it as a sphere of
  radius r + |A sin(2πτ/T)| about P0, beyond the horizon where it is now;
* the last point within the goal tolerance.

The one thing it shares with the planner is the arc formula p(s), t(s)
(:func:`~ccs_mj.controllers.reference.arc_position`, :func:`~ccs_mj.controllers.reference.arc_tangent`,
tested against the explicit circle in ``tests/test_reference.py``): one formula for the arc, not
a second copy; clearance, angles, curvature bounds, workspace, timing and the goal are re-derived here.

Units: mm, 1/mm, rad; world frame W.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ccs_mj.controllers.reference import arc_position, arc_tangent
from ccs_mj.planning.params import PlannerParams
from ccs_mj.planning.problem import Problem
from ccs_mj.planning.result import Trajectory

JUNCTION_TOL = 1e-9
CONSISTENCY_TOL = 1e-7


@dataclass(frozen=True)
class CheckReport:
    """``ok`` iff ``violations`` is empty; ``min_clearance`` [mm] = smallest surface gap minus required."""

    ok: bool
    violations: tuple[str, ...]
    min_clearance: float


def _resample(start: np.ndarray, t: np.ndarray, n: np.ndarray, rho: float, length: float,
              spacing: float) -> tuple[np.ndarray, np.ndarray]:
    s = np.linspace(0.0, length, max(3, int(math.ceil(length / spacing)) + 1))[:, None]
    return arc_position(start, t, n, rho, s, np), arc_tangent(t, n, rho, s, np)


def _moving_gap(pts: np.ndarray, arclen: np.ndarray, problem: Problem, required: np.ndarray) -> float:
    """Smallest gap [mm] of samples ``pts`` (n,3) at path arc lengths ``arclen`` (n,) to the
    moving obstacles of ``problem.motion``, worst case over each sample's timing window."""
    mo = problem.motion
    assert mo is not None
    t_now = mo.t_now
    half = mo.period / 2.0
    t_c = (np.floor(t_now / half) + 1.0) * half  # next zero crossing per obstacle (K,)
    w = 2.0 * math.pi / mo.period
    tau = t_now + arclen / mo.speed
    lo = np.maximum(tau - mo.slack_s, t_now)
    hi = tau + mo.slack_s
    nt = max(2, int(math.ceil(2.0 * mo.slack_s / 0.25)) + 1)
    frac = np.linspace(0.0, 1.0, nt)
    times = lo[:, None] + (hi - lo)[:, None] * frac[None, :]  # (n, nt)
    # (n, nt, K): add each obstacle's zero crossing as a time when inside the window
    times = np.broadcast_to(times[:, :, None], (*times.shape, len(t_c)))
    tcw = np.clip(np.broadcast_to(t_c, (len(pts), 1, len(t_c))), lo[:, None, None], hi[:, None, None])
    times = np.concatenate((times, tcw), axis=1)
    s = mo.amplitude * np.sin(w * times)  # signed offset along the direction (n, nt+1, K)
    before = times <= t_c
    centre = mo.p0 + np.where(before[..., None], s[..., None] * mo.direction, 0.0)
    extra = np.where(before, 0.0, np.abs(s))
    dist = np.linalg.norm(pts[:, None, None, :] - centre, axis=3)
    gap = dist - required - extra
    h_end = t_now + mo.horizon_s
    if math.isfinite(h_end):
        cur = mo.p0 + (mo.amplitude * np.sin(w * t_now))[:, None] * mo.direction
        dcur = np.linalg.norm(pts[:, None, :] - cur[None], axis=2) - required
        gap = np.where(times > h_end, dcur[:, None, :], gap)
    return float(gap.min())


def check_trajectory(traj: Trajectory, problem: Problem, params: PlannerParams,
                     spacing: float = 0.1) -> CheckReport:
    """Check ``traj`` against ``problem`` and the limits in ``params``; never raises on bad input."""
    v: list[str] = []
    segs = traj.segments
    if not traj.valid or not segs:
        return CheckReport(False, ("trajectory is not valid / has no segments",), -math.inf)
    max_ang = math.radians(params.max_angle_deg)
    required = problem.obstacle_radii + problem.needle_radius + params.clearance_margin_mm
    min_gap = math.inf
    s_cum = 0.0  # path arc length at the start of the current segment
    if np.linalg.norm(segs[0].start - problem.start.position) > JUNCTION_TOL:
        v.append("first segment does not start at the start position")
    if np.linalg.norm(segs[0].start_tangent - problem.start.tangent) > JUNCTION_TOL:
        v.append("first segment is not tangent to the start tangent")
    for i, sg in enumerate(segs):
        t, n, rho, L = sg.start_tangent, sg.normal, float(sg.curvature), float(sg.length)
        tag = f"segment {i}"
        if abs(np.linalg.norm(t) - 1) > CONSISTENCY_TOL or abs(np.linalg.norm(n) - 1) > CONSISTENCY_TOL:
            v.append(f"{tag}: tangent/normal not unit")
        if abs(float(t @ n)) > CONSISTENCY_TOL:
            v.append(f"{tag}: normal not perpendicular to tangent")
        if not (rho > 0 and L > 0 and math.isfinite(rho) and math.isfinite(L)):
            v.append(f"{tag}: bad curvature {rho} or length {L}")
            continue
        pts, tans = _resample(sg.start, t, n, rho, L, spacing)
        if np.linalg.norm(pts[-1] - sg.end) > CONSISTENCY_TOL * max(1.0, L):
            v.append(f"{tag}: stored end differs from the arc's end by {np.linalg.norm(pts[-1] - sg.end):.2e} mm")
        if np.linalg.norm(tans[-1] - sg.end_tangent) > CONSISTENCY_TOL:
            v.append(f"{tag}: stored end tangent differs from the arc's end tangent")
        if i > 0:
            prev = segs[i - 1]
            if np.linalg.norm(prev.end - sg.start) > JUNCTION_TOL:
                v.append(f"junction {i}: position gap {np.linalg.norm(prev.end - sg.start):.2e} mm")
            if np.linalg.norm(prev.end_tangent - sg.start_tangent) > JUNCTION_TOL:
                v.append(f"junction {i}: tangent jump {np.linalg.norm(prev.end_tangent - sg.start_tangent):.2e}")
        beta = -np.arcsin(np.clip(tans[:, 2], -1, 1))
        gamma = np.arctan2(tans[:, 1], tans[:, 0])
        bmax = float(np.abs(beta).max())
        if rho < problem.rho_min * (1 - 1e-9):
            v.append(f"{tag}: curvature {rho:.5g} < rho_min {problem.rho_min:.5g}")
        if rho > problem.rho_max * math.cos(bmax) * (1 + 1e-9):
            v.append(f"{tag}: curvature {rho:.5g} > derated rho_max {problem.rho_max * math.cos(bmax):.5g}")
        if np.any(tans[:, 0] <= 0) or np.any(np.diff(pts[:, 0]) <= 0):
            v.append(f"{tag}: not moving forward (x must increase)")
        if bmax > max_ang + 1e-9 or float(np.abs(gamma).max()) > max_ang + 1e-9:
            v.append(f"{tag}: |beta| or |gamma| exceeds {params.max_angle_deg} deg")
        if np.any(pts < problem.workspace_min - 1e-9) or np.any(pts > problem.workspace_max + 1e-9):
            v.append(f"{tag}: leaves the workspace")
        if problem.obstacle_centers.size:
            if problem.motion is None:
                dist = np.linalg.norm(pts[:, None, :] - problem.obstacle_centers[None, :, :], axis=2)
                gap = float((dist - required[None, :]).min())
            else:
                gap = _moving_gap(pts, s_cum + np.linspace(0.0, L, len(pts)), problem, required)
            min_gap = min(min_gap, gap)
            if gap < -1e-9:
                v.append(f"{tag}: obstacle clearance violated by {-gap:.3g} mm")
        s_cum += L
    err = float(np.linalg.norm(segs[-1].end - problem.goal))
    if err > problem.goal_tolerance + 1e-9:
        v.append(f"end is {err:.3f} mm from the goal (tolerance {problem.goal_tolerance} mm)")
    return CheckReport(not v, tuple(v), min_gap)
