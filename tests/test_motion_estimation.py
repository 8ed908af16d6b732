"""Obstacles and target seen through imaging: the eq. 23 least-squares estimator, the history before the
run, the observed world model, and a closed-loop run that plans on the estimate only."""

import math

import numpy as np
import pytest

from ccs_mj.app.assembly import closed_loop_tracker, environment_from_scenario, observed_world
from ccs_mj.scenario.schema import load
from ccs_mj.sensing.motion_estimation import OscillationEstimator
from ccs_mj.sensing.sensing import Imager, SensingParams
from ccs_mj.world.environment import Motion, MovingPoints, random_direction

ESTIMATED = {"sensing.obstacle_motion": "estimated", "sensing.obstacle_noise_mm": 0.3,
             "sensing.obstacle_rate_hz": 10.0, "sensing.obstacle_latency_ms": 100.0}


class _Truth:
    """Eq. 23 points with a fresh direction per half period (any time, negative included)."""

    def __init__(self, p0, amp, period, rng):
        self.p0, self.amp, self.period, self.rng, self.dirs = np.asarray(p0, float), amp, period, rng, {}

    def __call__(self, t):
        out = []
        for m in range(len(self.p0)):
            h = math.floor(2 * t / self.period[m])
            if (m, h) not in self.dirs:
                self.dirs[(m, h)] = random_direction(self.rng)
            out.append(self.p0[m] + self.amp[m] * math.sin(2 * math.pi * t / self.period[m]) * self.dirs[(m, h)])
        return np.array(out)


P0 = np.array([[50.0, 2.0, -1.0], [185.0, 0.0, 0.0]])
AMP, PER = np.array([8.0, 5.0]), np.array([50.0, 600.0])


def test_noise_free_images_give_the_motion_exactly():
    truth = _Truth(P0, AMP, PER, np.random.default_rng(0))
    est = OscillationEstimator(PER, 0.0)
    for t in np.arange(-60.0, 12.0, 0.1):
        est.add(t, truth(t))
    e = est.estimate(12.0)
    assert np.allclose(e.p0, P0, atol=1e-6)
    assert np.allclose(e.positions(), truth(12.0), atol=1e-6)
    assert np.allclose(e.amplitude, AMP, atol=1e-5)
    assert e.direction_known[0]  # 12 s into the obstacle's half period
    assert np.allclose(e.v_now[0], AMP[0] * truth.dirs[(0, 0)], atol=1e-5)


def test_p0_error_matches_its_covariance():
    """Normalised estimation error squared of p0 over seeded trials: mean 3 (χ²₃) within its bounds."""
    rng = np.random.default_rng(1)
    nees = []
    for _ in range(150):
        truth = _Truth(P0, AMP, PER, rng)
        est = OscillationEstimator(PER, 0.3)
        for t in np.arange(-50.0, 5.0, 0.2):
            est.add(t, truth(t) + 0.3 * rng.standard_normal((2, 3)))
        e = est.estimate(5.0)
        nees.append((((e.p0 - P0) / e.p0_sigma[:, None]) ** 2).sum(axis=1))
    mean = np.mean(nees, axis=0)
    # the mean of 150 χ²₃ draws has sd sqrt(6/150) = 0.2: ±3.5 sd
    assert np.all(np.abs(mean - 3.0) < 0.7), mean
    est = OscillationEstimator(PER, 0.3)
    assert not np.isfinite(est.estimate(0.0).p0_sigma).any()  # nothing seen: no bound


def test_a_new_half_period_has_no_known_direction_until_it_is_determined():
    truth = _Truth(P0[:1], AMP[:1], PER[:1], np.random.default_rng(2))
    est = OscillationEstimator(PER[:1], 0.3)
    for t in np.arange(-50.0, 0.05, 0.1):
        est.add(t, truth(t))
    e = est.estimate(0.05)
    assert not e.direction_known[0] and np.isfinite(e.positions()).all()
    assert np.linalg.norm(e.positions()[0] - truth(0.05)[0]) < 0.5


def test_imager_delivers_late_noisy_frames_at_its_rate():
    p = SensingParams.from_dict({"obstacle_noise_mm": 0.3, "obstacle_rate_hz": 10.0, "obstacle_latency_ms": 100.0})
    im = Imager(p, np.random.default_rng(0))
    got = []
    for t in np.arange(0.0, 2.0, 0.01):
        got += [(t, f) for f in im.observe(t, np.zeros((2, 3)))]
    taken = np.array([f.t_taken for _, f in got])
    assert np.allclose(np.diff(taken), 0.1, atol=0.011) and len(got) == 19
    assert all(t + 1e-9 >= f.t_taken + 0.1 for t, f in got)
    z = np.array([f.centres for _, f in got])
    assert 0.15 < z.std() < 0.45


def test_before_start_continues_the_law_without_touching_the_run():
    rng = np.random.default_rng(4)
    mp = MovingPoints.create(P0, [Motion(a, T) for a, T in zip(AMP, PER, strict=True)], 100.0, rng)
    dirs = mp.directions.copy()
    t = -np.linspace(1e-6, 700.0, 500)
    past = mp.before_start(t, np.random.default_rng(5))
    assert np.array_equal(mp.directions, dirs)
    assert np.allclose(past[0], P0, atol=1e-4)  # continuous at t = 0
    assert np.all(np.linalg.norm(past - P0[None], axis=2) <= AMP[None] + 1e-9)
    with pytest.raises(ValueError):
        mp.before_start(np.array([0.0]), rng)


def test_the_plan_depends_on_the_images_not_on_the_truth():
    """Given the same images, another truth (other directions) gives the same preoperative plan."""
    sc = load("paper").with_overrides(ESTIMATED)
    env_a = environment_from_scenario(sc, 1, np.random.default_rng(0))
    env_b = environment_from_scenario(sc, 1, np.random.default_rng(99))
    world = observed_world(sc, env_a, np.random.default_rng(7))
    ta = closed_loop_tracker(sc, 1, "preop", env_a, np.random.default_rng(3), world)
    tb = closed_loop_tracker(sc, 1, "preop", env_b, np.random.default_rng(3), world)
    ja, jb = ta.plan.best_trajectory.to_json(), tb.plan.best_trajectory.to_json()
    assert ja == jb
    # and the world's estimate is near the truth it was imaged from, with a bound that covers it
    e = world.estimate(0.0)
    err = np.linalg.norm(e.p0[:-1] - env_a.obstacles.p0, axis=1)
    assert np.all(err < world.inflation(0.0)) and np.all(err < 0.3)


def test_no_image_before_the_insertion_is_a_clear_error():
    from ccs_mj.core.errors import UserError

    sc = load("paper").with_overrides({**ESTIMATED, "sensing.warmup_s": 0.0})
    env = environment_from_scenario(sc, 1, np.random.default_rng(0))
    with pytest.raises(UserError, match="warmup_s"):
        observed_world(sc, env, np.random.default_rng(0))


def test_a_short_estimated_run_logs_what_the_robot_saw():
    from ccs_mj.app.runner import run

    sc = load("paper").with_overrides({**ESTIMATED, "sim.max_time": 20.0})
    res = run(sc, 1, 0, "intraop")
    log = res.log
    err = np.linalg.norm(log["obstacles_observed"] - log["obstacles"], axis=2)
    assert 0.0 < np.median(err) < 0.3  # not the truth, but near it
    assert np.linalg.norm(log["target_observed"] - log["target"], axis=1).max() < 1.0
    assert res.summary["sensing"]["obstacle_motion"] == "estimated" and not res.summary["collided"]
