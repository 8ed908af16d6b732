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

from ccs_mj.controllers.chained import ChainedGains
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
    """One tick of the law: returns v = (v_x, ω_y, ω_z) and the desired point p_d (mm).

    ``q`` = [x, y, z, β, γ, δ_in, δ_off]; the reference is at σ = v_d (t − t0) ("arc" timing).
    """
    p, d1, d2, d3 = sampler.sample(v_d * (t - t0))
    # time derivatives at constant path speed v_d
    x1, x2, x3 = v_d * d1[0], v_d**2 * d2[0], v_d**3 * d3[0]

    def chain(j: int) -> tuple[float, float, float]:
        w1, w2, w3 = v_d * d1[j], v_d**2 * d2[j], v_d**3 * d3[j]
        cr = x1 * w2 - x2 * w1
        return cr / x1**3, w1 / x1, (x1 * w3 - x3 * w1) / x1**3 - 3.0 * x2 * cr / x1**4

    yd2, yd3, ud2 = chain(1)
    zd2, zd3, ud3 = chain(2)
    ud1 = x1
    x, y, z, beta, gamma, d_in, d_off = (float(v) for v in q)
    cb, sb, cg, sg = math.cos(beta), math.sin(beta), math.cos(gamma), math.sin(gamma)
    tb, tg = sb / cb, sg / cg
    xi2 = k * d_off / (cg**3 * cb)
    xi5 = -k / (cg**2 * cb) * (d_in / cb**2 + d_off * tb * tg)
    xi6 = -tb / cg
    e1, e2, e3, e4 = p[0] - x, yd2 - xi2, yd3 - tg, p[1] - y
    e5, e6, e7 = zd2 - xi5, zd3 - xi6, p[2] - z
    V = ud1
    g = gains
    if g.normalised:
        eu1 = V * g.k1 * e1
        eu2 = V * (g.k2 * e2 + g.k3 * e3 + g.k4 * e4)
        eu3 = V * (g.k5 * e5 + g.k6 * e6 + g.k7 * e7)
    else:
        eu1 = g.k1 * e1
        eu2 = g.k2 * e2 + g.k3 * V * e3 + g.k4 * V * V * e4
        eu3 = g.k5 * e5 + g.k6 * V * e6 + g.k7 * V * V * e7
    u1, u2, u3 = ud1 + eu1, ud2 + eu2, ud3 + eu3
    n11 = 1.0 / (cg * cb)
    n21 = -k * (3.0 * d_in**2 * tb + 3.0 * d_in * d_off * tg + d_off**2 * sb * cb) / (cb * cg)
    n22 = -sb * cb**2 * sg * cg**2 / k
    n23 = -(cb**3) * cg**2 / k
    n31 = -k * d_off * (d_in * tb + 3.0 * d_off * tg) / (cb * cg)
    n32 = cb * cg**3 / k
    return (n11 * u1, n21 * u1 + n22 * u2 + n23 * u3, n31 * u1 + n32 * u2), p
