"""The joint PD law realised inside ``mj_step`` (SI units): MuJoCo side of :mod:`ccs_mj.controllers.pd`.

Every actuator is a position servo with an integrator activation (see the law and its
derivation in :mod:`ccs_mj.controllers.pd`); :func:`apply_gains` writes the gains into the
compiled model and :func:`set_reference` the per-tick reference into ``data.act``/``data.ctrl``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ccs_mj.controllers.pd import JOINT_NAMES, PDGains


def actuator_ids(model: mujoco.MjModel) -> np.ndarray:
    """Actuator ids in ``JOINT_NAMES`` order (actuators are named like their joints)."""
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in JOINT_NAMES]
    missing = [n for n, i in zip(JOINT_NAMES, ids, strict=True) if i < 0]
    if missing:
        raise ValueError(f"model has no actuator named {missing}")
    return np.array(ids, dtype=np.intp)


def force_limits(model: mujoco.MjModel, act_ids: np.ndarray | None = None) -> np.ndarray:
    """Symmetric force limit of each actuator (upper end of ``forcerange``), ``JOINT_NAMES`` order."""
    ids = actuator_ids(model) if act_ids is None else act_ids
    return model.actuator_forcerange[ids, 1].copy()


def apply_gains(model: mujoco.MjModel, gains: PDGains, act_ids: np.ndarray | None = None) -> None:
    """Write ``gainprm[0] = Kp`` and ``biasprm[:3] = [0, -Kp, -Kd]`` into the compiled model.

    Also checks that the actuators are integrator-activated affine servos (as in
    ``models/ccs_robot.xml``), since the fast path relies on it.
    """
    ids = actuator_ids(model) if act_ids is None else act_ids
    integ = int(mujoco.mjtDyn.mjDYN_INTEGRATOR)
    affine = int(mujoco.mjtBias.mjBIAS_AFFINE)
    for n, i in zip(JOINT_NAMES, ids, strict=True):
        if model.actuator_dyntype[i] != integ or model.actuator_biastype[i] != affine:
            raise ValueError(f"actuator {n!r} must have dyntype='integrator' and biastype='affine'")
        if model.actuator_actlimited[i]:
            raise ValueError(f"actuator {n!r} must have actlimited='false'")
    model.actuator_gainprm[ids, 0] = gains.kp
    model.actuator_biasprm[ids, 0] = 0.0
    model.actuator_biasprm[ids, 1] = -gains.kp
    model.actuator_biasprm[ids, 2] = -gains.kd


def set_reference(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    q_ref_si,
    qd_ref_si,
    gains: PDGains,
    act_ids: np.ndarray | None = None,
    act_adr: np.ndarray | None = None,
) -> None:
    """Set the servo reference for the next control tick (SI, ``JOINT_NAMES`` order).

    ``q_ref_si`` is the reference at the current time, ``qd_ref_si`` its (constant) rate
    over the tick.  Writes ``data.act = q_ref + (Kd/Kp) qd_ref`` and ``data.ctrl = qd_ref``.
    The rotation reference is used as given: unwrap it first (:func:`unwrap_near`).
    ``act_ids`` / ``act_adr`` (actuator ids and ``model.actuator_actadr[act_ids]``) may be
    passed precomputed to save the name look-ups.
    """
    if act_ids is None:
        act_ids = actuator_ids(model)
    if act_adr is None:
        act_adr = model.actuator_actadr[act_ids]
    qd = np.asarray(qd_ref_si, dtype=float)
    data.act[act_adr] = np.asarray(q_ref_si, dtype=float) + gains.kd_over_kp * qd
    data.ctrl[act_ids] = qd
