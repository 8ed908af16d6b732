"""Limits that hold whoever sends the input: the joint boundary, memory bounded by what a run reaches,
hostile run logs and scenario files, and Gym actions of the wrong shape.

CLI cases go through ``ccs_mj.cli.main`` as in ``tests/test_malformed.py``: exit status 2, the file or
argument and the key named, no traceback.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ccs_mj.cli import main
from ccs_mj.robot.plant import JointLimits, ReferenceLimiter, robot_joint_limits

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

RUNAWAY = '''
import numpy as np
from ccs_mj.cosim import Command


class Runaway:
    """Commands the slides a finite, absurd reference: 1e300 mm, at 1e300 mm/s."""

    def __init__(self, ctx):
        pass

    def command(self, tick):
        return Command(np.array([1e300, 1e300, 0.0]), np.array([1e300, 0.0, 0.0]))
'''


def _scene_without_controller(folder: Path, max_time: float) -> Path:
    text = (EXAMPLES / "pid_lateral.toml").read_text()
    head, _, tail = text.partition("[controller]")
    tail = tail.split("[sim]", 1)[1]
    path = folder / "scene.toml"
    path.write_text(f"{head}[sim]\nmax_time = {max_time}\n" + tail.replace("max_time = 150.0", ""))
    return path


def _assert_references_within_limits(refs: np.ndarray, dt: float) -> None:
    lim = robot_joint_limits()
    assert lim.cannula_mm[0] <= refs[:, 0].min() and refs[:, 0].max() <= lim.cannula_mm[1]
    assert lim.stylet_mm[0] <= refs[:, 1].min() and refs[:, 1].max() <= lim.stylet_mm[1]
    steps = np.abs(np.diff(refs[:, :2], axis=0)) / dt
    assert steps[:, 0].max() <= lim.cannula_rate_mm_s * (1 + 1e-9)
    assert steps[:, 1].max() <= lim.stylet_rate_mm_s * (1 + 1e-9)


def _assert_moves_at_the_rate_limit(joints: np.ndarray, dt: float, joint: int, rate: float) -> None:
    """The joint's speed over every 0.1 s stays within 5 % of the rate limit (the PD servo overshoots a
    step from rest to the full rate by a few per cent for a few ticks: the peak stays within 15 %)."""
    w = int(round(0.1 / dt))
    mean = np.abs(joints[w:, joint] - joints[:-w, joint]) / (w * dt)
    peak = np.abs(np.diff(joints[:, joint])) / dt
    assert mean.max() <= 1.05 * rate, mean.max()
    assert peak.max() <= 1.15 * rate, peak.max()


def test_a_plugin_commanding_1e300_moves_at_the_rate_limit_and_stays_in_range(tmp_path, capsys):
    (tmp_path / "runaway.py").write_text(RUNAWAY)
    out = tmp_path / "out"
    rc = main(["run", "--scenario", str(_scene_without_controller(tmp_path, 2.0)), "--controller-class",
               f"{tmp_path / 'runaway.py'}:Runaway", "--case", "preop", "--no-video", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    log = dict(np.load(out / "log.npz"))
    summary = json.loads((out / "summary.json").read_text())
    dt = summary["control_dt"]
    lim = robot_joint_limits()
    _assert_references_within_limits(log["joints_ref"], dt)
    _assert_moves_at_the_rate_limit(log["joints"], dt, 0, lim.cannula_rate_mm_s)
    assert log["joints"][-1, 0] > 0.5 * lim.cannula_rate_mm_s * log["t"][-1]  # it did move, at about the limit
    assert summary["joint_limits"]["slewed_ticks"] > 0 and summary["joint_limits"]["clamped_ticks"] > 0


def test_gym_joint_refs_at_the_top_of_the_action_space_move_at_the_rate_limits():
    pytest.importorskip("gymnasium")
    from ccs_mj.gym import NeedleSteeringEnv

    env = NeedleSteeringEnv(action_mode="joint_refs", max_time=1.0, disturbances=False)
    env.reset(seed=0)
    a = env.action_space.high.copy()
    a[2] = 0.0  # θ [rad] has no bound
    joints = [env.tick.joints.copy()]
    for _ in range(60):
        _, _, term, trunc, _ = env.step(a)
        joints.append(env.tick.joints.copy())
        if term or trunc:
            break
    env.close()
    j = np.array(joints)
    lim = env.limits
    _assert_moves_at_the_rate_limit(j, env._dt, 0, lim.cannula_rate_mm_s)
    assert j[:, 0].max() > 0.3  # it moved
    refs = env.result.log["joints_ref"] if env.result is not None else env.cosim.run.log()["joints_ref"]
    _assert_references_within_limits(refs, env._dt)


def test_references_within_the_limits_pass_the_boundary_as_the_same_objects():
    lim = robot_joint_limits()
    dt = 0.01
    b = ReferenceLimiter(lim, dt, [0.0, 0.0, 0.0])
    q, qd = np.array([0.0, 0.0, 0.3]), np.array([lim.cannula_rate_mm_s, lim.stylet_rate_mm_s, 50.0])
    for _ in range(5):
        out = b.apply(q, qd)
        assert out[0] is q and out[1] is qd
        q, qd = q + qd * dt, qd.copy()
    assert b.report() == {"slewed_ticks": 0, "clamped_ticks": 0}


def test_a_jump_becomes_a_ramp_at_the_rate_limit_and_the_range_clamps_it():
    lim = JointLimits((0.0, 210.0), (0.0, 8.0), 10.0, 25.0, 2.0)  # a rotation rate limit too
    b = ReferenceLimiter(lim, 0.01, [0.0, 0.0, 0.0])
    q, qd = b.apply(np.array([1e300, -5.0, 7.0 + 4 * math.pi]), np.zeros(3))
    assert q.tolist() == [0.0, 0.0, 0.0]
    assert qd.tolist() == pytest.approx([10.0, 0.0, 2.0])
    q, qd = b.apply(np.array([1e300, -5.0, 7.0]), np.zeros(3))
    assert q.tolist() == pytest.approx([0.1, 0.0, 0.02]) and qd.tolist() == pytest.approx([10.0, 0.0, 2.0])
    assert b.report() == {"slewed_ticks": 2, "clamped_ticks": 2}
    with pytest.raises(ValueError, match="cannula_translation"):
        b.apply(np.array([math.nan, 0.0, 0.0]), np.zeros(3))
