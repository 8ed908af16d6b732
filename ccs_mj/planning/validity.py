"""ConstrainsFree: per-state and per-motion (edge) validity (OMPL StateValidityChecker/MotionValidator).

Units: mm, 1/mm, rad; world frame W. A motion is one arc (p, t, n, ρ, L) (see geometry).

Constraints on an arc (all exact except obstacle clearance, which is sampled):

* curvature  ρ_min ≤ ρ ≤ ρ_max·cos(β_arc), where β_arc = max |β| reached along this arc.
  Derating (EQUATIONS §7): the model's true curvature is k·√(d_in² + d_off²cos²β) ≥ kδ·cosβ,
  so a bend in any direction at |β| ≤ β_arc is reachable with δ ≤ δ_max iff ρ ≤ k δ_max cos β_arc.
  Using the arc's own worst β (instead of the global max_angle) keeps the full range for
  near-horizontal arcs and is still safe for every bending direction.
* forward motion  t·d > 0 (φ < π) and tangent x-component > 0 along the whole arc;
* angles  |β| ≤ max_angle and |γ| ≤ max_angle along the arc (|t_z| ≤ sin, |t_y| ≤ tan·t_x);
* workspace  every point inside the workspace box;
  these three are linear in t(s) or p(s) = sinusoids in ρs, checked exactly by
  :func:`~ccs_mj.planning.geometry.sinusoid_max`;
* clearance  |p(s_i) − c_k| ≥ r_k + needle radius + margin + ε at samples spaced ≤
  ``sample_spacing_mm``; ε = h²/(4 r_req) (h = spacing) bounds what the true arc can dip
  between two samples, so the continuous arc is clear, not just the samples.
  Vectorised over samples × obstacles; obstacles whose centre is farther than
  |d|/2 + max(r_req, proximity) from the chord midpoint are skipped (a minor arc lies inside
  the ball on its chord).
"""

from __future__ import annotations

import math

import numpy as np

from ccs_mj.planning.geometry import sinusoid_max
from ccs_mj.planning.params import PlannerParams
from ccs_mj.planning.problem import Problem


class Validator:
    """ConstrainsFree for one problem; precomputes obstacle arrays.

    :meth:`motion` returns ``None`` when the arc is infeasible, else the minimum distance
    [mm] from any arc sample to any obstacle centre (``inf`` without obstacles), which the
    cost's f_C term needs — so the hot path samples every arc once.
    """

    def __init__(self, problem: Problem, params: PlannerParams) -> None:
        self.problem = problem
        self.params = params
        self.rho_min = problem.rho_min
        self.rho_max = problem.rho_max
        self.centers = np.ascontiguousarray(problem.obstacle_centers, float).reshape(-1, 3)
        self.required = problem.obstacle_radii + problem.needle_radius + params.clearance_margin_mm
        h = params.sample_spacing_mm
        rmin = float(self.required.min()) if self.required.size else 1.0
        self.required_sq = (self.required + h * h / (4.0 * max(rmin, 1e-3))) ** 2
        self.reach = np.maximum(np.sqrt(self.required_sq), params.proximity_mm)
        self.spacing = h
        self.sin_max = math.sin(math.radians(params.max_angle_deg))
        self.tan_max = math.tan(math.radians(params.max_angle_deg))
        self.wmin = problem.workspace_min
        self.wmax = problem.workspace_max
        # rows u so that the angle/forward constraints read u·t ≤ bound
        tm = self.tan_max
        self._U = np.array([[0, 0, 1.0], [0, 0, -1.0], [-tm, 1.0, 0], [-tm, -1.0, 0], [-1.0, 0, 0]])
        self._Ubound = np.array([self.sin_max, self.sin_max, 0.0, 0.0, -1e-9])

    # --- states -------------------------------------------------------------------
    def state(self, p: np.ndarray, t: np.ndarray | None = None) -> bool:
        """Point (and tangent) valid: inside workspace, clear of obstacles, angles in bounds."""
        p = np.asarray(p, float)
        if np.any(p < self.wmin) or np.any(p > self.wmax):
            return False
        if self.centers.size:
            d2 = np.sum((self.centers - p) ** 2, axis=1)
            if np.any(d2 < self.required_sq):
                return False
        if t is not None:
            t = np.asarray(t, float)
            if np.any(self._U @ t > self._Ubound + 1e-12):
                return False
        return True

    # --- motions ------------------------------------------------------------------
    def motion(self, p: np.ndarray, t: np.ndarray, n: np.ndarray, rho: float, phi: float,
               length: float, td: float = 1.0) -> float | None:
        """ConstrainsFree for one arc; ``None`` if infeasible, else min distance to an obstacle centre."""
        if not (td > 0.0 and phi < math.pi and rho >= self.rho_min * (1.0 - 1e-12)):
            return None
        if rho > self.rho_max:
            return None
        # angles, forward, |β| for derating and workspace in one exact sinusoid evaluation:
        # u·t(a) = (u·t) cos a + (u·n) sin a;  p(a) = p + n/ρ + (−n cos a + t sin a)/ρ
        A = np.concatenate((self._U @ t, -n, n))
        B = np.concatenate((self._U @ n, t, -t))
        mx = sinusoid_max(A, B, phi)
        if np.any(mx[:5] > self._Ubound + 1e-12):
            return None
        sz = max(float(mx[0]), float(mx[1]))  # max |t_z| = sin(max |β|) along the arc
        if rho > self.rho_max * math.sqrt(max(0.0, 1.0 - sz * sz)):
            return None
        c = p + n / rho
        if np.any(c + mx[5:8] / rho > self.wmax) or np.any(c - mx[8:11] / rho < self.wmin):
            return None
        return self._clearance(p, t, n, rho, length)

    def _clearance(self, p: np.ndarray, t: np.ndarray, n: np.ndarray, rho: float, length: float) -> float | None:
        if not self.centers.size:
            return math.inf
        a_end = rho * length
        end = p + (math.sin(a_end) / rho) * t + ((1.0 - math.cos(a_end)) / rho) * n
        mid = 0.5 * (p + end)
        half = 0.5 * math.sqrt(float((end - p) @ (end - p)))
        dc = np.sqrt(np.sum((self.centers - mid) ** 2, axis=1))
        near = dc < half + self.reach
        if not near.any():
            return math.inf
        m = max(2, int(math.ceil(length / self.spacing)) + 1)
        a = np.linspace(0.0, a_end, m)
        pts = p + (np.sin(a) / rho)[:, None] * t + ((1.0 - np.cos(a)) / rho)[:, None] * n
        cen = self.centers[near]
        diff = pts[:, None, :] - cen[None, :, :]
        d2 = np.einsum("mki,mki->mk", diff, diff)
        if np.any(d2 < self.required_sq[near]):
            return None
        return float(math.sqrt(d2.min()))

    def min_center_distance(self, p: np.ndarray, t: np.ndarray, n: np.ndarray, rho: float,
                            length: float) -> float:
        """Min distance [mm] from the sampled arc to any obstacle centre (no feasibility test)."""
        if not self.centers.size:
            return math.inf
        m = max(2, int(math.ceil(length / self.spacing)) + 1)
        a = np.linspace(0.0, rho * length, m)
        pts = p + (np.sin(a) / rho)[:, None] * t + ((1.0 - np.cos(a)) / rho)[:, None] * n
        diff = pts[:, None, :] - self.centers[None, :, :]
        return float(np.sqrt(np.einsum("mki,mki->mk", diff, diff).min()))
