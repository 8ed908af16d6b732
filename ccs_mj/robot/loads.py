"""The needle--tissue load (:mod:`ccs_mj.needle.tissue`) written into MuJoCo's joint friction and damping."""

from __future__ import annotations

import weakref

import mujoco
import numpy as np

from ccs_mj.needle.tissue import TissueLoad

# Base (tissue-free) dof friction/damping of each model, recorded once.
_BASE: weakref.WeakKeyDictionary[mujoco.MjModel, tuple[np.ndarray, np.ndarray, np.ndarray]] = (
    weakref.WeakKeyDictionary()
)


def remember_base(model: mujoco.MjModel, dof_indices) -> tuple[np.ndarray, np.ndarray]:
    """Record the joints' own ``dof_frictionloss`` / ``dof_damping`` (call at build time).

    Returns copies ``(base_frictionloss[3], base_damping[3])``.
    """
    dofs = np.asarray(dof_indices, dtype=np.intp).copy()
    fl = model.dof_frictionloss[dofs].copy()
    dm = model.dof_damping[dofs].copy()
    _BASE[model] = (dofs, fl, dm)
    return fl.copy(), dm.copy()


def apply_tissue(
    model: mujoco.MjModel,
    load: TissueLoad,
    dof_indices,
    base_frictionloss=None,
    base_damping=None,
) -> None:
    """Write ``dof_frictionloss = base + load.frictionloss`` and the same for ``dof_damping``.

    ``dof_indices`` are the dofs of the three joints in ``JOINT_NAMES`` order.  The base
    values are taken from the arguments if given, else from :func:`remember_base`
    (``ccs_mj.robot.plant.build_model`` calls it); if neither, the current values are recorded
    as the base on this first call.
    """
    dofs = np.asarray(dof_indices, dtype=np.intp)
    if base_frictionloss is None or base_damping is None:
        rec = _BASE.get(model)
        if rec is None or not np.array_equal(rec[0], dofs):
            remember_base(model, dofs)
            rec = _BASE[model]
        fl0 = rec[1] if base_frictionloss is None else np.asarray(base_frictionloss, dtype=float)
        dm0 = rec[2] if base_damping is None else np.asarray(base_damping, dtype=float)
    else:
        fl0 = np.asarray(base_frictionloss, dtype=float)
        dm0 = np.asarray(base_damping, dtype=float)
    model.dof_frictionloss[dofs] = fl0 + load.frictionloss
    model.dof_damping[dofs] = dm0 + load.damping
