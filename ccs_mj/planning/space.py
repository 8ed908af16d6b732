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

import numpy as np

from ccs_mj.planning import kernels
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
        self.span = self.hi - self.lo
        self.goal = goal
        self.bias = params.goal_bias
        self.rng = rng

    def sample(self) -> tuple[np.ndarray, bool]:
        """(q_samp, direct): the goal with probability P_threshold (direct = True), else a random point."""
        u = self.rng.random(4)
        if u[0] < self.bias:
            return self.goal, True
        return self.lo + u[1:] * self.span, False


def nearest(P: np.ndarray, T: np.ndarray, q: np.ndarray, rho_min: float, rho_max: float) -> int | None:
    """Index of the nearest node (rows of ``P``, ``T``) to ``q`` under the steering-aware metric.

    The metric is the arc length L = |d|²·atan2(s, t·d)/s of :func:`~ccs_mj.planning.geometry.steer`
    (s = |t × d|, ρ = 2s/|d|²), computed from |t × d|² = |d|² − (t·d)² (unit t: no normal needed);
    inadmissible nodes count as infinitely far, and the first admissible node of least L wins.
    Compiled: :func:`ccs_mj.planning.kernels.nearest_node`.
    """
    i = kernels.nearest_node(P, T, len(P), q, rho_min, rho_max)
    return None if i < 0 else i
