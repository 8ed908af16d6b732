"""Planner parameters (the scenario's ``[planner]`` section). Lengths in mm."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

# Documented sane ranges [lo, hi] of every key (README "Scenario keys"): a value outside is a typo or
# a unit mistake that would overflow an allocation (max_iterations near 2**63) or a sample count
# (sample_spacing_mm = 1e-300). Keys without an entry take the defaults below.
INT_RANGE = {"max_iterations": (1, 100_000), "trees_static": (1, 100_000), "trees_intraop": (1, 10_000),
             "thresnum": (1, 100_000)}
FLOAT_RANGE = {"sample_spacing_mm": (1e-3, 100.0), "goal_bias": (0.0, 1.0), "time_budget_s": (1e-6, 86_400.0)}
FLOAT_MAX = 1e6  # any other length [mm] or weight


@dataclass(frozen=True)
class PlannerParams:
    """Parameters of Algorithms 1-2 (paper Table 1 and §5)."""

    max_iterations: int = 40  # maxIteration per tree
    goal_bias: float = 0.15  # P_threshold
    trees_static: int = 200  # ValidTreeNum, preoperative (Fig. 8)
    trees_intraop: int = 3  # ValidTreeNum, intraoperative
    thresnum: int = 3  # trees with index < thresnum use BestSelection (Algorithm 2)
    step_mm: float = 30.0  # arc length s at which NewNode cuts a segment
    neighbor_radius_mm: float = 60.0  # FindNeighbor radius r (tuned: Fig. 6 nodes 3.8 vs paper 3.73)
    goal_tolerance_mm: float = 1.0  # d in Algorithm 1 line 6
    clearance_margin_mm: float = 1.0  # added to needle radius + obstacle radius
    max_angle_deg: float = 45.0  # bound on |β|, |γ| along every arc
    sample_spacing_mm: float = 0.5  # dense sampling of arcs for clearance
    c1: float = 0.1  # weight of f_L (relative length)
    c2: float = 0.5  # weight of f_R (needle rotation)
    c3: float = 0.4  # weight of f_C (obstacle proximity)
    proximity_mm: float = 10.0  # f_C is non-zero for points closer than this to an obstacle centre
    c_d: float = 5.0  # C_d of eq. 12 [mm]: f_C = 2 C_d / d_min (see planning/cost.py)
    sample_margin_mm: float = 30.0  # lateral widening of the sampling box around root and goal
    replan_interval_mm: float = 1.0  # intraoperative update resolution
    escape_mm: float = 10.0  # path length from a start inside the clearance margin over which it may stay inside
    # plan and supervise with a margin that covers the scene's declared tip disturbances: the scenario
    # loader adds [disturbance] magnitude to clearance_margin_mm and to the supervisor's margin_mm
    # (ccs_mj.scenario.schema.with_disturbance_margin); false keeps the paper's 1 mm
    disturbance_margin: bool = False
    # preoperative trees each from their own generator (spawned from the run's), grown on the
    # machine's cores: another random stream than the paper reproduction's one shared generator
    parallel_trees: bool = False
    # wall-clock budget [s] of each plan()/replan() call of a plugin planner ([planner] class): a call
    # over it is discarded (a failed replan, "planner over its time budget"); the built-in planner's
    # results never depend on wall time and ignore it
    time_budget_s: float = 10.0

    def sample_padding(self, required_mm: np.ndarray) -> float:
        """Clearance padding ε = h²/(4 r_min) [mm] of the sampled clearance test (h = ``sample_spacing_mm``,
        r_min = the smallest required centre distance in ``required_mm`` (K,), 1 mm without obstacles):
        how far an arc can dip towards an obstacle between two samples. Defined once here because it is
        part of the escape rule (:mod:`~ccs_mj.planning.validity`) that the independent checker applies too."""
        h = self.sample_spacing_mm
        rmin = float(np.min(required_mm)) if np.size(required_mm) else 1.0
        return h * h / (4.0 * max(rmin, 1e-3))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PlannerParams:
        """Build from a TOML table; unknown keys and bad values raise ValueError naming the key."""
        known = {f.name: f for f in fields(cls)}
        out: dict[str, Any] = {}
        for key, val in d.items():
            if key not in known:
                raise ValueError(f"unknown key '{key}' (known: {', '.join(known)})")
            default = known[key].default
            if isinstance(default, bool):
                if not isinstance(val, bool):
                    raise ValueError(f"'{key}' must be true or false, got {val!r}")
            elif isinstance(default, int):
                lo, hi = INT_RANGE.get(key, (1, 100_000))
                if not isinstance(val, int) or isinstance(val, bool) or not lo <= val <= hi:
                    raise ValueError(f"'{key}' must be an integer in [{lo}, {hi}], got {val!r}")
            else:
                if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val):
                    raise ValueError(f"'{key}' must be a finite number, got {val!r}")
                lo, hi = FLOAT_RANGE.get(key, (0.0, FLOAT_MAX))
                if not lo <= val <= hi:
                    raise ValueError(f"'{key}' must be in [{lo:g}, {hi:g}], got {val!r}")
                val = float(val)
            out[key] = val
        p = cls(**out)
        if not 0.0 <= p.goal_bias <= 1.0:
            raise ValueError(f"'goal_bias' must be in [0, 1], got {p.goal_bias}")
        if not 0.0 < p.max_angle_deg < 90.0:
            raise ValueError(f"'max_angle_deg' must be in (0, 90), got {p.max_angle_deg}")
        for key in ("step_mm", "neighbor_radius_mm", "goal_tolerance_mm", "sample_spacing_mm",
                    "replan_interval_mm", "proximity_mm"):
            if getattr(p, key) <= 0:
                raise ValueError(f"'{key}' must be > 0, got {getattr(p, key)}")
        return p
