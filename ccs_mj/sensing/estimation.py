"""Tip state estimation: an extended Kalman filter on eq. 6, driven by the measured joints and updated by
delayed tracker samples (replaying the buffered inputs from each sample's time).

Units: mm, s, rad. State x = (x, y, z, β, γ) of the tip; the offsets (δ_in, δ_off) come from the
stylet encoders. Prediction over a tick: :func:`ccs_mj.needle.kinematics.advance_tip` from the measured
joints j0 → j1 (inserted length Δs); Jacobian to first order in Δs (position rows
∂/∂(β, γ) of Δs·t(β, γ)); process noise ``q_pos_mm2_per_mm``·|Δs| on the position and
``q_ang_rad2_per_mm``·|Δs| on the angles (tissue inhomogeneity, an unknown k). Measurement: the
5 states with covariance diag(σ²) of :class:`~ccs_mj.sensing.sensing.SensingParams`.

With ``estimate_k`` the state is augmented with the steering coefficient k [mm⁻²] (the tissue's,
which the robot does not know): x = (x, y, z, β, γ, k), prior N(k_model, (``p0_k_rel``·k_model)²),
a slow random walk (``q_k_rel2_per_mm``), the k column of the Jacobian by a forward difference of
the same tip step; the planner and the controller are then given the estimate.

A sample taken at t_s arrives later: the filter returns to its stored state at t_s, applies the
update, and replays the stored joint increments to now, so a late sample gives exactly the estimate
the same sample would have given on time.

**Tip jumps** (a disturbance moves the tip, which the robot does not otherwise know): a generalised
likelihood-ratio test on the position innovations y_i (3,) with covariances S_i (the position block
of P + R). For each candidate onset j among the last ``jump_window`` samples, the jump b is
estimated by weighted least squares from the innovations since j, and

    T_j = g_jᵀ A_j⁻¹ g_j,   A_j = Σ_{i≥j} S_i⁻¹,   g_j = Σ_{i≥j} S_i⁻¹ y_i,   b̂_j = A_j⁻¹ g_j,

is χ²₃ when nothing jumped (the innovations of a consistent filter are white with covariance S_i).
A jump is declared when max_j T_j > χ²₃ quantile at 1 − α/W (α = ``false_alarm`` per sample, W
the window: a Bonferroni bound, so the test fires on at most a fraction α of the samples of a
jump-free run). A 3 mm jump at 0.9 mm noise adds (3/0.9)² ≈ 11 to T per sample: seen after 1-7
samples at 40 Hz (0.03-0.18 mm of insertion at 1 mm/s; docs/sensing.md). **Re-acquisition**: the filter returns to
its state before the onset sample ĵ (the arg max), inflates the position covariance by |b̂|²·I
(a jump of the estimated size in an unknown direction), and re-applies every sample since, so the
estimate is at once the (weighted) mean of the post-jump samples and the angles keep what the
jump did not touch. The innovation window then starts afresh. ``jumps`` lists each detection.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from ccs_mj.needle.kinematics import advance_tip


@dataclass(frozen=True)
class FilterParams:
    q_pos_mm2_per_mm: float = 1e-4  # position process noise per mm of insertion [mm²/mm]
    q_ang_rad2_per_mm: float = 1e-6  # angle process noise per mm of insertion [rad²/mm]
    p0_pos_mm2: float = 1e-4  # initial variance: the entry point is known
    p0_ang_rad2: float = 1e-6
    history_s: float = 2.0  # how far back a late sample may reach [s]
    jump_window: int = 32  # candidate onsets of a tip jump: the last this many samples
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


@dataclass(frozen=True)
class TipJump:
    """A detected tip jump: when the test fired, the estimated onset (both the robot's time [s]),
    the estimated jump b̂ (3,) [mm, world frame] and the test statistic (χ²₃ under no jump)."""

    t_s: float
    onset_t_s: float
    jump_mm: np.ndarray
    statistic: float


def jump_threshold(false_alarm: float, window: int) -> float:
    """The GLR threshold: χ²₃ quantile at 1 − ``false_alarm`` / ``window`` (Bonferroni over the
    window's candidate onsets, so that a jump-free sample fires with probability ≤ ``false_alarm``)."""
    return float(chi2.isf(false_alarm / window, 3))


class TipEKF:
    """The estimator; ``predict`` every tick with the measured joints, ``update`` with (late) samples."""

    def __init__(self, x0: np.ndarray, k: float, sigma: np.ndarray, params: FilterParams = FilterParams(),
                 estimate_k: bool = False, jump_false_alarm: float = 1e-7) -> None:
        """``jump_false_alarm``: the tip-jump test's false-alarm probability per sample (0: no test;
        the default is :class:`~ccs_mj.sensing.sensing.SensingParams`'s)."""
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
        self.jump_false_alarm = jump_false_alarm
        self.jump_h = jump_threshold(jump_false_alarm, params.jump_window) if jump_false_alarm > 0 else math.inf
        # the last samples: (t_taken, z, prior x, prior P, S⁻¹ of the position innovation, S⁻¹ y)
        self._win: deque[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = deque(
            maxlen=params.jump_window)
        self.jumps: list[TipJump] = []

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
        K = np.linalg.solve(S, P[:5, :]).T  # P Hᵀ S⁻¹ (S symmetric)
        I_KH = np.eye(self.n)
        I_KH[:, :5] -= K
        x = x + K @ y
        if self.estimate_k:  # k stays physical whatever one sample says
            x[5] = min(max(x[5], 0.2 * self.k), 5.0 * self.k)
        return x, I_KH @ P @ I_KH.T + K @ self.R @ K.T, nis

    def _index(self, t_taken: float) -> int | None:
        """The history entry a sample taken at ``t_taken`` belongs to (None: older than the history)."""
        for i in range(len(self._hist) - 1, -1, -1):
            if self._hist[i][0] <= t_taken + 1e-9:
                return i
        return None

    def _set(self, i: int, x: np.ndarray, P: np.ndarray) -> None:
        h = self._hist[i]
        self._hist[i] = (h[0], x.copy(), P.copy(), h[3], h[4], h[5])

    def _replay(self, i0: int, i1: int, x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance (x, P) from history entry ``i0`` through the stored joint increments to entry ``i1``."""
        for i in range(i0 + 1, i1 + 1):
            t_i, _, _, _, j0, j1 = self._hist[i]
            x, P, off = self._advance(x, P, j0, j1)
            self._hist[i] = (t_i, x.copy(), P.copy(), off.copy(), j0, j1)
        return x, P

    def _jump_test(self) -> tuple[int, float, np.ndarray] | None:
        """The GLR test over the window: (onset index in the window, statistic, b̂) when it fires."""
        if len(self._win) == 0 or math.isinf(self.jump_h):
            return None
        A = np.cumsum(np.array([w[4] for w in reversed(self._win)]), axis=0)  # onsets newest → oldest
        g = np.cumsum(np.array([w[5] for w in reversed(self._win)]), axis=0)
        b = np.linalg.solve(A, g[..., None])[..., 0]
        T = np.einsum("ni,ni->n", g, b)
        j = int(np.argmax(T))
        if T[j] <= self.jump_h:
            return None
        return len(self._win) - 1 - j, float(T[j]), b[j]

    def _reacquire(self, onset: int, stat: float, b: np.ndarray) -> None:
        """Restart from the state before the window's sample ``onset`` with the position covariance
        inflated by |b̂|², and re-apply that sample and every later one."""
        samples = list(self._win)[onset:]
        self._win.clear()
        t_on, _, x, P, _, _ = samples[0]
        P = P.copy()
        P[:3, :3] += float(b @ b) * np.eye(3)
        prev = None
        for t_taken, z, *_ in samples:
            idx = self._index(t_taken)
            if prev is not None:
                x, P = self._replay(prev, idx, x, P)
            x, P, _ = self._correct(x, P, z)
            self._set(idx, x, P)
            prev = idx
        self.x, self.P = self._replay(prev, len(self._hist) - 1, x, P)
        self.jumps.append(TipJump(self._hist[-1][0], t_on, b.copy(), stat))

    def update(self, t_taken: float, z: np.ndarray) -> None:
        """Apply a sample taken at ``t_taken`` (≤ now): correct there, replay the joint increments since;
        test the innovations for a tip jump and re-acquire on one (see the module's docstring)."""
        idx = self._index(t_taken)
        if idx is None:  # older than the history (or before the first tick): apply now, untested
            self.x, self.P, nis = self._correct(self.x, self.P, z)
            self.nis.append(nis)
            return
        _, x0, P0, _, _, _ = self._hist[idx]
        x, P, nis = self._correct(x0, P0, z)
        self.nis.append(nis)
        if not math.isinf(self.jump_h):
            if self._win and self._index(self._win[0][0]) is None:  # the window's start left the history
                self._win.clear()
            Si = np.linalg.inv(P0[:3, :3] + self.R[:3, :3])
            self._win.append((t_taken, np.asarray(z, float).copy(), x0.copy(), P0.copy(), Si,
                              Si @ (np.asarray(z[:3], float) - x0[:3])))
            hit = self._jump_test()
            if hit is not None:
                self._reacquire(*hit)
                return
        self._set(idx, x, P)
        self.x, self.P = self._replay(idx, len(self._hist) - 1, x, P)

    def state(self) -> np.ndarray:
        """The estimated tip state q = (x, y, z, β, γ, δ_in, δ_off)."""
        return np.concatenate([self.x[:5], self.offsets])

    @property
    def k_estimate(self) -> float | None:
        """The estimated steering coefficient [mm⁻²] (None unless ``estimate_k``)."""
        return float(self.x[5]) if self.estimate_k else None
