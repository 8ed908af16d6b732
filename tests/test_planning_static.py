"""Static planner (Algorithm 1): functions, statuses, determinism, checker-backed properties."""

import math

import numpy as np
import pytest

from ccs_mj.app.assembly import problem_from_scenario
from ccs_mj.planning.checker import check_trajectory
from ccs_mj.planning.geometry import steer
from ccs_mj.planning.params import PlannerParams
from ccs_mj.planning.problem import StartState, make_problem, random_problem
from ccs_mj.planning.result import Status
from ccs_mj.planning.rrtstar import Planner, Tree, plan_static, random_sampler
from ccs_mj.planning.space import Sampler
from ccs_mj.scenario.schema import load

X = np.array([1.0, 0.0, 0.0])


def P(**kw):
    return PlannerParams.from_dict(kw)


def _one_arc_problem(**kw):
    # arc of curvature 0.01 /mm turning 0.5 rad about +z: reachable by one arc
    rho, phi = 0.01, 0.5
    goal = np.array([math.sin(phi) / rho, (1 - math.cos(phi)) / rho, 0.0])
    return make_problem(StartState.make(np.zeros(3), X), goal, **kw), goal


def test_varseglen_returns_the_goal_itself_when_sampled():
    prob, goal = _one_arc_problem()
    r = plan_static(prob, P(goal_bias=1.0), np.random.default_rng(0), trees=3)
    assert r.status is Status.EXACT_SOLUTION
    for t in r.trajectories:
        assert t.valid and t.nodes == 2 and t.iterations == 1
        assert np.array_equal(t.segments[-1].end, goal)
        assert math.isclose(t.segments[0].curvature, 0.01, rel_tol=1e-9)
    # conventional: the goal sample is cut at s, more nodes, ends within tolerance
    prm_c = P(goal_bias=1.0, step_mm=10.0, neighbor_radius_mm=5.0)  # no parent shortcut
    rc = plan_static(prob, prm_c, np.random.default_rng(0), "conventional", trees=3)
    for t in rc.trajectories:
        assert t.valid and t.nodes > 2
        assert np.linalg.norm(t.segments[-1].end - goal) <= prob.goal_tolerance
        assert check_trajectory(t, prob, prm_c).ok


def test_nearest_and_sampler_stay_in_region_and_use_generator_only():
    prob = random_problem(3)
    s = Sampler(prob, P(goal_bias=0.0), np.random.default_rng(5))
    pts = np.array([s.sample()[0] for _ in range(500)])
    assert np.all(pts >= s.lo) and np.all(pts <= s.hi)
    assert np.all(pts[:, 0] >= prob.start.position[0]) and np.all(pts[:, 0] <= prob.goal[0])
    s2 = Sampler(prob, P(goal_bias=0.0), np.random.default_rng(5))
    assert np.array_equal(pts, np.array([s2.sample()[0] for _ in range(500)]))


def test_wall_of_obstacles_gives_no_solution_within_iteration_bound():
    ys, zs = np.meshgrid(np.arange(-100, 101, 8.0), np.arange(-100, 101, 8.0))
    wall = np.column_stack([np.full(ys.size, 60.0), ys.ravel(), zs.ravel()])
    prob = make_problem(StartState.make(np.zeros(3), X), [150, 5, 0], obstacles=wall,
                        radii=np.full(len(wall), 5.0))
    r = plan_static(prob, P(max_iterations=15), np.random.default_rng(0), trees=4)
    assert r.status is Status.NO_SOLUTION and r.best is None and r.best_trajectory is None
    assert all(not t.valid and t.iterations == 15 for t in r.trajectories)


def test_target_needing_too_much_curvature_gives_no_solution():
    prob = make_problem(StartState.make(np.zeros(3), X), [20.0, 40.0, 0.0])
    r = plan_static(prob, P(max_iterations=20), np.random.default_rng(0), trees=5)
    assert r.status is Status.NO_SOLUTION
    assert all(t.iterations <= 20 for t in r.trajectories)


def test_invalid_start_and_goal():
    start = StartState.make(np.zeros(3), X)
    inside = make_problem(start, [150, 0, 0], obstacles=[[1.0, 0, 0]], radii=[3.0])
    assert plan_static(inside, P(), np.random.default_rng(0), trees=2).status is Status.INVALID_START
    bad_goal = make_problem(start, [150, 0, 0], obstacles=[[150.0, 1.0, 0]], radii=[3.0])
    assert plan_static(bad_goal, P(), np.random.default_rng(0), trees=2).status is Status.INVALID_GOAL
    behind = make_problem(StartState.make(np.array([50.0, 0, 0]), X), [40, 0, 0])
    assert plan_static(behind, P(), np.random.default_rng(0), trees=2).status is Status.INVALID_GOAL
    steep = make_problem(StartState.make(np.zeros(3), [1.0, 0, -1.5]), [150, 0, 0])  # |beta| > 45 deg
    assert plan_static(steep, P(), np.random.default_rng(0), trees=2).status is Status.INVALID_START
    with pytest.raises(ValueError):
        plan_static(steep, P(), np.random.default_rng(0), variant="bogus")


def test_same_seed_same_result():
    prob = problem_from_scenario(load("paper"), 2)
    a = plan_static(prob, P(), np.random.default_rng(42), trees=20).to_json()
    b = plan_static(prob, P(), np.random.default_rng(42), trees=20).to_json()
    a.pop("time_s"), b.pop("time_s")
    assert a == b
    c = plan_static(prob, P(), np.random.default_rng(43), trees=20).to_json()
    c.pop("time_s")
    assert c != a


@pytest.mark.parametrize("variant", ["proposed", "conventional"])
def test_every_returned_trajectory_passes_the_independent_checker(variant):
    prm = P(trees_static=6)
    rewires = valid = 0
    for seed in range(24):
        prob = random_problem(seed)
        r = plan_static(prob, prm, np.random.default_rng(seed), variant=variant)
        for t in r.trajectories:
            if t.valid:
                valid += 1
                rep = check_trajectory(t, prob, prm)
                assert rep.ok, (seed, rep.violations)
        rewires += r.info["rewires"]
        if r.best is not None:
            assert r.best_trajectory.cost == min(t.cost for t in r.trajectories if t.valid)
    assert valid > 30
    assert rewires > 0  # rewiring is exercised by this sweep


def test_rewired_trees_keep_every_edge_tangent_continuous_and_feasible():
    prm = P()
    total = 0
    for seed in range(12):
        prob = random_problem(seed)
        pl = Planner(prob, prm)
        rng = np.random.default_rng(seed)
        sample = random_sampler(Sampler(prob, prm, rng))
        for _ in range(8):
            tree = Tree(prob.start, prm.max_iterations + 1)
            pl.grow(tree, sample, "conventional", prm.max_iterations)
            total += tree.rewires
            for i in range(1, tree.n):
                par = int(tree.parent[i])
                assert i in tree.children[par]
                a = steer(tree.P[par].tolist(), tree.T[par].tolist(), tree.P[i].tolist())
                assert a is not None
                rho, phi, L, td, n, b, tq = a
                n, tq = np.array(n), np.array(tq)
                assert np.linalg.norm(tq - tree.T[i]) < 1e-9, (seed, i)
                assert math.isclose(rho, tree.seg_rho[i], rel_tol=1e-9)
                assert pl.val.motion(tree.P[par], tree.T[par], n, rho, phi, L, td) is not None
                assert math.isclose(tree.cost[i], tree.cost[par] + tree.seg_cost[i], abs_tol=1e-9)
    assert total > 0


def test_paper_scenario_proposed_fewer_nodes_and_lower_cost():
    sc = load("paper")
    prob = problem_from_scenario(sc, 1)
    prop = plan_static(prob, sc.planner, np.random.default_rng(0), "proposed", trees=60)
    conv = plan_static(prob, sc.planner, np.random.default_rng(0), "conventional", trees=60)

    def mean(r, key):
        return np.mean([getattr(t, key) for t in r.trajectories if t.valid])

    assert prop.status is Status.EXACT_SOLUTION and conv.status is Status.EXACT_SOLUTION
    assert mean(prop, "nodes") < mean(conv, "nodes")
    assert mean(prop, "cost") < mean(conv, "cost")
    seg = prop.best_trajectory.segments[0]
    assert set(prop.to_json()["trajectories"][prop.best]["segments"][0]) >= {
        "start", "start_tangent", "end", "end_tangent", "curvature", "plane_angle", "length"}
    assert seg.normal.shape == (3,) and abs(np.linalg.norm(seg.normal) - 1) < 1e-12


def test_nearest_is_the_argmin_of_the_steered_arc_length():
    # NearestNode: among nodes behind q that see it ahead with ρ_min ≤ ρ ≤ ρ_max, the shortest arc of steer
    from ccs_mj.planning.space import nearest

    rng = np.random.default_rng(3)
    rho_min, rho_max = 0.0015, 0.02
    for _ in range(300):
        n = int(rng.integers(1, 40))
        P_ = np.column_stack([rng.uniform(0, 100, n), rng.uniform(-20, 20, (n, 2))])
        T_ = np.column_stack([np.ones(n), rng.uniform(-0.5, 0.5, (n, 2))])
        T_ /= np.linalg.norm(T_, axis=1)[:, None]
        q = np.array([rng.uniform(0, 150), *rng.uniform(-30, 30, 2)])
        lengths = []
        for p, t in zip(P_, T_, strict=True):
            a = steer(p.tolist(), t.tolist(), q.tolist())
            ok = a is not None and p[0] < q[0] and a[3] > 0.0 and rho_min <= a[0] <= rho_max
            lengths.append(a[2] if ok else np.inf)
        want = int(np.argmin(lengths)) if np.isfinite(lengths).any() else None
        assert nearest(P_, T_, q, rho_min, rho_max) == want


def test_an_unreachable_goal_is_not_retried_until_the_tree_changes():
    # goal sampled every iteration behind a wall: the tree never grows, so one NearestNode/arc
    # attempt decides all iterations (exact early-out), with the same result as before
    ys, zs = np.meshgrid(np.arange(-100, 101, 8.0), np.arange(-100, 101, 8.0))
    wall = np.column_stack([np.full(ys.size, 60.0), ys.ravel(), zs.ravel()])
    prob = make_problem(StartState.make(np.zeros(3), X), [150, 20, 0], obstacles=wall,
                        radii=np.full(len(wall), 5.0))
    pl = Planner(prob, P(goal_bias=1.0))
    calls = []
    connect = pl.connect
    pl.connect = lambda *a: calls.append(1) or connect(*a)
    tree = Tree(prob.start, 21)
    goal, iters = pl.grow(tree, random_sampler(Sampler(prob, P(goal_bias=1.0), np.random.default_rng(0))),
                          "proposed", 20)
    assert goal is None and iters == 20 and tree.n == 1
    assert len(calls) == 1


def test_segment_cost_closed_form_floats_and_arrays():
    # c_S = c1 ρ/ρ_min + c2 |Δψ| + c3 f_C, f_C = 2 C_d/d_min below the proximity distance (eq. 9-12)
    from ccs_mj.planning.cost import segment_cost

    prm = P()
    rho_min = 1.5e-3
    for rho, rot, d in ((2e-3, -0.7, 4.0), (0.01, 3.0, 12.0), (1.5e-3, 0.0, math.inf)):
        want = prm.c1 * rho / rho_min + prm.c2 * abs(rot) + prm.c3 * (2 * prm.c_d / d if d < prm.proximity_mm else 0.0)
        assert math.isclose(segment_cost(rho, rot, d, rho_min, prm), want, rel_tol=1e-15)
    rho, rot = np.array([2e-3, 0.01]), np.array([-0.7, 3.0])
    one = [segment_cost(float(a), float(b), math.inf, rho_min, prm) for a, b in zip(rho, rot, strict=True)]
    np.testing.assert_array_equal(segment_cost(rho, rot, math.inf, rho_min, prm), one)
    pl = Planner(random_problem(1), prm)
    assert pl.seg_cost(2e-3, -0.7, 4.0) == segment_cost(2e-3, -0.7, 4.0, pl.rho_min, prm)
