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
  :meth:`Validator.state` (goal, BestNode junctions) and :meth:`Validator.valid_start` always use
  the centres now.
* whole-needle clearance (``problem.motion.clearance == "whole-needle"``): the shaft stays where
  the tip has been, so each sample's window lasts from the tip's earliest arrival until the end of
  the insertion, ``motion.insertion_end(x_goal + tol − x0)`` (tol = the planner's goal tolerance):
  :meth:`~ccs_mj.planning.motion.ObstacleMotion.windows` with ``until``. The same exact worst case,
  over a longer window (in practice the sphere r + A about P0 for every point of a long insertion).

**Start inside the clearance margin (escape rule).** A replan right after a disturbance may start
inside the margin of some obstacles. The start is invalid (INVALID_START) only if it is outside the
workspace, its angles are out of bounds, or it is **in collision**: |p_start − c_k| ≤ r_k + needle
radius for an obstacle k (centres now). Otherwise, for each obstacle whose padded requirement the
start violates, d0_k = |p_start − c_k| < r_k + r_needle + margin + ε (ε = h²/(4 r_min),
:meth:`~ccs_mj.planning.params.PlannerParams.sample_padding`), the samples of the plan's **first
arc** within path length ``escape_mm`` of the start need only the centre distance

    max(r_k + r_needle + ε, d0_k)     (instead of r_k + r_needle + margin + ε),

i.e. **not closer to obstacle k than the start is now** (static: the distance; with a motion model:
the worst case over the sample's window, so an obstacle approaching the start blocks the escape);
every other obstacle, every later sample and every later arc needs the full margin. With the same
padding argument as above the continuous arc then keeps the centre distance
max(r_k + r_needle, d0_k − ε), and the first motion has to move away: from a tangent pointing into
obstacle k, (p_start − c_k)·t < 0, the distance first decreases, so beyond the ε tolerance only a
tangent that does not point into it escapes. (Along an arc of curvature ρ whose tangent does not
point into a centre at d0 < 1/ρ, d² ≥ d0² + (1 − ρ d0)·c² with c the chord from the start, so a start
1 mm inside the margin of the paper's obstacles is out of it within 3-5 mm of path.) To keep the
continuous rule exact, the validator uses the relaxed
value only for samples at arc length s < ``escape_mm`` − h: an interval between two samples
reaching beyond ``escape_mm`` is checked with the full margin at both ends. The independent checker
applies the same rule densely: on the first segment, within path length ``escape_mm``, centre
distance ≥ max(r_k + r_needle, d0_k − ε) (capped at the full requirement), elsewhere the full one.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ccs_mj.controllers.reference import arc_position
from ccs_mj.planning.geometry import sinusoid_max
from ccs_mj.planning.params import PlannerParams
from ccs_mj.planning.problem import Problem


@functools.lru_cache(maxsize=8)
def _constraint_rows(max_angle_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(U (5,3), bounds (5,), M (2,11,6)) for the bound ``max_angle_deg`` [deg] (built once per value,
    read-only): rows u so that the angle/forward constraints read u·t ≤ bound, and M so that
    (A, B) = M @ (t, n) are the sinusoid coefficients of those rows and of ±p's coordinates."""
    rad = math.radians(max_angle_deg)
    sm, tm = math.sin(rad), math.tan(rad)
    U = np.array([[0, 0, 1.0], [0, 0, -1.0], [-tm, 1.0, 0], [-tm, -1.0, 0], [-1.0, 0, 0]])
    bound = np.array([sm, sm, 0.0, 0.0, -1e-9])
    z, e = np.zeros((3, 3)), np.eye(3)
    M = np.array([np.block([[U, np.zeros((5, 3))], [z, -e], [z, e]]),
                  np.block([[np.zeros((5, 3)), U], [e, z], [-e, z]])])
    for a in (U, bound, M):
        a.flags.writeable = False
    return U, bound, M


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
        pad = params.sample_padding(self.required)
        self.required_sq = (self.required + pad) ** 2
        self.reach = np.maximum(np.sqrt(self.required_sq), params.proximity_mm)
        self.spacing = h
        self.sin_max = math.sin(math.radians(params.max_angle_deg))
        self.tan_max = math.tan(math.radians(params.max_angle_deg))
        self.wmin = problem.workspace_min
        self.wmax = problem.workspace_max
        self._U, self._Ubound, self._M = _constraint_rows(params.max_angle_deg)
        self._Ubound_tol = (self._Ubound + 1e-12).tolist()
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
            # P0 rows then the centres now: the samples' squared distances to both in one pass
            self._p0cc = [np.concatenate((a, b)) for a, b in zip(self._p0c, self._cc, strict=True)]
            self._reach_m_sq_c = self.reach_m_sq[:, None]
        # whole-needle clearance: every sample's window lasts until the end of the insertion
        self.hold_until: float | None = None
        if self.mot is not None and self.mot.whole_needle:
            tol = min(problem.goal_tolerance, params.goal_tolerance_mm)
            self.hold_until = self.mot.insertion_end(float(problem.goal[0]) + tol - float(problem.start.position[0]))
        # collision (no margin) of a start state, and the escape rule for a start inside the margin
        collision = problem.obstacle_radii + problem.needle_radius
        self.collision_sq = collision ** 2
        self.start = np.asarray(problem.start.position, float)
        self.escape: np.ndarray | None = None  # relaxed padded centre distances (K,) for the first arc, or None
        self.escape_s = params.escape_mm - h  # ... for its samples at arc length s < escape_s
        if self.centers.size:
            d0 = np.sqrt(self._d2(self.start[:, None], self._cc)[:, 0])  # as the first arc's sample s = 0
            pad_req = np.sqrt(self.required_sq)
            relaxed = np.minimum(pad_req, np.maximum(collision + pad, d0 - 1e-9))
            if np.any(relaxed < pad_req):
                self.escape = relaxed
                self._escape_sq_c = (relaxed ** 2)[:, None]

    # --- states -------------------------------------------------------------------
    def state(self, p: np.ndarray, t: np.ndarray | None = None) -> bool:
        """Point (and tangent) valid: inside workspace, clear of obstacles (with the margin), angles in bounds."""
        return self._state(p, t, self.required_sq, strict=False)

    def valid_start(self, p: np.ndarray, t: np.ndarray) -> bool:
        """Start state valid: inside workspace, angles in bounds and **not in collision** (centre
        distance > r + needle radius for every obstacle now); a start inside the margin is valid and
        plans by the escape rule (module docstring)."""
        return self._state(p, t, self.collision_sq, strict=True)

    def _state(self, p: np.ndarray, t: np.ndarray | None, required_sq: np.ndarray, strict: bool) -> bool:
        p = np.asarray(p, float)
        if np.any(p < self.wmin) or np.any(p > self.wmax):
            return False
        if self.centers.size:
            d2 = np.sum((self.centers - p) ** 2, axis=1)
            blocked = d2 <= required_sq if strict else d2 < required_sq
            if np.any(blocked):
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
        cx, cy, cz = columns if isinstance(sel, slice) and sel == slice(None) else (c[sel] for c in columns)
        dx = P[0] - cx
        dy = P[1] - cy
        dz = P[2] - cz
        return dx * dx + dz * dz + dy * dy

    def _clearance(self, p: np.ndarray, t: np.ndarray, n: np.ndarray, rho: float, length: float) -> float | None:
        if not self.centers.size:
            return math.inf
        if self.mot is not None:
            return self._clearance_moving(p, t, n, rho, length)
        near = self._near(p, t, n, rho, length, self.centers, self.reach)
        if not near.any():
            return math.inf
        s, P = self._samples(p, t, n, rho, length)
        d2 = self._d2(P, self._cc, near)
        req_sq = self._required_sq_c[near]
        if self.escape is not None and self._from_start(p):
            req_sq = np.where(s < self.escape_s, self._escape_sq_c[near], req_sq)
        if np.any(d2 < req_sq):
            return None
        return float(math.sqrt(d2.min()))

    def _from_start(self, p: np.ndarray) -> bool:
        """Whether an arc starting at ``p`` is the plan's first arc (p is the start position)."""
        return bool(p[0] == self.start[0] and p[1] == self.start[1] and p[2] == self.start[2])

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
        k = len(self.p0)
        d2 = self._d2(P, self._p0cc)  # (2K, m): to every P0, then to every centre now
        r2 = d2[:k]
        close = r2 < self._reach_m_sq_c
        if close.any():  # some sample within reach of a state the obstacle may take
            cols = close.any(axis=1)
            rows = close.any(axis=0)
            idx = np.flatnonzero(cols)
            s_r, P_r, r2_r = s[rows], P[:, rows], r2[cols][:, rows]
            lo, hi = self.mot.windows(float(p[0]) - self.x0, s_r, self.hold_until)
            if self.escape is not None and self._from_start(p):
                early = s_r < self.escape_s  # escape rule: relaxed requirement, the rest as usual
                for part, req in ((early, self.escape), (~early, self.pad_req)):
                    if part.any() and self.mot._blocked(P_r[:, part], r2_r[:, part], lo[part], hi[part], req[idx],
                                                        idx):
                        return None
            elif self.mot._blocked(P_r, r2_r, lo, hi, self.pad_req[idx], idx):
                return None
        near = self._near(p, t, n, rho, length, self.centers, self.reach)
        if not near.any():
            return math.inf
        return float(math.sqrt(d2[k:][near].min()))

    def min_center_distance(self, p: np.ndarray, t: np.ndarray, n: np.ndarray, rho: float,
                            length: float) -> float:
        """Min distance [mm] from the sampled arc to any obstacle centre (no feasibility test)."""
        if not self.centers.size:
            return math.inf
        return float(np.sqrt(self._d2(self._samples(p, t, n, rho, length)[1], self._cc).min()))
