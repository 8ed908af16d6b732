"""Estimating the motion of obstacles and target from images (paper eq. 23, seen through imaging).

Units: mm, s; world frame W. Each point m (an obstacle centre or the target) moves as

    P_m(t) = p0_m + sin(ω_m t) · v_{m,h},    ω_m = 2π / T_m,   h = ⌊2 t / T_m⌋,

with v_{m,h} = A_m d_{m,h}: a new direction d in every half period h (see :mod:`ccs_mj.world.environment`).
The robot is assumed to know the period T_m and the phase (a surrogate signal, e.g. the respiratory
cycle, gives them; the model's phase is zero at t = 0); it does **not** know p0, A or any direction.
From noisy image samples z_i = P_m(t_i) + n_i, n_i ~ N(0, σ² I), the least-squares estimate of
(p0, v_h for every h seen) is closed-form: with per half period h the sums n, S1 = Σ s, S2 = Σ s²,
Z = Σ z, SZ = Σ s z (s = sin ω t_i), eliminating v_h gives

    c = N − Σ_h S1_h² / S2_h,     p0 = (Σ Z − Σ_h (S1_h / S2_h) SZ_h) / c,     v_h = (SZ_h − S1_h p0) / S2_h,

with covariances σ²/c · I for p0 and ≈ (σ²/S2_h + (S1_h/S2_h)² σ²/c) · I for v_h (per axis).
c only grows with data, so the p0 bound never widens. A half period just begun has S2 ≈ 0 (sin ≈ 0
near its crossing): a weak prior v_h ~ N(0, (``amplitude_prior_mm``)² I), i.e. S2 + λ with
λ = σ²/A_prior², keeps v_h finite there and changes nothing once the half period has data. The
amplitude is the S2-weighted mean of |v_h| over the half periods seen; its bound adds ``k_sigma``
standard errors. The direction in
force now is *known* only when the current half period's v_h is determined to ``direction_sigma_mm``;
until then a planner must assume any direction (the envelope |A sin ωt| about p0).
Only sums are kept: O(1) per sample, whatever the warm-up's length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OscillationEstimate:
    """The estimate at ``t`` [s] of M points: see the module docstring for the model."""

    t: float
    p0: np.ndarray  # (M, 3) centres of oscillation [mm]
    v_now: np.ndarray  # (M, 3) amplitude vector of the current half period (zero when none is seen) [mm]
    direction_known: np.ndarray  # (M,) bool: v_now is determined to direction_sigma_mm
    amplitude: np.ndarray  # (M,) [mm]
    amplitude_bound: np.ndarray  # (M,) amplitude + k_sigma standard errors [mm]
    p0_sigma: np.ndarray  # (M,) 1σ per axis of p0 [mm] (inf before any information)
    v_sigma: np.ndarray  # (M,) 1σ per axis of v_now [mm]
    sin_now: np.ndarray  # (M,) sin(ω t)
    samples: int  # images used

    def positions(self) -> np.ndarray:
        """The points (M, 3) at ``t`` [mm]: p0 + sin(ωt) v_now (unbiased, whether or not the direction is known)."""
        return self.p0 + self.sin_now[:, None] * self.v_now


class OscillationEstimator:
    """Least-squares estimate of eq. 23 motion for M points of known ``period`` (M,) [s] from
    images with noise ``sigma_mm`` (1σ per axis)."""

    def __init__(self, period: np.ndarray, sigma_mm: float, *, k_sigma: float = 3.0,
                 direction_sigma_mm: float = 0.1, amplitude_prior_mm: float = 20.0) -> None:
        self.period = np.asarray(period, float).reshape(-1)
        if np.any(~np.isfinite(self.period)) or np.any(self.period <= 0):
            raise ValueError("periods must be finite and > 0")
        self.omega = 2.0 * math.pi / self.period
        # a perfect imager still gets a floor, so that every covariance stays finite
        self.sigma = max(float(sigma_mm), 1e-6)
        self.lam = (max(self.sigma, 1e-3) / amplitude_prior_mm) ** 2  # the prior on v_h, as a pseudo-S2
        self.k_sigma, self.direction_sigma = k_sigma, direction_sigma_mm
        m = len(self.period)
        self.n = 0
        self.z_sum = np.zeros((m, 3))
        self.count = np.zeros(m)
        self._halves: list[dict[int, np.ndarray]] = [{} for _ in range(m)]  # h -> [n, S1, S2, SZ(3)]
        self._fitted: _Fit | None = None

    def add(self, t: float, z: np.ndarray) -> None:
        """One image taken at ``t`` [s] of the M points ``z`` (M, 3) [mm]."""
        z = np.asarray(z, float).reshape(-1, 3)
        s = np.sin(self.omega * t)
        hs = np.floor(2.0 * t / self.period).astype(int)
        self.n += 1
        self.count += 1.0
        self.z_sum += z
        for m, (h, sm) in enumerate(zip(hs.tolist(), s.tolist(), strict=True)):
            acc = self._halves[m].get(h)
            if acc is None:
                acc = self._halves[m][h] = np.zeros(6)
            acc[0] += 1.0
            acc[1] += sm
            acc[2] += sm * sm
            acc[3:] += sm * z[m]

    def _fit(self) -> _Fit:
        """The least-squares fit of the images so far (refitted only when an image was added)."""
        if self._fitted is not None and self._fitted.n == self.n:
            return self._fitted
        m = len(self.period)
        p0 = np.zeros((m, 3))
        amp = np.zeros(m)
        amp_bound = np.zeros(m)
        p0_sig = np.full(m, math.inf)
        per_half: list[dict[int, tuple[np.ndarray, float]]] = [{} for _ in range(m)]
        sig2 = self.sigma ** 2
        for i in range(m):
            halves = self._halves[i]
            c = self.count[i]
            num = self.z_sum[i].copy()
            lam = self.lam
            for acc in halves.values():
                c -= acc[1] * acc[1] / (acc[2] + lam)
                num -= (acc[1] / (acc[2] + lam)) * acc[3:]
            if self.count[i] == 0:
                continue
            if c <= 1e-12 * self.count[i]:  # nothing pins p0 yet: the mean of the images, no bound
                p0[i] = self.z_sum[i] / self.count[i]
                continue
            p0[i] = num / c
            var_p0 = sig2 / c
            p0_sig[i] = math.sqrt(var_p0)
            w_sum = a_sum = 0.0
            for h, acc in halves.items():
                s2 = acc[2] + lam
                v = (acc[3:] - acc[1] * p0[i]) / s2
                a_sum += acc[2] * math.sqrt(v.dot(v))  # np.linalg.norm(v) of a 3-vector, bit for bit
                w_sum += acc[2]
                per_half[i][h] = (v, math.sqrt(sig2 / s2 + (acc[1] / s2) ** 2 * var_p0))
            if w_sum > 1e-12:
                amp[i] = a_sum / w_sum
                amp_bound[i] = amp[i] + self.k_sigma * math.sqrt(sig2 / w_sum + var_p0)
        self._fitted = _Fit(self.n, p0, amp, amp_bound, p0_sig, per_half)
        return self._fitted

    def estimate(self, t: float) -> OscillationEstimate:
        """The estimate at ``t`` [s] (the current half period is ⌊2t/T⌋).

        The fit depends only on the images (:meth:`_fit`, redone when one is added); ``t`` picks the
        current half period's amplitude vector and its uncertainty from it.
        """
        fit = self._fit()
        m = len(self.period)
        v_now = np.zeros((m, 3))
        known = np.zeros(m, bool)
        v_sig = np.full(m, math.inf)
        h_now = np.floor(2.0 * t / self.period).astype(int).tolist()
        for i in range(m):
            now = fit.halves[i].get(h_now[i])
            if now is None:
                continue
            v_now[i], v_sig[i] = now
            known[i] = v_sig[i] <= self.direction_sigma and bool(np.any(v_now[i] != 0.0))
        return OscillationEstimate(float(t), fit.p0.copy(), v_now, known, fit.amplitude.copy(),
                                   fit.amplitude_bound.copy(), fit.p0_sigma.copy(), v_sig,
                                   np.sin(self.omega * t), self.n)


@dataclass(frozen=True)
class _Fit:
    """What :meth:`OscillationEstimator.estimate` needs from the images, whatever ``t``: per point p0,
    amplitude, its bound and p0's 1σ, and per half period h seen its v_h and 1σ."""

    n: int  # images fitted
    p0: np.ndarray
    amplitude: np.ndarray
    amplitude_bound: np.ndarray
    p0_sigma: np.ndarray
    halves: list[dict[int, tuple[np.ndarray, float]]]
