"""Segment cost c_S = c1·f_L + c2·f_R + c3·f_C (paper eq. 9-12).

* f_L = ρ/ρ_min (relative length, eq. 10) — dimensionless, ≥ 1.
* f_R = |Δψ| [rad] (eq. 11): needle rotation from the previous segment's bending plane to
  this one, Δψ = atan2(t_q·(b1×b2), b1·b2) about the junction tangent (EQUATIONS §6). The
  first segment of a plan pays the rotation from the start state's plane when the start
  carries one (intraoperative replans from a running segment); otherwise f_R = 0 (the
  needle is free to be oriented before insertion).
* f_C (eq. 12) = 2·C_d/d_min if d_min < proximity (10 mm) else 0, where d_min is the minimum
  over the segment's samples (≤ 0.5 mm apart) and over obstacles of the distance from a
  sample to an obstacle **centre**. Aggregation = max over points of 2C_d/d_ij, which is
  independent of segment length and sampling density. C_d = ``params.c_d`` [mm]; the default
  5 mm makes f_C jump to 1 at the 10 mm threshold and grow to ≈ 1.5–1.7 at the closest
  admissible approach of the paper's obstacles, i.e. comparable to the other terms.
  With an obstacle motion model (``Problem.motion``) f_C still uses the centres **now**
  (``Problem.obstacle_centers``): it is the paper's soft preference on observed positions,
  while the time-aware hard clearance (validity, :mod:`~ccs_mj.planning.motion`) is what keeps
  the needle clear of where the obstacles will be; so costs stay comparable between replans.

Trajectory cost = Σ c_S over its segments.
"""

from __future__ import annotations

from ccs_mj.planning.params import PlannerParams


def proximity_term(d_min: float, params: PlannerParams) -> float:
    """f_C for a segment whose samples come within ``d_min`` [mm] of an obstacle centre."""
    if d_min < params.proximity_mm:
        return 2.0 * params.c_d / max(d_min, 1e-9)
    return 0.0


def segment_cost(rho: float, rotation: float, d_min: float, rho_min: float, params: PlannerParams) -> float:
    """c_S for curvature ``rho`` [1/mm], rotation ``rotation`` [rad], centre distance ``d_min`` [mm].

    The one implementation (planner, lower bounds, OMPL peer); ``rho`` and ``rotation`` may be
    arrays (one c_S per element) with a number ``d_min``.
    """
    f_l = rho / rho_min
    f_r = abs(rotation)
    f_c = proximity_term(d_min, params)
    return params.c1 * f_l + params.c2 * f_r + params.c3 * f_c

