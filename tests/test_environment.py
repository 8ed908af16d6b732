"""Dynamic environment (eq. 23) and disturbances."""

import math

import numpy as np
import pytest

from ccs_mj.app.assembly import environment_from_scenario
from ccs_mj.scenario import schema as S
from ccs_mj.scenario.schema import Disturbance, Motion
from ccs_mj.world.environment import Disturbances, MovingPoints, random_direction


def test_motion_follows_eq23_and_is_continuous():
    rng = np.random.default_rng(3)
    mp = MovingPoints.create(np.zeros((2, 3)), [Motion(8.0, 50.0), Motion(5.0, 600.0)], 200.0, rng)
    t = np.linspace(0, 200, 20001)
    pos = np.array([mp.at(ti) for ti in t])
    # amplitude: distance from P0 is |A sin(2 pi t / T)|
    np.testing.assert_allclose(np.linalg.norm(pos[:, 0], axis=1), 8 * np.abs(np.sin(np.pi * t / 25)), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(pos[:, 1], axis=1), 5 * np.abs(np.sin(np.pi * t / 300)), atol=1e-9)
    # continuity across the redraws at every zero crossing (max speed * dt bound)
    step = np.linalg.norm(np.diff(pos, axis=0), axis=2).max(axis=0)
    assert step[0] <= 8 * np.pi / 25 * 0.01 * 1.01
    # the direction really changes between half periods
    d0 = mp.at(10.0)[0] / np.linalg.norm(mp.at(10.0)[0])
    d1 = mp.at(35.0)[0] / np.linalg.norm(mp.at(35.0)[0])
    assert abs(d0 @ d1) < 0.999


def test_same_seed_same_environment():
    sc = S.load("paper")
    a = environment_from_scenario(sc, 1, np.random.default_rng(7))
    b = environment_from_scenario(sc, 1, np.random.default_rng(7))
    c = environment_from_scenario(sc, 1, np.random.default_rng(8))
    np.testing.assert_array_equal(a.obstacle_positions(33.3), b.obstacle_positions(33.3))
    assert not np.allclose(a.obstacle_positions(33.3), c.obstacle_positions(33.3))
    s = environment_from_scenario(sc, 2, np.random.default_rng(7), static=True)
    np.testing.assert_array_equal(s.target_position(100.0), sc.targets[1].position)


def test_random_direction_is_unit():
    rng = np.random.default_rng(0)
    v = np.array([random_direction(rng) for _ in range(2000)])
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0)
    assert abs(v.mean(axis=0)).max() < 0.05  # roughly uniform


def test_disturbance_fires_once_per_depth_normal_to_tangent():
    d = Disturbances(Disturbance((61.0, 122.0), 3.0), np.random.default_rng(1))
    t = np.array([math.cos(0.2), 0.0, -math.sin(0.2)])
    assert d.offset(60.9, t) is None
    off = d.offset(61.0, t)
    assert np.linalg.norm(off) == pytest.approx(3.0) and abs(off @ t) < 1e-12
    assert d.offset(80.0, t) is None
    assert d.offset(130.0, t) is not None
    assert d.offset(185.0, t) is None and len(d.applied) == 2
