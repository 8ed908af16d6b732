"""What the planner is told about the world: the environment (truth) adapted to the planning layer.

The planning layer never sees :class:`~ccs_mj.environment.Environment`; this module builds the
:class:`~ccs_mj.planning.motion.ObstacleMotion` a planner call gets. Units: mm, s.
"""

from __future__ import annotations

import numpy as np

from ccs_mj.environment import Environment
from ccs_mj.planning.motion import ObstacleMotion


def motion_from_environment(env: Environment, t_now: float, speed: float, **timing: float) -> ObstacleMotion:
    """The obstacle motion of ``env`` as known at ``t_now``: amplitudes, periods, centres of
    oscillation and the direction in force now, ``env.obstacles.directions[i, ⌊2 t_now/T_i⌋]``
    (never a later one). ``timing``: ``stretch``, ``slack_s``, ``horizon_s`` (see module)."""
    mp = env.obstacles
    k = len(mp.p0)
    if k:
        h = np.minimum((2.0 * t_now / mp.period).astype(int), mp.directions.shape[1] - 1)
        d = mp.directions[np.arange(k), h]
    else:
        d = np.zeros((0, 3))
    return ObstacleMotion.make(mp.p0, mp.amplitude, mp.period, d, t_now, speed, **timing)
