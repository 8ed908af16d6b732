"""Intraoperative planner (Algorithm 2, Function 3): DirectTrajectory, BestSelection, statuses."""

import math

import numpy as np

from ccs_mj.app.assembly import problem_from_scenario
from ccs_mj.planning.checker import check_trajectory
from ccs_mj.planning.intraop import (
    available_nodes,
    best_nodes,
    best_selection_sampler,
    direct_trajectory,
    plan_intraop,
)
from ccs_mj.planning.params import PlannerParams
from ccs_mj.planning.problem import StartState, make_problem, random_problem
from ccs_mj.planning.result import Status
from ccs_mj.planning.rrtstar import Planner, Tree, plan_static
from ccs_mj.planning.space import Sampler
from ccs_mj.scenario.schema import load

X = np.array([1.0, 0.0, 0.0])
PRM = PlannerParams()


def _arc_goal(rho=0.01, phi=0.5):
    return np.array([math.sin(phi) / rho, 0.0, -(1 - math.cos(phi)) / rho])


def test_direct_trajectory_finds_the_single_arc():
    goal = _arc_goal()
    prob = make_problem(StartState.make(np.zeros(3), X), goal)
    t = direct_trajectory(Planner(prob, PRM))
    assert t.valid and t.nodes == 2 and len(t.segments) == 1
    assert math.isclose(t.segments[0].curvature, 0.01, rel_tol=1e-9)
    assert math.isclose(t.segments[0].length, 50.0, rel_tol=1e-9)
    # bending towards -z: stylet angle 0 (towards -z_t) at beta = gamma = 0
    assert abs(t.segments[0].plane_angle) < 1e-12
    assert check_trajectory(t, prob, PRM).ok


def test_direct_trajectory_refuses_when_an_obstacle_is_on_the_arc():
    rho, phi = 0.01, 0.25
    mid = np.array([math.sin(phi) / rho, 0.0, -(1 - math.cos(phi)) / rho])
    prob = make_problem(StartState.make(np.zeros(3), X), _arc_goal(), obstacles=[mid], radii=[2.0])
    t = direct_trajectory(Planner(prob, PRM))
    assert not t.valid and t.segments == ()


def test_best_selection_only_offers_deeper_nodes():
    prob = make_problem(StartState.make(np.zeros(3), X), [180.0, 0, 0])
    pl = Planner(prob, PRM)
    tree = Tree(prob.start, 5)
    a = pl.connect(tree.P[0], tree.T[0], tree.B[0], np.array([50.0, 3.0, 0]))
    rho, _phi, L, n, b, tq, rot, dmin = a
    tree.add(0, np.array([50.0, 3.0, 0]), tq, b, rho, n, L, rot, pl.seg_cost(rho, rot, dmin), dmin)
    nodes = np.array([[30.0, 1.0, 0], [45.0, 2.0, 0], [90.0, 4.0, 0], [130.0, 3.0, 0]])
    av = available_nodes(nodes, tree)
    assert av.tolist() == [2, 3] and np.all(nodes[av, 0] > 50.0)
    assert available_nodes(np.zeros((0, 3)), tree).size == 0
    f = best_selection_sampler(nodes, pl, Sampler(prob, PRM, np.random.default_rng(0)))
    q, direct, pre = f(tree)
    assert direct and pre is not None and q[0] > 50.0 and np.array_equal(q, nodes[2])
    # no deeper node → falls back to RandomSample (no pre-validated arc)
    q2, _d, pre2 = best_selection_sampler(nodes[:2], pl, Sampler(prob, PRM, np.random.default_rng(0)))(tree)
    assert pre2 is None


def test_best_nodes_exclude_start_target_and_invalid():
    sc = load("paper")
    prob = problem_from_scenario(sc, 1)
    prev = plan_static(prob, sc.planner, np.random.default_rng(0), trees=30).best_trajectory
    pl = Planner(prob, sc.planner)
    bn = best_nodes(prev, pl)
    assert len(bn) == prev.nodes - 2
    for p in bn:
        assert not np.allclose(p, prob.start.position) and not np.allclose(p, prob.goal)
    # an obstacle moved onto the first junction makes that node invalid
    j = prev.segments[0].end
    moved = prob.obstacle_centers.copy()
    moved[0] = j
    bn2 = best_nodes(prev, Planner(prob.with_environment(obstacles_mm=moved), sc.planner))
    assert not any(np.allclose(p, j) for p in bn2)


def test_replans_along_the_previous_best_pass_the_checker():
    sc = load("paper")
    prm = sc.planner
    prob = problem_from_scenario(sc, 3)
    prev = plan_static(prob, prm, np.random.default_rng(1), trees=40).best_trajectory
    rng = np.random.default_rng(7)
    kinds = set()
    for _ in range(25):
        seg = prev.segments[0]
        st = StartState.from_segment(seg, min(2.0, seg.length))
        obs = prob.obstacle_centers + rng.normal(0, 0.5, prob.obstacle_centers.shape)
        p2 = prob.with_environment(obstacles_mm=obs, start=st)
        r = plan_intraop(p2, prm, rng, prev)
        assert len(r.trajectories) == 3
        assert [t.kind for t in r.trajectories] == ["direct", "best_selection", "rrtstar"]
        if r.status is Status.NO_SOLUTION:
            assert r.best is None
            continue
        for t in r.trajectories:
            if t.valid:
                rep = check_trajectory(t, p2, prm)
                assert rep.ok, rep.violations
        kinds.add(r.best_trajectory.kind)
        prev = r.best_trajectory
    assert "best_selection" in kinds or "direct" in kinds


def test_random_scenes_intraop_valid_or_no_solution():
    for seed in range(15):
        prob = random_problem(seed)
        r0 = plan_static(prob, PRM, np.random.default_rng(seed), trees=5)
        r = plan_intraop(prob, PRM, np.random.default_rng(seed), r0.best_trajectory)
        if r.best is None:
            assert r.status is Status.NO_SOLUTION and r.best_trajectory is None
        for t in r.trajectories:
            if t.valid:
                assert check_trajectory(t, prob, PRM).ok


def test_intraop_infeasible_statuses_and_determinism():
    start = StartState.make(np.zeros(3), X)
    ys, zs = np.meshgrid(np.arange(-100, 101, 8.0), np.arange(-100, 101, 8.0))
    wall = np.column_stack([np.full(ys.size, 60.0), ys.ravel(), zs.ravel()])
    blocked = make_problem(start, [150, 5, 0], obstacles=wall, radii=np.full(len(wall), 5.0))
    r = plan_intraop(blocked, PRM, np.random.default_rng(0), None)
    assert r.status is Status.NO_SOLUTION and r.best is None
    assert all(t.iterations <= PRM.max_iterations for t in r.trajectories)
    inside = make_problem(start, [150, 0, 0], obstacles=[[0.5, 0, 0]], radii=[2.0])
    assert plan_intraop(inside, PRM, np.random.default_rng(0), None).status is Status.INVALID_START
    prob = random_problem(4)
    a = plan_intraop(prob, PRM, np.random.default_rng(3), None).to_json()
    b = plan_intraop(prob, PRM, np.random.default_rng(3), None).to_json()
    a.pop("time_s"), b.pop("time_s")
    assert a == b


def test_first_segment_pays_rotation_from_the_start_plane():
    goal = _arc_goal()  # bends in the x-z plane: binormal ±y
    with_plane = make_problem(StartState.make(np.zeros(3), X, np.array([0.0, 0.0, 1.0])), goal)
    t = direct_trajectory(Planner(with_plane, PRM))
    assert math.isclose(abs(t.segments[0].rotation), math.pi / 2, rel_tol=1e-9)
    no_plane = make_problem(StartState.make(np.zeros(3), X), goal)
    assert direct_trajectory(Planner(no_plane, PRM)).segments[0].rotation == 0.0
