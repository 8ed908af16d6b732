"""A test planner plugin: the paper's preoperative plan, then replans that are well-formed arcs of the
needle's smallest curvature straight ahead, through whatever is there (a planner that cannot be trusted)."""

from __future__ import annotations

import numpy as np

from ccs_mj.planning.geometry import arc_end, plane_angle
from ccs_mj.planning.params import PlannerParams
from ccs_mj.planning.problem import Problem
from ccs_mj.planning.protocol import RRTStarPlanner
from ccs_mj.planning.result import PlanResult, Segment, Status, Trajectory


class StraightReplans:
    def __init__(self, params: PlannerParams) -> None:
        self.inner = RRTStarPlanner(params)

    def plan(self, problem: Problem, rng: np.random.Generator) -> PlanResult:
        return self.inner.plan(problem, rng)

    def replan(self, problem: Problem, rng: np.random.Generator, previous: Trajectory | None) -> PlanResult:
        p, t = problem.start.position, problem.start.tangent
        n = np.cross(t, [0.0, 0.0, 1.0])
        n /= np.linalg.norm(n)
        rho, length = problem.rho_min, float(problem.goal[0] - p[0])
        end, end_t = arc_end(p, t, n, rho, length)
        seg = Segment(p, t, end, end_t, n, rho, float(plane_angle(t, n)), length)
        return PlanResult(Status.EXACT_SOLUTION, 0.0, 0, (Trajectory(True, 2, 0.0, 1, (seg,)),))
