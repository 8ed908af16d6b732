"""State space: sampling region, RandomSample (Function 1) and the NearestNode metric.

A planner state is a tree node: position p [mm], unit tangent t and the bending-plane normal b
of its incoming segment (W frame). Samples are positions only; their tangent follows from the
arc that reaches them.

* Sampling region: the box spanned by the root and the goal in depth, x ∈ (x_root, x_goal],
  widened laterally (y, z) by ``sample_margin_mm`` around both, clipped to the workspace.
  Deeper than the goal is useless (motion is forward only); far sideways is unreachable with
  ρ ≤ ρ_max and |β|, |γ| ≤ max_angle.
* NearestNode metric (steering-aware): the arc length L of the connecting arc (EQUATIONS §6),
  over nodes that are behind the sample (x_node < x_sample), see it ahead (t·d > 0) and reach
  it with nominal curvature ρ_min ≤ ρ ≤ ρ_max. Nodes failing these are at infinite distance;
  when all are, the iteration is spent (Algorithm 1 line 15).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ccs_mj.planning.geometry import _EPS, chord
from ccs_mj.planning.params import PlannerParams
from ccs_mj.planning.problem import Problem


class Sampler:
    """RandomSample with goal bias P_threshold, driven only by the given ``numpy.random.Generator``."""

    def __init__(self, problem: Problem, params: PlannerParams, rng: np.random.Generator) -> None:
        root = problem.start.position
        goal = problem.goal
        m = params.sample_margin_mm
        lo = np.minimum(root, goal) - m
        hi = np.maximum(root, goal) + m
        lo[0] = min(root[0], goal[0])
        hi[0] = max(root[0], goal[0])
        self.lo = np.maximum(lo, problem.workspace_min)
        self.hi = np.minimum(hi, problem.workspace_max)
        self.goal = goal
        self.bias = params.goal_bias
        self.rng = rng

    def sample(self) -> tuple[np.ndarray, bool]:
        """(q_samp, direct): the goal with probability P_threshold (direct = True), else a random point."""
        u = self.rng.random(4)
        if u[0] < self.bias:
            return self.goal, True
        return self.lo + u[1:] * (self.hi - self.lo), False


def nearest(P: np.ndarray, T: np.ndarray, q: np.ndarray, rho_min: float, rho_max: float) -> int | None:
    """Index of the nearest node (rows of ``P``, ``T``) to ``q`` under the steering-aware metric.

    The metric is the arc length L = |d|²·atan2(s, t·d)/s of :func:`~ccs_mj.planning.geometry.steer`
    (s = |t × d|, ρ = 2s/|d|²), computed per coordinate from |t × d|² = |d|² − (t·d)² (unit t:
    no normal needed); inadmissible nodes count as infinitely far. A one-node tree (about half the
    calls: every tree starts so) needs no metric, only admissibility, on Python floats.
    """
    if len(P) == 1:
        dx, _dd, td, _s, rho = _reach(P[0].tolist(), T[0].tolist(), q.tolist(), math)
        return 0 if _admissible(dx, td, rho, rho_min, rho_max) else None
    dx, dd, td, s, rho = _reach(P.T, T.T, q.tolist(), np)
    ok = _admissible(dx, td, rho, rho_min, rho_max)
    if not ok.any():
        return None
    length = np.where(s > _EPS, dd * np.arctan2(s, td) / np.maximum(s, _EPS), np.sqrt(dd))
    return int(np.argmin(np.where(ok, length, np.inf)))  # the first admissible node of least L


def _reach(p: Any, t: Any, q: Any, trig: Any) -> tuple:
    """(d_x, |d|², t·d, |t × d|, ρ) from nodes (p, t) to ``q`` on components: 3-sequences of floats with
    ``trig`` = :mod:`math`, or of arrays (one node per element) with ``trig`` = :mod:`numpy`."""
    dx, _dy, _dz, dd, td = chord(p, t, q)
    big = max if trig is math else np.maximum
    s = trig.sqrt(big(dd - td * td, 0.0))  # |t × d| for unit t
    return dx, dd, td, s, 2.0 * s / big(dd, _EPS)


def _admissible(dx: Any, td: Any, rho: Any, rho_min: float, rho_max: float) -> Any:
    """Node behind q (d_x > 0), seeing it ahead (t·d > 0), within the nominal curvature range; elementwise."""
    return (dx > 0.0) & (td > 0.0) & (rho >= rho_min) & (rho <= rho_max)
