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
* time-aware clearance (``problem.motion`` set): the same samples, each with the timing
  window of :meth:`~ccs_mj.planning.motion.ObstacleMotion.windows` (depth of the arc's first
  node + arc length along it), must clear every obstacle state admissible in that window:
  the exact future positions before the obstacle's next zero crossing, the envelope sphere
  r + |A sin ωτ| about P0 after it (:meth:`~ccs_mj.planning.motion.ObstacleMotion.gaps`),
  with the same h²/(4 r_req) padding. Fast path: samples farther than r_req + A from every
  P0 are clear at any time. The returned distance (for f_C) is still to the centres *now*.
  :meth:`Validator.state` (start, goal, BestNode junctions) always uses the centres now.
"""

from __future__ import annotations

import math

import numpy as np

from ccs_mj.controllers.reference import arc_position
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
        self._Ubound_tol = (self._Ubound + 1e-12).tolist()
        z, e = np.zeros((3, 3)), np.eye(3)
        self._M = np.array([np.block([[self._U, np.zeros((5, 3))], [z, -e], [z, e]]),
                            np.block([[np.zeros((5, 3)), self._U], [e, z], [-e, z]])])  # (2,11,6)
        self._wmin_l = np.asarray(self.wmin, float).tolist()
        self._wmax_l = np.asarray(self.wmax, float).tolist()
        # columns (K,1) of the centres now and of required², for the (K, m) layout of the samples
        self._cc = [np.ascontiguousarray(c)[:, None] for c in self.centers.T]
        self._required_sq_c = self.required_sq[:, None]
        self.mot = problem.motion
        if self.mot is not None:
            self.pad_req = np.sqrt(self.required_sq)  # required + padding (K,)
            self.p0 = self.mot.p0
            self.reach_m = self.pad_req + self.mot.amplitude  # any obstacle state lies within A of P0
            self.reach_m_sq = self.reach_m ** 2
            self.x0 = float(problem.start.position[0])
            # columns (K,1) of P0, for the (K, m) layout of _clearance_moving
            self._p0c = [np.ascontiguousarray(c)[:, None] for c in np.asarray(self.p0, float).T]
            self._reach_m_sq_c = self.reach_m_sq[:, None]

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
        # (A, B = self._M @ (t, n) in one product; scalar tests)
        A, B = self._M @ np.concatenate((t, n))
        mx = sinusoid_max(A, B, phi).tolist()
        ub = self._Ubound_tol
        if mx[0] > ub[0] or mx[1] > ub[1] or mx[2] > ub[2] or mx[3] > ub[3] or mx[4] > ub[4]:
            return None
        sz = max(mx[0], mx[1])  # max |t_z| = sin(max |β|) along the arc
        if rho > self.rho_max * math.sqrt(max(0.0, 1.0 - sz * sz)):
            return None
        px, py, pz = p.tolist()
        nx, ny, nz = n.tolist()
        cx, cy, cz = px + nx / rho, py + ny / rho, pz + nz / rho
        hi, lo = self._wmax_l, self._wmin_l
        if (cx + mx[5] / rho > hi[0] or cy + mx[6] / rho > hi[1] or cz + mx[7] / rho > hi[2]
                or cx - mx[8] / rho < lo[0] or cy - mx[9] / rho < lo[1] or cz - mx[10] / rho < lo[2]):
            return None
        return self._clearance(p, t, n, rho, length)

    def _samples(self, p: np.ndarray, t: np.ndarray, n: np.ndarray, rho: float,
                 length: float) -> tuple[np.ndarray, np.ndarray]:
        """Arc lengths s (m,) ≤ ``sample_spacing_mm`` apart, both ends included, and the arc's points (3, m)."""
        m = max(2, int(math.ceil(length / self.spacing)) + 1)
        s = np.arange(m) * (length / (m - 1))
        return s, arc_position(p[:, None], t[:, None], n[:, None], rho, s, np)

    @staticmethod
    def _d2(P: np.ndarray, columns: list[np.ndarray], sel: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Squared distances (K', m) of the points ``P`` (3, m) to the points whose coordinates are the
        (K, 1) ``columns`` (the centres now, or P0), rows ``sel``.

        Layout (K, m), coordinate by coordinate, so that every array op runs along the samples
        (the same floating-point expressions as an (m, K, 3) einsum, whose order is (x² + z²) + y²).
        """
        X, Y, Z = P
        cx, cy, cz = columns
        dx = X - cx[sel]
        dy = Y - cy[sel]
        dz = Z - cz[sel]
        return dx * dx + dz * dz + dy * dy

    def _clearance(self, p: np.ndarray, t: np.ndarray, n: np.ndarray, rho: float, length: float) -> float | None:
        if not self.centers.size:
            return math.inf
        if self.mot is not None:
            return self._clearance_moving(p, t, n, rho, length)
        near = self._near(p, t, n, rho, length, self.centers, self.reach)
        if not near.any():
            return math.inf
        d2 = self._d2(self._samples(p, t, n, rho, length)[1], self._cc, near)
        if np.any(d2 < self._required_sq_c[near]):
            return None
        return float(math.sqrt(d2.min()))

    @staticmethod
    def _near(p: np.ndarray, t: np.ndarray, n: np.ndarray, rho: float, length: float, centers: np.ndarray,
              reach: np.ndarray) -> np.ndarray:
        """Obstacles whose centre lies within |d|/2 + ``reach`` of the chord midpoint (K,) bool:
        a minor arc lies inside the ball on its chord, so the others are farther than ``reach``."""
        end = arc_position(p, t, n, rho, length)
        mid = 0.5 * (p + end)
        half = 0.5 * math.sqrt(float((end - p) @ (end - p)))
        return np.sqrt(np.sum((centers - mid) ** 2, axis=1)) < half + reach

    def _clearance_moving(self, p: np.ndarray, t: np.ndarray, n: np.ndarray, rho: float,
                          length: float) -> float | None:
        """Time-aware clearance against ``self.mot``; distance to the centres now for f_C.

        The samples' squared distances to every P0 (:meth:`_d2`, (K, m)) are computed once; only
        the obstacles with a sample within reach of some state they may take, and only those
        samples, go to the worst-case test. The chord prefilter for the f_C distance runs only
        once the arc is known to be clear.
        """
        s, P = self._samples(p, t, n, rho, length)
        r2 = self._d2(P, self._p0c)
        close = r2 < self._reach_m_sq_c
        if close.any():  # some sample within reach of a state the obstacle may take
            cols = close.any(axis=1)
            rows = close.any(axis=0)
            idx = np.flatnonzero(cols)
            lo, hi = self.mot.windows(float(p[0]) - self.x0, s[rows])
            if self.mot._blocked(P[:, rows], r2[idx][:, rows], lo, hi, self.pad_req[idx], idx):
                return None
        near = self._near(p, t, n, rho, length, self.centers, self.reach)
        if not near.any():
            return math.inf
        return float(math.sqrt(self._d2(P, self._cc, near).min()))

    def min_center_distance(self, p: np.ndarray, t: np.ndarray, n: np.ndarray, rho: float,
                            length: float) -> float:
        """Min distance [mm] from the sampled arc to any obstacle centre (no feasibility test)."""
        if not self.centers.size:
            return math.inf
        return float(np.sqrt(self._d2(self._samples(p, t, n, rho, length)[1], self._cc).min()))
