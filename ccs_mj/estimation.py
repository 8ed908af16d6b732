"""Tip state estimation: an extended Kalman filter on eq. 6, driven by the measured joints and updated by
delayed tracker samples (replaying the buffered inputs from each sample's time).

Units: mm, s, rad. State x = (x, y, z, β, γ) of the tip; the offsets (δ_in, δ_off) come from the
stylet encoders. Prediction over a tick: :func:`ccs_mj.kinematics.advance_tip` from the measured
joints j0 → j1 (inserted length Δs); Jacobian to first order in Δs (position rows
∂/∂(β, γ) of Δs·t(β, γ)); process noise ``q_pos_mm2_per_mm``·|Δs| on the position and
``q_ang_rad2_per_mm``·|Δs| on the angles (tissue inhomogeneity, an unknown k). Measurement: the
5 states with covariance diag(σ²) of :class:`~ccs_mj.sensing.SensingParams`.

With ``estimate_k`` the state is augmented with the steering coefficient k [mm⁻²] (the tissue's,
which the robot does not know): x = (x, y, z, β, γ, k), prior N(k_model, (``p0_k_rel``·k_model)²),
a slow random walk (``q_k_rel2_per_mm``), the k column of the Jacobian by a forward difference of
the same tip step; the planner and the controller are then given the estimate.

A sample taken at t_s arrives later: the filter returns to its stored state at t_s, applies the
update, and replays the stored joint increments to now, so a late sample gives exactly the estimate
the same sample would have given on time. An innovation far outside the filter's covariance (a
disturbance moved the tip, which the robot does not otherwise know) inflates the covariance by the
innovation before the update, so the estimate re-acquires the tip within a few samples.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ccs_mj.kinematics import advance_tip


@dataclass(frozen=True)
class FilterParams:
    q_pos_mm2_per_mm: float = 1e-4  # position process noise per mm of insertion [mm²/mm]
    q_ang_rad2_per_mm: float = 1e-6  # angle process noise per mm of insertion [rad²/mm]
    p0_pos_mm2: float = 1e-4  # initial variance: the entry point is known
    p0_ang_rad2: float = 1e-6
    history_s: float = 2.0  # how far back a late sample may reach [s]
    reacquire_nis: float = 50.0  # an innovation this unlikely (χ²₅ ≫ 99.9 %: 20.5) inflates the covariance
    p0_k_rel: float = 0.3  # with estimate_k: 1σ of the prior on k, relative to the model's k
    q_k_rel2_per_mm: float = 1e-8  # with estimate_k: k's random walk per mm of insertion, relative²
    sigma_floor: float = 1e-6  # a perfect sensor's σ [mm, rad] when k is estimated (keeps S invertible)


def _jacobian(x: np.ndarray, ds: float) -> np.ndarray:
    """∂ advance / ∂ (x, y, z, β, γ) to first order in the inserted length ``ds``."""
    beta, gamma = x[3], x[4]
    cb, sb, cg, sg = math.cos(beta), math.sin(beta), math.cos(gamma), math.sin(gamma)
    F = np.eye(5)
    F[0, 3], F[1, 3], F[2, 3] = -cg * sb * ds, -sg * sb * ds, -cb * ds
    F[0, 4], F[1, 4] = -sg * cb * ds, cg * cb * ds
    return F


class TipEKF:
    """The estimator; ``predict`` every tick with the measured joints, ``update`` with (late) samples."""

    def __init__(self, x0: np.ndarray, k: float, sigma: np.ndarray, params: FilterParams = FilterParams(),
                 estimate_k: bool = False) -> None:
        self.k, self.p, self.estimate_k = k, params, estimate_k
        floor = params.sigma_floor if estimate_k else 1e-12
        self.R = np.diag(np.maximum(np.asarray(sigma, float), floor) ** 2)
        self.x = np.asarray(x0, float)[:5].copy()
        self.P = np.diag([params.p0_pos_mm2] * 3 + [params.p0_ang_rad2] * 2)
        if estimate_k:
            self.x = np.append(self.x, k)
            self.P = np.diag([*np.diag(self.P), (params.p0_k_rel * k) ** 2])
        self.n = len(self.x)
        self.offsets = np.zeros(2)
        # (t, x, P, offsets, j0, j1) after each tick's prediction, for replaying late samples
        self._hist: deque[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = deque()
        self.nis: list[float] = []  # normalised innovation squared of each update

    def _advance(self, x: np.ndarray, P: np.ndarray, j0: np.ndarray, j1: np.ndarray) -> tuple:
        q = np.concatenate([x[:5], [0.0, 0.0]])
        k = float(x[5]) if self.estimate_k else self.k
        q1 = advance_tip(q, j0, j1, k)
        ds = abs(float(j1[0] - j0[0]))
        F5 = _jacobian(x[:5], float(j1[0] - j0[0]))
        q_diag = [self.p.q_pos_mm2_per_mm * ds] * 3 + [self.p.q_ang_rad2_per_mm * ds] * 2
        if not self.estimate_k:
            return q1[:5], F5 @ P @ F5.T + np.diag(q_diag), q1[5:]
        h = 1e-6 * k
        F = np.eye(6)
        F[:5, :5] = F5
        F[:5, 5] = (advance_tip(q, j0, j1, k + h)[:5] - q1[:5]) / h
        Q = np.diag([*q_diag, self.p.q_k_rel2_per_mm * ds * self.k * self.k])
        return np.append(q1[:5], k), F @ P @ F.T + Q, q1[5:]

    def predict(self, t: float, j0: np.ndarray, j1: np.ndarray) -> None:
        """The tip moved with the joints from ``j0`` to ``j1`` during the tick ending at ``t``."""
        self.x, self.P, self.offsets = self._advance(self.x, self.P, j0, j1)
        self._hist.append((t, self.x.copy(), self.P.copy(), self.offsets.copy(), np.array(j0), np.array(j1)))
        while self._hist and self._hist[0][0] < t - self.p.history_s:
            self._hist.popleft()

    def _correct(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        y = z - x[:5]  # H = [I₅ 0]: the tracker measures the first five states
        S = P[:5, :5] + self.R
        nis = float(y @ np.linalg.solve(S, y))
        if nis > self.p.reacquire_nis:  # far outside what the filter expects (e.g. a disturbance): re-acquire
            P = P.copy()
            P[:5, :5] += np.diag(y * y)
            S = P[:5, :5] + self.R
        K = np.linalg.solve(S, P[:5, :]).T  # P Hᵀ S⁻¹ (S symmetric)
        I_KH = np.eye(self.n)
        I_KH[:, :5] -= K
        x = x + K @ y
        if self.estimate_k:  # k stays physical whatever one sample says
            x[5] = min(max(x[5], 0.2 * self.k), 5.0 * self.k)
        return x, I_KH @ P @ I_KH.T + K @ self.R @ K.T, nis

    def update(self, t_taken: float, z: np.ndarray) -> None:
        """Apply a sample taken at ``t_taken`` (≤ now): correct there, replay the joint increments since."""
        idx = None
        for i in range(len(self._hist) - 1, -1, -1):
            if self._hist[i][0] <= t_taken + 1e-9:
                idx = i
                break
        if idx is None:  # older than the history (or before the first tick): apply now
            self.x, self.P, nis = self._correct(self.x, self.P, z)
            self.nis.append(nis)
            return
        _, x, P, off, _, _ = self._hist[idx]
        x, P, nis = self._correct(x, P, z)
        self.nis.append(nis)
        self._hist[idx] = (self._hist[idx][0], x.copy(), P.copy(), off, self._hist[idx][4], self._hist[idx][5])
        for i in range(idx + 1, len(self._hist)):
            t_i, _, _, _, j0, j1 = self._hist[i]
            x, P, off = self._advance(x, P, j0, j1)
            self._hist[i] = (t_i, x.copy(), P.copy(), off.copy(), j0, j1)
        self.x, self.P = x, P

    def state(self) -> np.ndarray:
        """The estimated tip state q = (x, y, z, β, γ, δ_in, δ_off)."""
        return np.concatenate([self.x[:5], self.offsets])

    @property
    def k_estimate(self) -> float | None:
        """The estimated steering coefficient [mm⁻²] (None unless ``estimate_k``)."""
        return float(self.x[5]) if self.estimate_k else None
