"""The one unit boundary of the project.

MuJoCo runs in SI (m, kg, s, N, rad). The needle model, the planners and the
controllers run in millimetres and seconds like the paper. Conversions between the
two happen only in :mod:`ccs_mj.robot.plant` (the MuJoCo adapter), through these helpers.
"""

from __future__ import annotations

import numpy as np

MM_PER_M = 1000.0
M_PER_MM = 1.0e-3


def mm_to_m(x_mm: float | np.ndarray) -> float | np.ndarray:
    """Millimetres to metres."""
    return np.asarray(x_mm) * M_PER_MM if isinstance(x_mm, np.ndarray) else x_mm * M_PER_MM


def m_to_mm(x_m: float | np.ndarray) -> float | np.ndarray:
    """Metres to millimetres."""
    return np.asarray(x_m) * MM_PER_M if isinstance(x_m, np.ndarray) else x_m * MM_PER_M
