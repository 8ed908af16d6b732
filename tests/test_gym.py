"""The Gymnasium environment (``ccs_mj.app.gym``): API conformance, determinism, equivalence with ``ccs-mj run``.

Skipped without gymnasium (the ``gym`` extra), except the test that the import says how to install it.
"""

from __future__ import annotations

import copy
import math
import subprocess
import sys
import warnings

import numpy as np
import pytest

from ccs_mj.core.errors import ScenarioError, UserError
from ccs_mj.scenario import schema as S


def test_without_gymnasium_the_import_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib

    monkeypatch.setitem(sys.modules, "gymnasium", None)  # "import gymnasium" raises ImportError
    monkeypatch.delitem(sys.modules, "ccs_mj.app.gym", raising=False)
    with pytest.raises(UserError, match=r"pip install 'ccs-mj\[gym\]'"):
        importlib.import_module("ccs_mj.app.gym")


def test_import_ccs_mj_does_not_import_gymnasium() -> None:
    code = ("import sys, ccs_mj, ccs_mj.app.runner, ccs_mj.sim.cosim; ccs_mj.run; "
            "assert 'gymnasium' not in sys.modules, 'gymnasium imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


gymnasium = pytest.importorskip("gymnasium")

from ccs_mj.app.gym import ENV_ID, OBS_FIELDS, OBSTACLE_FIELDS, NeedleSteeringEnv  # noqa: E402


def _rollout(env: NeedleSteeringEnv, seed: int, n: int, action_seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    out, rew = [obs], []
    for _ in range(n):
        a = 0.2 * rng.uniform(env.action_space.low, env.action_space.high)
        obs, r, term, trunc, _ = env.step(a)
        out.append(obs)
        rew.append(r)
        if term or trunc:
            break
    return np.array(out), np.array(rew)


def test_check_env_passes() -> None:
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(ENV_ID, max_time=2.0)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")  # the observation space is unbounded
        warnings.filterwarnings("ignore", message=".*normalized space.*")  # physical units (docs/gym.md)
        check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (len(OBS_FIELDS) + 3 * len(OBSTACLE_FIELDS),)


def test_action_bounds_are_the_models_rate_limits() -> None:
    from ccs_mj.robot.plant import robot_joint_limits

    lim = robot_joint_limits()
    env = NeedleSteeringEnv()
    dt = S.load("paper").sim.control_dt
    np.testing.assert_array_equal(env.action_space.high, [lim.stylet_rate_mm_s, math.pi / dt])
    np.testing.assert_array_equal(env.action_space.low, [-lim.stylet_rate_mm_s, -math.pi / dt])
    ins = NeedleSteeringEnv(insertion_action=True)
    np.testing.assert_array_equal(ins.action_space.low[:1], [0.0])
    np.testing.assert_array_equal(ins.action_space.high[:1], [lim.cannula_rate_mm_s])
    assert math.isinf(lim.rotation_rate_rad_s)  # the shipped model has no rotation rate limit


@pytest.mark.parametrize("scenario", ["paper", "paper-sensed"])
def test_same_seed_same_rollout(scenario: str) -> None:
    a, b = NeedleSteeringEnv(scenario), NeedleSteeringEnv(scenario)
    obs_a, rew_a = _rollout(a, 7, 300)
    obs_b, rew_b = _rollout(b, 7, 300)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)
    again, _ = _rollout(a, 7, 300)  # the same env, reset with the same seed
    np.testing.assert_array_equal(again, obs_a)
    other, _ = _rollout(a, 8, 300)  # another seed: other obstacle motion directions (and sensor noise)
    assert not np.array_equal(other[-1], obs_a[-1])
    if scenario == "paper-sensed":  # the observation is the Kalman estimate, not the truth
        tip_true = a.cosim.run.q[:3]
        assert 0 < np.linalg.norm(a.tick.tip[:3] - tip_true) < 2.0


def test_observation_layout() -> None:
    env = NeedleSteeringEnv(static=True, n_obstacles=2)
    obs, _ = env.reset(seed=0)
    sc = env.scenario
    tgt = np.array(sc.target(1).position)
    np.testing.assert_allclose(obs[7:10], tgt)  # target - tip, tip at the entry (origin)
    slots = obs[len(OBS_FIELDS):].reshape(2, len(OBSTACLE_FIELDS))
    centres = np.array([o.center for o in sc.obstacles])
    radii = np.array([o.radius for o in sc.obstacles])
    gap = np.linalg.norm(centres, axis=1) - radii
    near = np.argsort(gap)[:2]
    np.testing.assert_allclose(slots[:, :3], centres[near])
    np.testing.assert_allclose(slots[:, 3], radii[near])
    np.testing.assert_array_equal(slots[:, 4], 1.0)
    padded = NeedleSteeringEnv(static=True, n_obstacles=8).reset(seed=0)[0]
    pad = padded[len(OBS_FIELDS):].reshape(8, len(OBSTACLE_FIELDS))
    assert np.all(pad[5:] == 0.0) and np.all(pad[:5, 4] == 1.0)  # the paper has 5 obstacles


def _short_paper() -> S.Scenario:
    raw = copy.deepcopy(S.load("paper").raw)
    raw["planner"]["trees_static"] = 30
    return S.from_dict(raw, source="test_gym", name="paper-30-trees")


def test_scripted_chained_tracker_matches_ccs_mj_run() -> None:
    """The project's planner + chained-form tracker as a policy (privileged: the env's scenario,
    environment and planner stream) reaches the target error of ``ccs-mj run`` for the same seed."""
    from ccs_mj.app.assembly import closed_loop_tracker
    from ccs_mj.app.runner import run

    sc = _short_paper()
    ref = run(sc, 1, 0, "intraop").summary
    env = NeedleSteeringEnv(sc, 1, insertion_action=True)
    env.reset(seed=0)
    tracker = closed_loop_tracker(env.scenario, 1, "intraop", env.environment, env.planner_rng)
    terms: dict[str, float] = {}
    while True:
        cmd = tracker.command(env.tick)
        _, _, term, trunc, info = env.step(cmd.qd_ref)
        for k, v in info["reward_terms"].items():
            terms[k] = terms.get(k, 0.0) + v
        if term or trunc:
            break
    assert term and info["stop_reason"] == "target_depth" == ref["stop_reason"]
    s = info["summary"]
    assert abs(s["target_error_mm"] - ref["target_error_mm"]) < 0.05
    assert abs(info["target_error_mm"] - ref["target_error_mm"]) < 0.05
    assert not info["collided"] and terms["collision"] == 0.0
    # progress adds up to the distance gained: from 185 mm (entry to target at t = 0) to the final error
    assert terms["progress"] == pytest.approx(185.0 - info["target_error_mm"], abs=1e-9)  # telescopes
    assert terms["target_error"] == pytest.approx(-info["target_error_mm"])
    assert terms["stylet_rotation"] < 0.0


def test_joint_refs_action_reproduces_an_open_loop_run_exactly() -> None:
    from ccs_mj.app.runner import run_commander
    from ccs_mj.commanders.open_loop import OpenLoopProgram, ProgramStep

    sc = S.load("paper").with_overrides({"sim.max_time": 15.0})
    prog = OpenLoopProgram((ProgramStep(math.inf, 3.0, 60.0),), sc.needle.speed, 100.0)
    ref = run_commander(sc, 1, prog, np.random.default_rng(0), static=True, disturbances=False).summary
    env = NeedleSteeringEnv(sc, action_mode="joint_refs", static=True, disturbances=False)
    env.reset(seed=0)
    prog = OpenLoopProgram((ProgramStep(math.inf, 3.0, 60.0),), sc.needle.speed, 100.0)
    while True:
        cmd = prog.command(env.tick)
        _, _, term, trunc, info = env.step(np.concatenate([cmd.q_ref, cmd.qd_ref]))
        if term or trunc:
            break
    assert trunc and not term and info["stop_reason"] == "max_time" == ref["stop_reason"]
    assert info["summary"]["tip_final"] == ref["tip_final"]  # bit-identical: the same loop, the same commands


def test_collision_terminates() -> None:
    """Straight insertion (zero rates) in the static paper scene: the obstacles block every straight line."""
    env = NeedleSteeringEnv(static=True, disturbances=False)
    env.reset(seed=0)
    n = 0
    while True:
        _, r, term, trunc, info = env.step(np.zeros(2))
        n += 1
        if term or trunc:
            break
    assert term and not trunc and info["stop_reason"] == "collision" and info["collided"]
    c = info["summary"]["collision"]
    assert info["summary"]["outcome"] == "collided" and c["obstacle"] == 0 and c["part"] == "tip"
    ob = env.scenario.obstacles[0]
    # the tip met obstacle 0's surface (the straight line x axis, the needle radius): at x = cx − √(r² − y² − z²)
    cx, cy, cz = ob.center
    x_hit = cx - math.sqrt((ob.radius + 0.5 * env.scenario.needle.diameter) ** 2 - cy ** 2 - cz ** 2)
    assert abs(env.cosim.run.q[0] - x_hit) < 0.02
    assert info["reward_terms"]["collision"] == -env.weights.collision
    assert info["reward_terms"]["clearance"] <= -1.0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))


def test_truncated_on_time() -> None:
    env = NeedleSteeringEnv(max_time=0.5)
    env.reset(seed=0)
    steps, term, trunc = 0, False, False
    while not (term or trunc) and steps < 1000:
        _, _, term, trunc, info = env.step(np.zeros(2))
        steps += 1
    assert trunc and not term and steps == 50 and info["stop_reason"] == "max_time"  # 0.5 s of 10 ms ticks
    assert info["reward_terms"]["target_error"] == pytest.approx(-info["target_error_mm"])


def test_suite_scene_is_the_generated_file(tmp_path) -> None:
    from ccs_mj.scenario import suite
    paths = suite.generate("medium", 3, 5, tmp_path)
    want = S.load(paths[2])
    env = NeedleSteeringEnv()
    env.reset(seed=0, options={"suite": "medium", "scene": 2, "suite_seed": 5})
    assert env.scenario.obstacles == want.obstacles and env.scenario.targets == want.targets
    env.reset(seed=1, options={"suite": "hard", "scene": None})  # a scene drawn from the episode's seed
    first = env.scenario.obstacles
    env.reset(seed=1, options={"suite": "hard", "scene": None})
    assert env.scenario.obstacles == first and env.scenario.disturbance.depths == (61.0, 122.0)
    env.reset(seed=0, options={"scenario": str(paths[0])})
    assert env.scenario.obstacles == S.load(paths[0]).obstacles


def test_bad_options_are_user_errors() -> None:
    env = NeedleSteeringEnv()
    with pytest.raises(UserError, match="did you mean 'target'"):
        env.reset(options={"targte": 2})
    with pytest.raises(ScenarioError, match="target 4 does not exist"):
        env.reset(options={"target": 4})
    with pytest.raises(UserError, match="unknown suite level"):
        env.reset(options={"suite": "medum"})
    with pytest.raises(UserError, match="action_mode"):
        NeedleSteeringEnv(action_mode="curvature")
    with pytest.raises(UserError, match="reward_weights"):
        NeedleSteeringEnv(reward_weights={"progres": 1.0})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0]))


@pytest.mark.render
def test_rgb_array_render() -> None:
    env = NeedleSteeringEnv(render_mode="rgb_array", render_width=320, render_height=240)
    env.reset(seed=0)
    first = env.render()
    for _ in range(200):
        env.step(np.array([5.0, 0.0]))
    frame = env.render()
    env.close()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 50  # not blank
    assert first.shape == frame.shape and not np.array_equal(first, frame)  # the robot moved
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*(infinity|normalized space).*")
        check_env(gymnasium.make(ENV_ID, render_mode="rgb_array", render_width=160, render_height=120,
                                 max_time=1.0).unwrapped)


def test_bench_env_row(tmp_path) -> None:
    import json

    from ccs_mj.cli.entry import main

    assert main(["bench", "--quick", "--only", "env", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "bench.json").read_text())["rows"]
    assert [r["name"].split(" (")[0] for r in rows] == ["env steps/s"]
    assert rows[0]["unit"] == "steps/s" and rows[0]["value"] > 0 and rows[0]["target"] == ">= 5000"
