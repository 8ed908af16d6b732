"""``[planner] disturbance_margin``: plan and supervise with the paper's margins plus the scene's
declared disturbance magnitude (off by default)."""

from __future__ import annotations

import numpy as np
import pytest

from ccs_mj.app.assembly import closed_loop_tracker, environment_from_scenario, preoperative_plan
from ccs_mj.planning.checker import check_trajectory
from ccs_mj.planning.params import PlannerParams
from ccs_mj.scenario import schema as S


def _paper(**over) -> S.Scenario:
    return S.load("paper").with_overrides({"planner.trees_static": 20, **over})


def test_off_by_default_on_adds_the_disturbance_magnitude():
    sc = S.load("paper")
    assert not sc.planner.disturbance_margin
    assert sc.planner.clearance_margin_mm == 1.0 and sc.controller.supervisor.margin_mm == 0.25
    on = sc.with_overrides({"planner.disturbance_margin": True})
    assert on.planner.clearance_margin_mm == 4.0 and on.controller.supervisor.margin_mm == 3.25
    # with the user's own margins, and without declared disturbances (nothing to cover)
    own = sc.with_overrides({"planner.disturbance_margin": True, "planner.clearance_margin_mm": 0.5,
                             "controller.supervisor_margin_mm": 0.1, "disturbance.magnitude": 2.0})
    assert own.planner.clearance_margin_mm == 2.5 and own.controller.supervisor.margin_mm == pytest.approx(2.1)
    calm = on.with_overrides({"disturbance.depths": []})
    assert calm.planner.clearance_margin_mm == 1.0 and calm.controller.supervisor.margin_mm == 0.25


def test_a_bad_value_names_the_key():
    with pytest.raises(S.ScenarioError, match="disturbance_margin"):
        S.load("paper").with_overrides({"planner.disturbance_margin": "yes"})


def test_the_preoperative_plan_keeps_the_disturbance_margin():
    """Static obstacles, target 3, the same seed: the plan with the option clears every obstacle by 3 mm more
    than the paper's margin (the independent checker at margin 4 mm); the paper's own plan does not."""
    on = _paper(**{"planner.disturbance_margin": True})
    off = _paper()
    strict = PlannerParams(clearance_margin_mm=4.0)
    reports = {}
    for name, sc in (("on", on), ("off", off)):
        env = environment_from_scenario(sc, 3, np.random.default_rng(0), static=True)
        problem, plan = preoperative_plan(sc, 3, np.random.default_rng(2), sc.planner, env)
        assert plan.best_trajectory is not None
        reports[name] = check_trajectory(plan.best_trajectory, problem, strict)
    assert reports["on"].ok and reports["on"].min_clearance >= 0.0
    assert reports["off"].min_clearance < 0.0


def test_replans_and_supervisor_get_the_margin():
    sc = _paper(**{"planner.disturbance_margin": True})
    env = environment_from_scenario(sc, 3, np.random.default_rng(0), static=True)
    tracker = closed_loop_tracker(sc, 3, "intraop", env, np.random.default_rng(2))
    assert tracker.params.clearance_margin_mm == 4.0 and tracker.planner.params.clearance_margin_mm == 4.0
    np.testing.assert_allclose(tracker.supervisor.required, env.obstacle_radius + 0.5 * sc.needle.diameter + 3.25)
