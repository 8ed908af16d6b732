"""Time-aware obstacle clearance: ObstacleMotion (known part, envelope, windows), validator,
independent checker, planners with a motion model, motion_from_environment."""

import dataclasses
import math

import numpy as np
import pytest

from ccs_mj.app.assembly import environment_from_scenario, problem_from_scenario
from ccs_mj.planning.checker import check_trajectory
from ccs_mj.planning.intraop import direct_trajectory, plan_intraop
from ccs_mj.planning.motion import ObstacleMotion, _abs_sin_max, _abs_sin_peak, _capsule_gap
from ccs_mj.planning.params import PlannerParams
from ccs_mj.planning.problem import StartState, make_problem, random_problem
from ccs_mj.planning.rrtstar import Planner, plan_static
from ccs_mj.scenario.schema import load
from ccs_mj.sensing.world_model import motion_from_environment
from ccs_mj.world.environment import Environment

X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])
PRM = PlannerParams()
RHO, PHI = 0.01, 0.5  # the test arc: 50 mm long, bending towards -z, tip at 1 mm/s


def _on_arc(s):
    a = RHO * s
    return np.array([math.sin(a) / RHO, 0.0, -(1 - math.cos(a)) / RHO])


GOAL = _on_arc(PHI / RHO)


def _problem(p0, amp, period, direction, t_now, radius=2.0, **timing):
    """The single-arc scene with one obstacle; ``p0`` its centre of oscillation."""
    mo = ObstacleMotion.make([p0], [amp], [period], [direction], t_now, 1.0, **timing)
    return make_problem(StartState.make(np.zeros(3), X), GOAL, obstacles=mo.current_centers(),
                        radii=[radius]).with_environment(motion=mo)


def _arc_trajectory():
    return direct_trajectory(Planner(make_problem(StartState.make(np.zeros(3), X), GOAL), PRM))


def _static(prob):
    return prob.with_environment()  # same obstacles now, no motion model


def _verdicts(prob):
    """(validator accepts the arc, checker accepts it) for ``prob``."""
    planned = direct_trajectory(Planner(prob, PRM)).valid
    checked = check_trajectory(_arc_trajectory(), prob, PRM).ok
    return planned, checked


def test_arc_through_where_the_obstacle_will_be_is_rejected():
    # T = 200 s: the whole arc is reached before the zero crossing at t = 100 s (known part).
    # At τ = 25 s (s = 25 mm) the obstacle is 10 sin(π/4) = 7.07 mm along +y from P0.
    p0 = _on_arc(25.0) - 10 * math.sin(math.pi / 4) * Y
    prob = _problem(p0, 10.0, 200.0, Y, 0.0)
    assert np.linalg.norm(prob.obstacle_centers[0] - _on_arc(25.0)) > 7.0  # clear now
    assert _verdicts(_static(prob)) == (True, True)  # motion-unaware: accepted
    assert _verdicts(prob) == (False, False)  # time-aware: rejected by both
    assert check_trajectory(_arc_trajectory(), prob, PRM).min_clearance < -3.0


def test_arc_through_where_the_obstacle_is_or_was_is_accepted_once_it_has_left():
    # the obstacle sits on the arc now (t = 0) and moves 20 sin(2π τ/200) along +y: ≈ 14 mm
    # away when the tip arrives at τ ≈ 25 s
    prob = _problem(_on_arc(25.0), 20.0, 200.0, Y, 0.0)
    assert np.allclose(prob.obstacle_centers[0], _on_arc(25.0))
    assert _verdicts(_static(prob)) == (False, False)
    assert _verdicts(prob) == (True, True)
    # "was": it crossed the arc at t = 0 and it is now t = 5 (the tip is at the start)
    p_was = _problem(_on_arc(25.0), 20.0, 200.0, Y, 5.0)
    assert _verdicts(p_was) == (True, True)
    # but it can be hit if the tip is late: the timing window covers that
    slow = _problem(_on_arc(25.0), 20.0, 200.0, Y, 0.0, slack_s=30.0)
    assert _verdicts(slow) == (False, False)


def test_after_the_zero_crossing_the_envelope_sphere_is_used():
    # T = 40: zero crossing at t_c = 20 s; the direction after it is unknown. P0 is 9 mm
    # beside the arc at s = 30; the obstacle now moves along -y (towards the arc) but is
    # still at x ≈ 29.5 while the tip is at x ≤ 20 (before t_c).
    p0 = _on_arc(30.0) + 9.0 * Y
    prob = _problem(p0, 10.0, 40.0, -Y, 0.0)
    assert math.isclose(float(prob.motion.t_cross[0]), 20.0)
    # continuing the current motion past t_c would put it at P0 + 10 y at τ = 30 (19 mm
    # away): fine. The envelope (radius 2 + 10 |sin(2π·30/40)| = 12 mm at τ = 30) is not.
    assert _verdicts(prob) == (False, False)
    # the envelope is time-dependent: with A = 6, passing 9 mm beside P0 at τ ≈ 40 s (sin ≈ 0,
    # envelope ≈ 2 + 1.9 mm) is fine ...
    prob40 = _problem(_on_arc(40.0) + 9.0 * Y, 6.0, 40.0, -Y, 0.0)
    assert _verdicts(prob40) == (True, True)
    # ... but not with a timing window wide enough to reach the peak (2 + 6 mm)
    assert _verdicts(_problem(_on_arc(40.0) + 9.0 * Y, 6.0, 40.0, -Y, 0.0, slack_s=12.0)) == (False, False)


def test_horizon_falls_back_to_the_obstacles_now():
    p0 = _on_arc(25.0) - 10 * math.sin(math.pi / 4) * Y
    prob = _problem(p0, 10.0, 200.0, Y, 0.0, horizon_s=10.0)  # the encounter is beyond 10 s
    assert _verdicts(prob) == (True, True)
    prob = _problem(p0, 10.0, 200.0, Y, 0.0, horizon_s=40.0)
    assert _verdicts(prob) == (False, False)


def test_start_validity_uses_the_obstacles_now():
    # an obstacle that will sweep over the start point later: the start is valid, but the
    # obstacle's envelope and motion make the first arc infeasible
    prob = _problem(np.array([3.0, 0.0, 0.0]) - 6.0 * Y, 6.0, 40.0, Y, 0.0, radius=2.0)
    pl = Planner(prob, PRM)
    assert pl.check_endpoints() is None
    assert not direct_trajectory(pl).valid


def test_abs_sin_helpers_match_brute_force():
    rng = np.random.default_rng(0)
    x1 = rng.uniform(-10, 10, 500)
    x2 = x1 + rng.uniform(0, 5, 500)
    xs = x1[:, None] + (x2 - x1)[:, None] * np.linspace(0, 1, 4001)[None, :]
    assert np.allclose(_abs_sin_max(x1, x2), np.abs(np.sin(xs)).max(axis=1), atol=1e-6)
    peak = _abs_sin_peak(x1, x2)
    assert np.array_equal(peak, np.abs(np.sin(xs)).max(axis=1) > 1 - 1e-6)
    assert np.all(_abs_sin_max(x1, x2)[peak] == 1.0)  # exactly A at a peak


def test_capsule_gap_is_the_distance_to_the_swept_segment():
    # known part of one half period [hπ, (h+1)π): the centre p0 + A sin(x)·d sweeps a segment of the line
    rng = np.random.default_rng(4)
    for h in range(4):
        xc = (h + 1) * math.pi
        sign = 1.0 if h % 2 == 0 else -1.0
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        A = float(rng.uniform(0.5, 8))
        rel = rng.uniform(-12, 12, (300, 3))  # point − p0
        x1 = h * math.pi + rng.uniform(0, math.pi, 300)
        xk = np.minimum(x1 + rng.uniform(0, 3, 300), xc)
        g = _capsule_gap(np.sum(rel * rel, axis=1), rel @ (sign * d), A, x1, xk, xc)
        xs = x1[:, None] + (xk - x1)[:, None] * np.linspace(0, 1, 2001)[None, :]
        cen = (A * np.sin(xs))[..., None] * d  # (n, T, 3)
        brute = np.linalg.norm(rel[:, None, :] - cen, axis=2).min(axis=1)
        assert np.all(g <= brute + 1e-9)
        assert np.allclose(g, brute, atol=1e-3)


def test_gaps_are_the_exact_worst_case_over_the_window():
    rng = np.random.default_rng(1)
    k = 4
    dirs = rng.normal(size=(k, 3))
    mo = ObstacleMotion.make(rng.uniform(-10, 10, (k, 3)), rng.uniform(0, 8, k), rng.uniform(20, 60, k), dirs,
                             37.0, 1.0)
    pts = rng.uniform(-15, 15, (200, 3))
    lo = 37.0 + rng.uniform(0, 40, 200)
    hi = lo + rng.uniform(0, 8, 200)
    req = rng.uniform(1, 5, k)
    g = mo.gaps(pts, lo, hi, req)
    # brute force over dense times
    ts = lo[:, None] + (hi - lo)[:, None] * np.linspace(0, 1, 2001)[None, :]  # (n, T)
    w = mo.omega
    s = mo.amplitude * np.sin(w * ts[..., None])  # (n, T, K)
    before = ts[..., None] <= mo.t_cross
    cen = mo.p0 + np.where(before[..., None], s[..., None] * mo.direction, 0.0)
    brute = (np.linalg.norm(pts[:, None, None, :] - cen, axis=3) - req - np.where(before, 0, np.abs(s))).min(axis=1)
    assert np.all(g <= brute + 1e-9)
    assert np.allclose(g, brute, atol=0.02)


def _moving_problem(seed):
    """random_problem with random eq. 23 motions (A ≤ 8 mm, T = 50 s) as known at a random time."""
    prob = random_problem(seed)
    rng = np.random.default_rng(1000 + seed)
    k = prob.obstacle_centers.shape[0]
    t_now = float(rng.uniform(0, 60))
    amp = rng.uniform(0, 8, k)
    dirs = rng.normal(size=(k, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    mo = ObstacleMotion.make(prob.obstacle_centers, amp, np.full(k, 50.0), dirs, t_now, 1.0)
    centers = mo.current_centers()
    return prob.with_environment(obstacles_mm=centers, motion=mo)


@pytest.mark.parametrize("seed", range(12))
def test_planners_with_motion_return_only_checker_accepted_trajectories(seed):
    prob = _moving_problem(seed)
    prm = PlannerParams(trees_static=20)
    res = plan_static(prob, prm, np.random.default_rng(seed))
    found = 0
    for tr in res.trajectories:
        if tr.valid:
            found += 1
            rep = check_trajectory(tr, prob, prm)
            assert rep.ok, rep.violations
    prev = res.best_trajectory
    if prev is not None:
        st = StartState.from_segment(prev.segments[0], min(3.0, prev.segments[0].length))
        mo = prob.motion
        mo2 = ObstacleMotion.make(mo.p0, mo.amplitude, mo.period, mo.direction, mo.t_now + 3.0, 1.0)
        p2 = prob.with_environment(obstacles_mm=mo2.current_centers(), start=st, motion=mo2)
        r2 = plan_intraop(p2, prm, np.random.default_rng(seed), prev)
        for tr in r2.trajectories:
            if tr.valid:
                rep = check_trajectory(tr, p2, prm)
                assert rep.ok, rep.violations


def test_paper_scenario_with_motion_plans_and_checks():
    sc = load("paper")
    rng = np.random.default_rng(0)
    env = environment_from_scenario(sc, 1, rng)
    solved = 0
    for t_now in (0.0, 20.0, 30.0):
        mo = motion_from_environment(env, t_now, sc.needle.speed)
        prob = problem_from_scenario(sc, 1, obstacles_mm=env.obstacle_positions(t_now)).with_environment(motion=mo)
        res = plan_static(prob, PRM, np.random.default_rng(1), trees=40)
        for tr in res.trajectories:
            if tr.valid:
                assert check_trajectory(tr, prob, PRM).ok
        solved += res.best_trajectory is not None
    assert solved >= 1


def test_motion_from_environment_uses_only_the_current_direction():
    sc = load("paper")
    env = environment_from_scenario(sc, 1, np.random.default_rng(3))
    mp = env.obstacles
    for t_now in (0.0, 10.0, 24.99, 25.0, 42.0, 77.7):
        mo = motion_from_environment(env, t_now, 1.0)
        h = (2 * t_now / mp.period).astype(int)
        assert np.allclose(mo.direction, mp.directions[np.arange(len(mp.p0)), h])
        assert np.allclose(mo.current_centers(), env.obstacle_positions(t_now), atol=1e-9)
        # exact within the current half period
        t_in = 0.5 * (t_now + float(mo.t_cross.min()))
        assert np.allclose(mo.at(t_in), env.obstacle_positions(t_in), atol=1e-9)
        # later directions are never read: scrambling them changes nothing
        dirs = mp.directions.copy()
        dirs[:, h.max() + 1:] = np.array([0.0, 0.0, 1.0])
        env2 = Environment(type(mp)(mp.p0, mp.amplitude, mp.period, dirs), env.obstacle_radius, env.target,
                           env.target_tolerance)
        assert np.allclose(motion_from_environment(env2, t_now, 1.0).direction, mo.direction)


def test_validation_errors():
    with pytest.raises(ValueError):
        ObstacleMotion.make(np.zeros((2, 3)), [1.0], [50.0, 50.0], np.ones((2, 3)), 0.0, 1.0)
    with pytest.raises(ValueError):
        ObstacleMotion.make(np.zeros((1, 3)), [1.0], [50.0], np.ones((1, 3)), 0.0, 0.0)
    mo = ObstacleMotion.make(np.zeros((2, 3)), [1.0, 1.0], [50.0, 50.0], np.ones((2, 3)), 0.0, 1.0)
    with pytest.raises(ValueError):
        make_problem(StartState.make(np.zeros(3), X), GOAL).with_environment(motion=mo)


@pytest.mark.parametrize("horizon", [math.inf, 20.0])
@pytest.mark.parametrize("seed", range(6))
def test_time_aware_motion_check_matches_the_gaps_of_every_sample(seed, horizon):
    # Validator.motion with a motion model (the compiled kernel, which tests only the obstacles and
    # samples within reach): None iff some sample's worst-case gap (the NumPy ``gaps``) is negative
    # (given the exact geometric checks pass), else the min sample distance to the centres now;
    # a finite horizon checks the samples beyond it against the centres now
    from ccs_mj.planning.validity import Validator

    prob = _moving_problem(seed)
    if prob.obstacle_centers.shape[0] == 0:
        pytest.skip("no obstacles")
    prob = dataclasses.replace(prob, motion=dataclasses.replace(prob.motion, horizon_s=horizon))
    val = Validator(prob, PRM)
    mo = prob.motion
    p = prob.start.position
    seen = {True: 0, False: 0}
    for arc, s, pts in _feasible_arcs_from_start(prob, np.random.default_rng(seed)):
        lo, hi = mo.windows(float(p[0]) - val.x0, s)
        blocked = bool(np.any(mo.gaps(pts, lo, hi, val.pad_req) < 0.0))
        got = val.motion(*arc)
        assert (got is None) == blocked
        seen[blocked] += 1
        if got is not None:
            d = np.sqrt(np.sum((pts[:, None, :] - prob.obstacle_centers[None]) ** 2, axis=2)).min()
            if d < PRM.proximity_mm:  # exact where f_C needs it (only nearby obstacles are measured)
                assert math.isclose(got, d, rel_tol=1e-9)
            else:
                assert got >= PRM.proximity_mm
    assert seen[True] + seen[False] > 10


def _feasible_arcs_from_start(prob, rng, count=150):
    """Random arcs from ``prob``'s start state that pass every check but obstacle clearance: yields
    (the arguments of Validator.motion, arc lengths s (m,) ≤ sample spacing apart, their points (m,3))."""
    from ccs_mj.planning.geometry import steer
    from ccs_mj.planning.validity import Validator

    geometry_only = dataclasses.replace(prob, obstacle_centers=np.zeros((0, 3)), obstacle_radii=np.zeros(0),
                                        motion=None)
    static = Validator(geometry_only, PRM)  # angles, curvature, workspace only
    p, t = prob.start.position, prob.start.tangent
    for _ in range(count):
        q = np.array([rng.uniform(20, prob.goal[0]), *rng.uniform(-30, 30, 2)])
        arc = steer(p.tolist(), t.tolist(), q.tolist())
        if arc is None:
            continue
        rho, phi, L, td, n, _b, _tq = arc
        n = np.array(n)
        if static.motion(p, t, n, rho, phi, L, td) is None:
            continue
        s = np.linspace(0.0, L, max(2, int(math.ceil(L / PRM.sample_spacing_mm)) + 1))
        pts = p + (np.sin(rho * s) / rho)[:, None] * t + ((1 - np.cos(rho * s)) / rho)[:, None] * n
        yield (p, t, n, rho, phi, L, td), s, pts


def test_an_unknown_direction_is_checked_as_the_envelope_from_now():
    """A zero direction (not yet estimated from images) has no known part: the gap over any window is
    the envelope's, |P − p0| − A·max|sin ωτ| − required, and never larger than with a known direction."""
    rng = np.random.default_rng(3)
    p0, amp, per, t_now = np.array([[10.0, 2.0, -1.0]]), np.array([6.0]), np.array([40.0]), 7.0
    unknown = ObstacleMotion.make(p0, amp, per, np.zeros((1, 3)), t_now, 1.0)
    assert float(unknown.t_cross[0]) <= t_now and np.allclose(unknown.current_centers(), p0)
    pts = p0 + rng.uniform(-12.0, 12.0, (200, 3))
    lo = t_now + rng.uniform(0.0, 30.0, 200)
    hi = lo + rng.uniform(0.0, 15.0, 200)
    req = np.array([2.5])
    g = unknown.gaps(pts, lo, hi, req)[:, 0]
    taus = np.linspace(0.0, 1.0, 2001)
    w = 2 * np.pi / per[0]
    smax = np.array([np.abs(np.sin(w * (a + taus * (b - a)))).max() for a, b in zip(lo, hi, strict=True)])
    assert np.allclose(g, np.linalg.norm(pts - p0, axis=1) - amp[0] * smax - req[0], atol=1e-3)
    for d in rng.normal(size=(5, 3)):
        known = ObstacleMotion.make(p0, amp, per, d[None], t_now, 1.0)
        assert np.all(g <= known.gaps(pts, lo, hi, req)[:, 0] + 1e-9)
