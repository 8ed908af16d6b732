"""Whole-needle clearance and replans from a start inside the clearance margin
(the escape rule, item 4): closed-form cases, the validator against the independent checker in
both modes, and the default ("tip") results pinned to the code before these options existed."""

import dataclasses
import math

import numpy as np
import pytest
from test_planning_motion import (
    PRM,
    X,
    Y,
    _arc_trajectory,
    _feasible_arcs_from_start,
    _moving_problem,
    _on_arc,
    _problem,
    _verdicts,
)

from ccs_mj.app.assembly import environment_from_scenario, problem_from_scenario
from ccs_mj.planning.checker import check_trajectory
from ccs_mj.planning.intraop import direct_trajectory, plan_intraop
from ccs_mj.planning.motion import ObstacleMotion
from ccs_mj.planning.params import PlannerParams
from ccs_mj.planning.problem import StartState, make_problem, random_problem
from ccs_mj.planning.result import Status
from ccs_mj.planning.rrtstar import Planner, plan_static
from ccs_mj.planning.validity import Validator
from ccs_mj.scenario.schema import load
from ccs_mj.sensing.world_model import motion_from_environment

WN = "whole-needle"
REQ = 2.0 + 0.216 + PRM.clearance_margin_mm  # the test obstacle's required centre distance (radius 2 mm)


def _whole(prob, t_end=None):
    return prob.with_environment(motion=prob.motion.with_clearance(WN, t_end))


# --- whole-needle clearance: closed forms --------------------------------------------------------------------------

def test_a_point_the_obstacles_later_swing_reaches_is_valid_for_the_tip_only():
    # T = 400 s: the whole insertion lies in the first half period (known line, no envelope).
    # P0 is 10 mm beside the arc point at s = 25 mm and the obstacle swings A = 10 mm towards it:
    # at τ = 25 ± 2 s it is 10 (1 − sin(2π·27/400)) = 5.9 mm away, at τ = 100 s exactly on it.
    prob = _problem(_on_arc(25.0) - 10.0 * Y, 10.0, 400.0, Y, 0.0)
    assert _verdicts(prob) == (True, True)  # tip: clear while the tip passes
    # whole-needle, derived end of the insertion: the planner's depth bound √2·(x_goal + 1)/v + slack
    # = 71.2 s (centre 1.0 mm from the point), the checker's exact 50 mm/v + slack = 52 s (2.7 mm)
    assert _verdicts(_whole(prob)) == (False, False)
    # an insertion known to end at t = 100 s: the centre reaches the point, the gap is −REQ
    late = _whole(prob, t_end=100.0)
    assert _verdicts(late) == (False, False)
    assert math.isclose(check_trajectory(_arc_trajectory(), late, PRM).min_clearance, -REQ, abs_tol=1e-6)
    # the same swing away from the path: the direction is known until the zero crossing at 200 s,
    # so the whole-needle check is the swept capsule, not a sphere
    away = _problem(_on_arc(25.0) - 10.0 * Y, 10.0, 400.0, -Y, 0.0)
    assert _verdicts(_whole(away, t_end=100.0)) == (True, True)


def test_after_the_zero_crossing_the_whole_needle_check_is_the_sphere_r_plus_amplitude():
    # closed form of the worst case: a window after the crossing at t_c = 20 s (T = 40 s)
    mo = ObstacleMotion.make([[0.0, 0.0, 0.0]], [6.0], [40.0], [Y], 0.0, 1.0)
    assert float(mo.t_cross[0]) == 20.0
    p = np.array([[0.0, 0.0, 15.0]])  # 15 mm from P0, off the known line
    req = np.array([3.0])
    long_ = mo.gaps(p, np.array([21.0]), np.array([21.0 + 10.0]), req)  # ≥ a quarter period: max|sin| = 1
    assert math.isclose(float(long_[0, 0]), 15.0 - 6.0 - 3.0, abs_tol=1e-12)
    short = mo.gaps(p, np.array([21.0]), np.array([24.0]), req)  # before the peak at 30 s: |sin| at 24 s
    assert math.isclose(float(short[0, 0]), 15.0 - 6.0 * abs(math.sin(2 * math.pi * 24 / 40)) - 3.0, abs_tol=1e-12)
    # the whole-needle windows: from the earliest arrival until the end of the insertion
    lo, hi = mo.windows(5.0, np.array([0.0, 10.0]))
    lo_w, hi_w = mo.windows(5.0, np.array([0.0, 10.0]), until=100.0)
    assert np.array_equal(lo, lo_w) and np.array_equal(hi_w, [100.0, 100.0])
    assert math.isclose(mo.insertion_end(5.0), 0.0 + math.sqrt(2) * 5.0 + 2.0)
    assert mo.with_clearance(WN, 42.0).insertion_end(5.0) == 42.0
    # on an arc: P0 beside the point the tip reaches at τ ≈ 10 s (before t_c), moving away from it
    # (harmless for the tip), at r + A + needle radius + margin ± 0.3 mm (padding 0.02 mm)
    for delta, whole_ok in ((-0.3, False), (0.3, True)):
        prob = _problem(_on_arc(10.0) - (REQ + 6.0 + delta) * Y, 6.0, 40.0, -Y, 0.0)
        assert _verdicts(prob) == (True, True)
        assert _verdicts(_whole(prob)) == (whole_ok, whole_ok)


def test_static_obstacles_are_unaffected_by_the_mode():
    prm = PlannerParams(trees_static=6)
    for seed in range(8):
        prob = random_problem(seed)
        k = prob.obstacle_centers.shape[0]
        still = ObstacleMotion.make(prob.obstacle_centers, np.zeros(k), np.full(k, 50.0), np.zeros((k, 3)), 3.0, 1.0)
        runs = []
        for mode in ("tip", WN):
            p = prob.with_environment(motion=still, clearance=mode)
            assert p.motion.clearance == mode
            res = plan_static(p, prm, np.random.default_rng(seed)).to_json()
            res.pop("time_s")
            runs.append(res)
        assert runs[0] == runs[1]
    # without a motion model the mode has nothing to act on; a bad mode is an error
    assert random_problem(1).with_environment(clearance=WN).motion is None
    with pytest.raises(ValueError):
        random_problem(1).with_environment(clearance="shaft")
    with pytest.raises(ValueError):
        ObstacleMotion.make(np.zeros((1, 3)), [1.0], [50.0], [Y], 0.0, 1.0, clearance="shaft")
    with pytest.raises(ValueError):
        ObstacleMotion.make(np.zeros((1, 3)), [1.0], [50.0], [Y], 10.0, 1.0, clearance=WN, t_end=5.0)


# --- whole-needle clearance: validator and checker on random problems -------------------------------------------

@pytest.mark.parametrize("mode", ["tip", WN])
@pytest.mark.parametrize("seed", range(10))
def test_planners_return_only_checker_accepted_trajectories_in_both_modes(seed, mode):
    prob = _moving_problem(seed)
    prob = prob.with_environment(motion=prob.motion, clearance=mode)
    prm = PlannerParams(trees_static=15)
    res = plan_static(prob, prm, np.random.default_rng(seed))
    for tr in res.trajectories:
        if tr.valid:
            rep = check_trajectory(tr, prob, prm)
            assert rep.ok, rep.violations
            if mode == WN:  # the whole-needle condition contains the tip's
                assert check_trajectory(tr, prob, prm, clearance="tip").ok
    prev = res.best_trajectory
    if prev is not None:
        st = StartState.from_segment(prev.segments[0], min(3.0, prev.segments[0].length))
        mo2 = dataclasses.replace(prob.motion, t_now=prob.motion.t_now + 3.0)
        p2 = prob.with_environment(obstacles_mm=mo2.current_centers(), start=st, motion=mo2)
        for tr in plan_intraop(p2, prm, np.random.default_rng(seed), prev).trajectories:
            if tr.valid:
                rep = check_trajectory(tr, p2, prm)
                assert rep.ok, rep.violations


@pytest.mark.parametrize("seed", range(6))
def test_whole_needle_arc_check_is_the_exact_worst_case_over_the_long_windows(seed):
    # Validator.motion in whole-needle mode: None iff a sample's worst case over [earliest arrival,
    # end of the insertion] is too close (given the geometry passes); accepted ⇒ accepted by the tip mode
    prob = _moving_problem(seed)
    if prob.obstacle_centers.shape[0] == 0:
        pytest.skip("no obstacles")
    whole = prob.with_environment(motion=prob.motion, clearance=WN)
    val, val_tip = Validator(whole, PRM), Validator(prob, PRM)
    assert val.hold_until == whole.motion.insertion_end(float(prob.goal[0]) + PRM.goal_tolerance_mm)
    seen = {True: 0, False: 0}
    for arc, s, pts in _feasible_arcs_from_start(prob, np.random.default_rng(seed)):
        lo, hi = whole.motion.windows(0.0, s, val.hold_until)
        blocked = bool(np.any(whole.motion.gaps(pts, lo, hi, val.pad_req) < 0.0))
        got = val.motion(*arc)
        assert (got is None) == blocked
        if got is not None:
            assert val_tip.motion(*arc) is not None
        seen[blocked] += 1
    assert seen[True] > 0 and seen[False] > 0


def test_paper_scene_whole_needle_plans_clear_the_spheres_r_plus_amplitude():
    # at t = 0 every point of the 185 mm insertion stays in tissue past the first zero crossing
    # (25 s) for more than a quarter period: the shaft must clear r + A about each P0
    sc = load("paper")
    env = environment_from_scenario(sc, 1, np.random.default_rng(0))
    mo = motion_from_environment(env, 0.0, sc.needle.speed)
    prob = problem_from_scenario(sc, 1)
    whole = prob.with_environment(motion=mo, clearance=WN)
    inflated = dataclasses.replace(prob, obstacle_centers=mo.p0, obstacle_radii=prob.obstacle_radii + mo.amplitude)
    res = plan_static(whole, sc.planner, np.random.default_rng(0), trees=40)
    valid = [tr for tr in res.trajectories if tr.valid]
    assert valid
    for tr in valid:
        assert check_trajectory(tr, whole, sc.planner).ok
        assert check_trajectory(tr, inflated, sc.planner).ok


# --- default mode: unchanged ------------------------------------------------------------------------------------

# (best tree, valid trees, best cost, sum of valid costs) of the code before the clearance modes and
# the escape rule (commit a24669d): 50 trees, seed 0, paper targets 1-3, static and with the
# scenario's motion as known at t = 0 (environment seed 0)
PINNED = {
    ("static", 1): (4, 40, 2.5409642040299367, 146.30348140202267),
    ("static", 2): (42, 39, 2.3486684865533025, 134.2842382805722),
    ("static", 3): (46, 38, 2.3001402562469284, 132.9518039396867),
    ("moving", 1): (4, 2, 3.5707971508216825, 8.09354013437957),
    ("moving", 2): (39, 1, 3.0875225858376285, 3.0875225858376285),
    ("moving", 3): (14, 1, 3.85617559880583, 3.85617559880583),
}


@pytest.mark.parametrize("kind,target", sorted(PINNED))
def test_default_mode_plans_are_those_of_the_code_before(kind, target):
    sc = load("paper")
    prob = problem_from_scenario(sc, target)
    if kind == "moving":
        env = environment_from_scenario(sc, target, np.random.default_rng(0))
        prob = prob.with_environment(motion=motion_from_environment(env, 0.0, 1.0))
        assert prob.motion.clearance == "tip"
    res = plan_static(prob, sc.planner, np.random.default_rng(0), trees=50)
    costs = [tr.cost for tr in res.trajectories if tr.valid]
    best, n_valid, best_cost, total = PINNED[(kind, target)]
    assert (res.best, len(costs)) == (best, n_valid)
    assert math.isclose(res.best_trajectory.cost, best_cost, rel_tol=1e-12)
    assert math.isclose(sum(costs), total, rel_tol=1e-12)


# --- escape rule: a start inside the clearance margin ----------------------------------------------------------

R_OBS = 4.0
REQ_OBS = R_OBS + 0.216 + PRM.clearance_margin_mm


def _near_start(gap, angle_deg, goal=(150.0, -10.0, 0.0), motion=None):
    """Start at the origin along +x, one obstacle (radius 4 mm) with surface gap ``gap`` [mm] (needle
    radius counted) in the x-y plane at ``angle_deg`` from the tangent (90: beside, < 90: ahead)."""
    a = math.radians(angle_deg)
    c = (R_OBS + 0.216 + gap) * np.array([math.cos(a), math.sin(a), 0.0])
    prob = make_problem(StartState.make(np.zeros(3), X), goal, obstacles=[c], radii=[R_OBS],
                        workspace=((-20.0, -100.0, -100.0), (200.0, 100.0, 100.0)))
    return prob if motion is None else prob.with_environment(motion=motion)


def _first_arc_distance(tr, c):
    seg = tr.segments[0]
    s = np.linspace(0.0, seg.length, 4001)
    return float(np.linalg.norm(seg.point(s) - c, axis=1).min())


@pytest.mark.parametrize("goal", [(150.0, -10.0, 0.0), (150.0, 20.0, 0.0)])
def test_a_start_half_a_millimetre_inside_the_margin_plans_when_it_moves_away(goal):
    # beside the obstacle, the tangent along its surface: every arc from it moves away (an arc of
    # radius ≥ 50 mm bending towards a sphere of radius 4.7 mm still leaves it), also towards +y
    prob = _near_start(0.5, 90.0, goal)
    c, d0 = prob.obstacle_centers[0], float(np.linalg.norm(prob.obstacle_centers[0]))
    val = Validator(prob, PRM)
    assert not val.state(prob.start.position) and val.valid_start(prob.start.position, prob.start.tangent)
    eps = PRM.sample_padding(np.array([REQ_OBS]))
    for res in (plan_static(prob, PRM, np.random.default_rng(0), trees=10),
                plan_intraop(prob, PRM, np.random.default_rng(0), None)):
        assert res.status is Status.EXACT_SOLUTION
        for tr in res.trajectories:
            if tr.valid:
                rep = check_trajectory(tr, prob, PRM)
                assert rep.ok, rep.violations
                assert _first_arc_distance(tr, c) >= d0 - eps  # never closer than the start
    # a start 0.5 mm inside the margin of a static obstacle, but outside the obstacle, in a moving scene too
    mo = ObstacleMotion.make(prob.obstacle_centers, [0.0], [50.0], [Y], 0.0, 1.0)
    for mode in ("tip", WN):
        moving = prob.with_environment(motion=mo, clearance=mode)
        assert plan_intraop(moving, PRM, np.random.default_rng(0), None).status is Status.EXACT_SOLUTION


def test_a_start_in_collision_is_invalid_and_one_heading_into_the_obstacle_has_no_plan():
    for gap in (-0.2, 0.0):  # inside the obstacle (needle radius counted), or touching it
        prob = _near_start(gap, 90.0)
        assert plan_static(prob, PRM, np.random.default_rng(0), trees=3).status is Status.INVALID_START
        assert plan_intraop(prob, PRM, np.random.default_rng(0), None).status is Status.INVALID_START
    # 0.5 mm inside the margin with the obstacle 60° ahead: every first arc comes closer to it
    ahead = _near_start(0.5, 60.0, goal=(150.0, -25.0, 0.0))  # one arc (ρ = 2.2e-3 /mm) reaches it
    res = plan_static(ahead, PRM, np.random.default_rng(0), trees=10)
    assert res.status is Status.NO_SOLUTION
    # ... and the checker rejects the direct arc (it passes with the obstacle absent)
    tr = direct_trajectory(Planner(make_problem(ahead.start, ahead.goal), PRM))
    rep = check_trajectory(tr, ahead, PRM)
    assert tr.valid and not rep.ok and "segment 0" in rep.violations[0]


def test_the_escape_ends_after_escape_mm_of_path():
    # leaving the margin from 0.5 mm inside it along the surface takes > 2 mm of path (≥ 2.1 mm even
    # bending away at ρ_max), so with escape_mm = 2 there is no plan; the default 10 mm leaves room
    prob = _near_start(0.5, 90.0)
    short = PlannerParams(escape_mm=2.0)
    assert plan_static(prob, short, np.random.default_rng(0), trees=10).status is Status.NO_SOLUTION
    tr = plan_static(prob, PRM, np.random.default_rng(0), trees=10).best_trajectory
    assert tr is not None and not check_trajectory(tr, prob, short).ok
    with pytest.raises(ValueError):
        PlannerParams.from_dict({"escape_mm": -1.0})


@pytest.mark.parametrize("mode", [None, "tip", WN])
@pytest.mark.parametrize("seed", range(8))
def test_escape_plans_pass_the_checker_on_random_problems(seed, mode):
    # random scenes with an extra obstacle next to the start, 0.05-0.95 mm inside its margin, in any
    # direction (ahead of, beside or behind the start); static, or moving (the extra one too)
    rng = np.random.default_rng(500 + seed)
    base = random_problem(seed)
    prm = PlannerParams(trees_static=8)
    found = 0
    for _ in range(3):
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        r = float(rng.uniform(3.0, 7.0))
        c = base.start.position + (r + base.needle_radius + rng.uniform(0.05, 0.95)) * v
        prob = dataclasses.replace(base, obstacle_centers=np.vstack([base.obstacle_centers, c]),
                                   obstacle_radii=np.append(base.obstacle_radii, r))
        if mode is not None:
            k = prob.obstacle_centers.shape[0]
            dirs = rng.normal(size=(k, 3))
            mo = ObstacleMotion.make(prob.obstacle_centers, rng.uniform(0, 3, k), np.full(k, 50.0), dirs,
                                     float(rng.uniform(0, 60)), 1.0, clearance=mode)
            prob = prob.with_environment(mo.current_centers(), motion=mo)
            if not Validator(prob, prm).valid_start(prob.start.position, prob.start.tangent):
                continue
        res = plan_static(prob, prm, np.random.default_rng(seed))
        assert res.status is not Status.INVALID_START
        for tr in res.trajectories:
            if tr.valid:
                found += 1
                rep = check_trajectory(tr, prob, prm)
                assert rep.ok, rep.violations
        for tr in plan_intraop(prob, prm, np.random.default_rng(seed), res.best_trajectory).trajectories:
            if tr.valid:
                rep = check_trajectory(tr, prob, prm)
                assert rep.ok, rep.violations
    if mode is None:
        assert found > 0
