"""PD joint controller: reference law, in-mj_step servo equivalence, step responses, gains."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from ccs_mj.controllers import pd
from ccs_mj.controllers.pd import JOINT_NAMES, JointGains, PDGains, pd_force, unwrap_near

from ccs_mj.robot import servo
from ccs_mj.robot.plant import build_model, scene_path


def _scene():
    return mujoco.MjModel.from_xml_path(scene_path())


def _m_eff(model) -> np.ndarray:
    """Diagonal of the joint-space inertia at home: subtree mass (inertia about x) + armature."""
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, M)
    dofs = [model.jnt_dofadr[model.joint(n).id] for n in JOINT_NAMES]
    return M[dofs, dofs]


# ---------------------------------------------------------------- names and pairing


def test_joints_actuators_sensors_named_and_paired():
    m = _scene()
    assert m.njnt == 3 and m.nu == 3 and m.na == 3 and m.nsensor == 6
    for n in JOINT_NAMES:
        j = m.joint(n).id
        a = m.actuator(n).id
        assert m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        assert m.actuator_trnid[a, 0] == j
        assert m.actuator_forcelimited[a]
        sp, sv = m.sensor(f"{n}_pos"), m.sensor(f"{n}_vel")
        assert sp.type[0] == mujoco.mjtSensor.mjSENS_JOINTPOS and sp.objid[0] == j
        assert sv.type[0] == mujoco.mjtSensor.mjSENS_JOINTVEL and sv.objid[0] == j
    names = {m.joint(i).name for i in range(m.njnt)} | {m.actuator(i).name for i in range(m.nu)}
    assert names == set(JOINT_NAMES)
    assert all(m.sensor(i).name for i in range(m.nsensor))
    np.testing.assert_allclose(servo.force_limits(m), [50.0, 20.0, 0.5])
    assert m.jnt_type[m.joint("stylet_rotation").id] == mujoco.mjtJoint.mjJNT_HINGE
    assert not m.jnt_limited[m.joint("stylet_rotation").id]
    np.testing.assert_allclose(m.jnt_range[m.joint("cannula_translation").id], [0.0, 0.21])
    np.testing.assert_allclose(m.jnt_range[m.joint("stylet_translation").id], [0.0, 0.008])


def test_default_gains_match_model_inertia():
    m_eff = _m_eff(_scene())
    np.testing.assert_allclose(m_eff, pd.M_EFF_DEFAULT, rtol=1e-9)
    g = PDGains()
    for i in range(3):
        assert g.joint(i).omega_n(m_eff[i]) == pytest.approx(60.0, rel=1e-3)
        assert g.joint(i).zeta(m_eff[i]) == pytest.approx(1.0, rel=1e-3)


# ---------------------------------------------------------------- reference law and helpers


def test_pd_force_vectorised_and_saturates():
    q = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 1.0]])
    tau = pd_force(q, 0.0, [0.001, 0.002, 0.5], [0.01, 0.0, 0.0], [100, 200, 1], [10, 20, 0.1], [50, 20, 0.5])
    np.testing.assert_allclose(tau[0], [100 * 0.001 + 10 * 0.01, 200 * 0.002, 0.5])
    np.testing.assert_allclose(tau[1], [100 * -0.009 + 0.1, 0.4, -0.5])
    assert pd_force(0.0, 0.0, 10.0, 0.0, 100.0, 1.0, 50.0) == 50.0


@pytest.mark.parametrize("now", [0.0, 3.0, -3.0, 100.0, -7.5])
@pytest.mark.parametrize("ref", [0.1, 3.1, -3.1, 12.0, -40.0])
def test_unwrap_near(ref, now):
    u = unwrap_near(ref, now)
    assert abs(u - now) <= math.pi + 1e-12
    k = (u - ref) / (2 * math.pi)
    assert abs(k - round(k)) < 1e-9
    np.testing.assert_allclose(unwrap_near(np.array([ref, ref]), np.array([now, now])), [u, u])


def test_gains_from_dict_roundtrip_and_errors():
    g = PDGains.from_dict({"cannula_translation": {"kp": 1000, "kd": 50}})
    assert g.cannula_translation == JointGains(1000.0, 50.0)
    assert g.stylet_rotation == PDGains().stylet_rotation
    assert PDGains.from_dict(PDGains().to_dict()) == PDGains()
    assert PDGains.from_dict({"stylet_rotation": {"kd": 0.5}}).stylet_rotation.kp == PDGains().stylet_rotation.kp
    bad = [
        ({"elbow": {"kp": 1, "kd": 1}}, "elbow"),
        ({"stylet_translation": {"kp": 1, "ki": 1}}, "ki"),
        ({"stylet_translation": {"kp": float("nan")}}, "kp"),
        ({"stylet_translation": {"kd": float("inf")}}, "kd"),
        ({"stylet_rotation": {"kp": -1.0}}, "kp"),
        ({"stylet_rotation": {"kd": 0}}, "kd"),
        ({"stylet_rotation": {"kd": "soft"}}, "kd"),
        ({"stylet_rotation": 3.0}, "stylet_rotation"),
    ]
    for d, word in bad:
        with pytest.raises(ValueError, match=word):
            PDGains.from_dict(d)
    with pytest.raises(ValueError):
        JointGains(0.0, 1.0)


def test_apply_gains_writes_servo_parameters():
    m = _scene()
    g = PDGains.from_dict({"stylet_translation": {"kp": 123.0, "kd": 4.5}})
    servo.apply_gains(m, g)
    a = m.actuator("stylet_translation").id
    assert m.actuator_gainprm[a, 0] == 123.0
    np.testing.assert_array_equal(m.actuator_biasprm[a, :3], [0.0, -123.0, -4.5])


# ---------------------------------------------------------------- in-mj_step == Python loop


def _reference(t):
    """Smooth joint reference (SI) with a large step in the middle (saturates every joint)."""
    # reference rates inside the slides' rate limits (actuator ctrlrange: 0.01 and 0.025 m/s)
    q = np.array([0.02 + 0.008 * t, 0.004 + 0.002 * math.sin(3 * t), 2.0 * math.sin(1.5 * t)])
    qd = np.array([0.008, 0.006 * math.cos(3 * t), 3.0 * math.cos(1.5 * t)])
    if t >= 0.3:
        q = q + np.array([0.01, 0.003, 1.5])  # 139 N, 29 N, 1.4 N*m demanded: saturation
    return q, qd


@pytest.mark.parametrize("frictionless", [True, False])
def test_in_step_servo_equals_python_pd_loop(frictionless):
    gains = PDGains()
    fast = _scene()
    if frictionless:
        fast.dof_frictionloss[:] = 0.0
    servo.apply_gains(fast, gains)
    ref = _scene()
    if frictionless:
        ref.dof_frictionloss[:] = 0.0
    ref.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
    df, dr = mujoco.MjData(fast), mujoco.MjData(ref)
    h, n_sub, n_tick = fast.opt.timestep, 10, 60
    limit = servo.force_limits(fast)
    qa = fast.jnt_qposadr[[fast.joint(n).id for n in JOINT_NAMES]]
    saturated = np.zeros(3, dtype=bool)
    max_err = 0.0
    for k in range(n_tick):
        t0 = k * n_sub * h
        q_r, qd_r = _reference(t0)
        servo.set_reference(fast, df, q_r, qd_r, gains)
        mujoco.mj_step(fast, df, nstep=n_sub)
        for j in range(n_sub):
            tau = pd_force(dr.qpos[qa], dr.qvel[qa], q_r + qd_r * (j * h), qd_r, gains.kp, gains.kd, limit)
            saturated |= np.abs(tau) >= limit
            dr.qfrc_applied[qa] = tau
            mujoco.mj_step(ref, dr)
        max_err = max(max_err, np.max(np.abs(df.qpos - dr.qpos)), np.max(np.abs(df.qvel - dr.qvel)) * h)
        np.testing.assert_allclose(df.qpos, dr.qpos, rtol=0, atol=1e-9)
        np.testing.assert_allclose(df.qvel, dr.qvel, rtol=0, atol=1e-7)
    assert saturated.all(), "the reference must drive every joint into saturation"
    assert df.qpos[qa[0]] > 0.03  # the cannula really moved


# ---------------------------------------------------------------- step responses


def _step_response(joint: int, gains: PDGains, timestep: float, x0: float, dx: float, T: float):
    """Unloaded, frictionless, damping-free step of one joint; the others frozen by huge armature."""
    m = _scene()
    m.opt.timestep = timestep
    m.dof_frictionloss[:] = 0.0
    m.dof_damping[:] = 0.0
    m_eff = _m_eff(m)[joint]
    for i in range(3):
        if i != joint:
            m.dof_armature[m.jnt_dofadr[m.joint(JOINT_NAMES[i]).id]] = 1e9
    servo.apply_gains(m, gains)
    d = mujoco.MjData(m)
    qa = m.jnt_qposadr[[m.joint(n).id for n in JOINT_NAMES]]
    q0 = np.array([0.05, 0.003, 0.0])
    q0[joint] = x0
    d.qpos[qa] = q0
    ref = q0.copy()
    ref[joint] = x0 + dx
    servo.set_reference(m, d, ref, np.zeros(3), gains)
    n = int(round(T / timestep))
    x = np.empty(n + 1)
    x[0] = d.qpos[qa[joint]]
    for k in range(n):
        mujoco.mj_step(m, d)
        x[k + 1] = d.qpos[qa[joint]]
    t = np.arange(n + 1) * timestep
    return t, (x - x0) / dx, m_eff


def _overshoot_settling(t, y, band=0.02):
    outside = np.nonzero(np.abs(y - 1.0) > band)[0]
    ts = t[outside[-1] + 1] if outside.size else 0.0
    return y.max() - 1.0, ts


def _analytic(t, wn, z):
    wd = wn * math.sqrt(1 - z * z)
    return 1 - np.exp(-z * wn * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z) * np.sin(wd * t))


STEP = {0: (0.05, 0.001), 1: (0.003, 0.001), 2: (0.0, 0.2)}  # start, step (m, m, rad)


@pytest.mark.parametrize("joint", [0, 1, 2])
def test_step_response_underdamped_matches_second_order(joint):
    m_eff = _m_eff(_scene())[joint]
    wn, z = 50.0, 0.5
    g = PDGains(**{JOINT_NAMES[i]: PDGains().joint(i) for i in range(3)})
    g = PDGains(**{**{n: getattr(g, n) for n in JOINT_NAMES},
                   JOINT_NAMES[joint]: JointGains.from_second_order(m_eff, wn, z)})
    x0, dx = STEP[joint]
    # 1e-4 s resolves the continuous prediction (2 %); the shipped 1 ms Euler step within 5 %.
    for dt, tol in ((1e-4, 0.02), (1e-3, 0.05)):
        t, y, me = _step_response(joint, g, dt, x0, dx, 0.4)
        assert me == pytest.approx(m_eff)
        ya = _analytic(t, wn, z)
        os_sim, ts_sim = _overshoot_settling(t, y)
        os_an, ts_an = _overshoot_settling(t, ya)
        assert os_an == pytest.approx(math.exp(-math.pi * z / math.sqrt(1 - z * z)), rel=1e-3)
        assert os_sim == pytest.approx(os_an, rel=tol)
        assert ts_sim == pytest.approx(ts_an, rel=tol)
        if dt == 1e-4:
            assert np.max(np.abs(y - ya)) < 0.01


@pytest.mark.parametrize("joint", [0, 1, 2])
def test_step_response_default_gains_critically_damped(joint):
    m_eff = _m_eff(_scene())[joint]
    g = PDGains()
    wn, z = g.joint(joint).omega_n(m_eff), g.joint(joint).zeta(m_eff)
    x0, dx = STEP[joint]
    t, y, _ = _step_response(joint, g, 1e-3, x0, dx, 0.3)
    # critically damped (z = 1 within rounding): x(t) = 1 - (1 + wn t) exp(-wn t)
    assert z == pytest.approx(1.0, abs=1e-3)
    ya = 1 - (1 + wn * t) * np.exp(-wn * t)
    assert np.max(np.abs(y - ya)) < 0.03  # shipped 1 ms Euler step
    assert y.max() < 1.01  # no visible overshoot
    _, ts = _overshoot_settling(t, y)
    _, ts_an = _overshoot_settling(t, ya)
    assert ts == pytest.approx(ts_an, rel=0.05)


def test_build_model_applies_gains():
    g = PDGains.from_dict({"cannula_translation": {"kp": 5000.0, "kd": 100.0}})
    sim = build_model([], (100.0, 0.0, 0.0), 2.0, 1.0, g)
    a = sim.act_ids[0]
    assert sim.model.actuator_gainprm[a, 0] == 5000.0
    assert sim.model.actuator_biasprm[a, 2] == -100.0
