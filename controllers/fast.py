"""Scalar fast path of the chained-form tracking law for one control tick.

Numerically the same law as :func:`ccs_mj.controllers.chained.control` fed by
:meth:`ccs_mj.controllers.reference.ArcReference.at_time` and
:func:`ccs_mj.controllers.chained.desired_from_derivatives` (tested to round-off in
``tests/test_fast.py``), written with :mod:`math` on Python floats: NumPy's per-call
overhead on 3- and 7-vectors dominates a 100 Hz loop, this path is ~10x cheaper.

Units: mm, s, rad; vectors in the world frame W.
"""

from __future__ import annotations

import bisect
import math

from ccs_mj.controllers.chained import ChainedGains, control_components, desired_components
from ccs_mj.controllers.reference import ArcReference


class ArcSampler:
    """Pure-Python (p, p', p'', p''') of an :class:`ArcReference` at arc length σ."""

    def __init__(self, ref: ArcReference) -> None:
        self.starts = ref.starts.tolist()
        self.tangents = ref.tangents.tolist()
        self.normals = ref.normals.tolist()
        self.kappa = ref.curvatures.tolist()
        self.sigma = ref.sigma_starts.tolist()
        self.total = float(ref.total_length)
        end_p = ref.end_point
        end_t = ref.end_tangent
        self.end_p = [float(v) for v in end_p]
        self.end_t = [float(v) for v in end_t]

    def sample(self, sigma: float) -> tuple[list[float], list[float], list[float], list[float]]:
        if sigma > self.total:
            past = sigma - self.total
            return ([self.end_p[j] + past * self.end_t[j] for j in range(3)], list(self.end_t), [0.0] * 3, [0.0] * 3)
        if sigma < 0.0:
            t0 = self.tangents[0]
            return ([self.starts[0][j] + sigma * t0[j] for j in range(3)], list(t0), [0.0] * 3, [0.0] * 3)
        i = min(bisect.bisect_right(self.sigma, sigma) - 1, len(self.kappa) - 1)
        s = sigma - self.sigma[i]
        kap = self.kappa[i]
        p0, t0, n0 = self.starts[i], self.tangents[i], self.normals[i]
        a = kap * s
        ca, sa = math.cos(a), math.sin(a)
        if kap > 0.0:
            c1 = sa / kap
            c2 = 2.0 * math.sin(0.5 * a) ** 2 / kap
        else:
            c1, c2 = s, 0.0
        p = [p0[j] + c1 * t0[j] + c2 * n0[j] for j in range(3)]
        t = [ca * t0[j] + sa * n0[j] for j in range(3)]
        n = [-sa * t0[j] + ca * n0[j] for j in range(3)]
        return p, t, [kap * n[j] for j in range(3)], [-kap * kap * t[j] for j in range(3)]


def track(q: list[float] | tuple, sampler: ArcSampler, t: float, t0: float, v_d: float, gains: ChainedGains,
          k: float) -> tuple[tuple[float, float, float], list[float]]:
    """One tick of the law on floats: returns v = (v_x, ω_y, ω_z) and the desired point p_d (mm).

    ``q`` = [x, y, z, β, γ, δ_in, δ_off]; the reference is at σ = v_d (t − t0) ("arc" timing).
    """
    p, d1, d2, d3 = sampler.sample(v_d * (t - t0))
    # time derivatives at constant path speed v_d
    v2, v3 = v_d**2, v_d**3
    xi_d, u_d = desired_components(p, [v_d * a for a in d1], [v2 * a for a in d2], [v3 * a for a in d3])
    return control_components(*(float(v) for v in q), xi_d, u_d, gains, k), p
