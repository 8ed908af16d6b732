"""Metrics of joint responses for PD tuning (pure NumPy, no MuJoCo).

Conventions
-----------
* Time in s.  Positions in *needle units* (mm for the slides, rad for the stylet rotation),
  efforts in SI (N for the slides, N*m for the rotation), as in :mod:`ccs_mj.robot.plant`.
* Step metrics work on the step response normalised by the commanded step,
  ``y = (q - q0) / dq`` (dimensionless, 1 = reference reached).  Rise time, overshoot and
  settling time are measured with respect to the *final value* ``y_final`` (mean of the last
  5 % of the record), so that a joint held short of the reference by friction still has a
  defined rise time; the distance to the reference is the separate ``steady_state_error``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

FINAL_WINDOW = 0.05
"""Fraction of the record (at its end) averaged to get the final value."""
SETTLE_BAND = 0.02
"""Settling band, fraction of the final value (2 % settling time)."""


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response.

    Attributes
    ----------
    rise_time_s: 10--90 % rise time of the final value [s]; NaN if never reached.
    overshoot: ``(max(y) - y_final) / y_final`` [-] (0 if no overshoot).
    settling_time_s: first time after which ``|y - y_final| <= 2 % y_final`` for good [s];
        NaN if the response has not settled within the record.
    steady_state_error: ``1 - y_final``, fraction of the step [-].
    steady_state_error_abs: ``(1 - y_final) * dq`` [mm or rad].
    peak_effort: max ``|effort|`` [N or N*m].
    saturation_time_s: total time at the actuator force limit [s].
    max_saturation_run_s: longest uninterrupted time at the limit [s].
    itae: ``integral t |1 - y(t)| dt`` of the normalised step [s^2].
    stable: finite, bounded (``|y| < 10``) and not oscillating at the end of the record.
    """

    rise_time_s: float
    overshoot: float
    settling_time_s: float
    steady_state_error: float
    steady_state_error_abs: float
    peak_effort: float
    saturation_time_s: float
    max_saturation_run_s: float
    itae: float
    stable: bool

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class TrackingMetrics:
    """Metrics of a tracking test (ramp or replay).  Errors are ``ref - q`` [mm or rad].

    ``steady_state_error`` is the mean error over the last 20 % of the record (for a ramp:
    the lag the load and the PD law leave at constant speed).
    """

    rms_error: float
    max_error: float
    steady_state_error: float
    peak_effort: float
    saturation_time_s: float
    max_saturation_run_s: float
    stable: bool

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class SweepMetrics:
    """Sine-sweep estimate of the closed-loop frequency response ``q / q_ref``.

    ``magnitude`` [-] and ``phase_deg`` [deg] at ``frequencies_hz`` [Hz];
    ``bandwidth_hz`` is the first frequency where the magnitude falls 3 dB below the
    lowest-frequency one (log-interpolated), NaN if it stays above within the sweep.
    """

    frequencies_hz: tuple[float, ...]
    magnitude: tuple[float, ...]
    phase_deg: tuple[float, ...]
    bandwidth_hz: float
    amplitude: float  # sine amplitude [mm or rad]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def saturation_stats(effort: np.ndarray, limit: float, dt: float) -> tuple[float, float]:
    """(total, longest uninterrupted) time [s] with ``|effort| >= limit`` (1e-9 relative slack)."""
    sat = np.abs(np.asarray(effort, dtype=float)) >= limit * (1.0 - 1e-9)
    if not sat.any():
        return 0.0, 0.0
    d = np.diff(np.concatenate(([0], sat.astype(np.int8), [0])))
    starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
    return float(sat.sum() * dt), float((ends - starts).max() * dt)


def _final_value(y: np.ndarray) -> float:
    n = max(1, int(math.ceil(FINAL_WINDOW * y.size)))
    return float(np.mean(y[-n:]))


def step_metrics(t: np.ndarray, y: np.ndarray, dq: float = 1.0, effort: np.ndarray | None = None,
                 limit: float = math.inf) -> StepMetrics:
    """Metrics of the normalised step response ``y(t)`` (``t`` [s] uniformly sampled from 0).

    ``dq`` is the commanded step [mm or rad] (only scales ``steady_state_error_abs``);
    ``effort`` [N or N*m] and ``limit`` its saturation level, both optional.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    finite = bool(np.all(np.isfinite(y)))
    tail = y[-max(2, int(0.1 * y.size)):]
    stable = finite and float(np.max(np.abs(y))) < 10.0 and float(np.ptp(tail)) < 0.1
    yf = _final_value(y) if finite else math.nan
    nan = math.nan
    if not finite or not math.isfinite(yf) or yf <= 1e-6:
        rise = settle = os_ = nan
    else:
        i10 = np.nonzero(y >= 0.1 * yf)[0]
        i90 = np.nonzero(y >= 0.9 * yf)[0]
        rise = float(_cross_time(t, y, i90[0], 0.9 * yf) - _cross_time(t, y, i10[0], 0.1 * yf)) \
            if i10.size and i90.size else nan
        os_ = max(0.0, float((np.max(y) - yf) / yf))
        outside = np.nonzero(np.abs(y - yf) > SETTLE_BAND * yf)[0]
        if not outside.size:
            settle = 0.0
        elif outside[-1] >= int(0.9 * y.size):
            settle = nan  # still leaving the band at the end: not settled
        else:
            settle = float(t[outside[-1] + 1])
    if effort is not None:
        eff = np.asarray(effort, dtype=float)
        peak = float(np.max(np.abs(eff))) if eff.size else 0.0
        sat_t, sat_run = saturation_stats(eff, limit, dt)
    else:
        peak, sat_t, sat_run = nan, 0.0, 0.0
    itae = float(np.sum(t * np.abs(1.0 - y)) * dt) if finite else math.inf
    return StepMetrics(
        rise_time_s=rise, overshoot=os_, settling_time_s=settle,
        steady_state_error=1.0 - yf, steady_state_error_abs=(1.0 - yf) * dq,
        peak_effort=peak, saturation_time_s=sat_t, max_saturation_run_s=sat_run,
        itae=itae, stable=stable,
    )


def _cross_time(t: np.ndarray, y: np.ndarray, i: int, level: float) -> float:
    """Time where ``y`` first crosses ``level`` upwards, linearly interpolated before sample ``i``."""
    if i == 0:
        return float(t[0])
    y0, y1 = y[i - 1], y[i]
    return float(t[i - 1] + (t[i] - t[i - 1]) * (level - y0) / (y1 - y0)) if y1 != y0 else float(t[i])


def tracking_metrics(t: np.ndarray, ref: np.ndarray, q: np.ndarray, effort: np.ndarray | None = None,
                     limit: float = math.inf) -> TrackingMetrics:
    """Tracking metrics of ``q`` following ``ref`` (same units, mm or rad) over time ``t`` [s]."""
    t = np.asarray(t, dtype=float)
    e = np.asarray(ref, dtype=float) - np.asarray(q, dtype=float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    finite = bool(np.all(np.isfinite(e)))
    n_tail = max(1, int(0.2 * e.size))
    if effort is not None:
        eff = np.asarray(effort, dtype=float)
        peak = float(np.max(np.abs(eff))) if eff.size else 0.0
        sat_t, sat_run = saturation_stats(eff, limit, dt)
    else:
        peak, sat_t, sat_run = math.nan, 0.0, 0.0
    return TrackingMetrics(
        rms_error=float(np.sqrt(np.mean(e**2))) if finite else math.inf,
        max_error=float(np.max(np.abs(e))) if finite else math.inf,
        steady_state_error=float(np.mean(e[-n_tail:])) if finite else math.nan,
        peak_effort=peak, saturation_time_s=sat_t, max_saturation_run_s=sat_run, stable=finite,
    )


def sine_fit(t: np.ndarray, x: np.ndarray, freq_hz: float) -> tuple[float, float]:
    """Least-squares amplitude and phase [rad] of ``x ~ A sin(2 pi f t + phi) + c``."""
    w = 2.0 * math.pi * freq_hz
    A = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(A, x, rcond=None)
    return float(math.hypot(a, b)), float(math.atan2(b, a))


def bandwidth_3db(freqs_hz: np.ndarray, magnitude: np.ndarray) -> float:
    """First frequency [Hz] where ``magnitude`` drops below ``magnitude[0] / sqrt(2)``.

    Log-log interpolated between the bracketing samples; NaN if it never does.
    """
    f = np.asarray(freqs_hz, dtype=float)
    m = np.asarray(magnitude, dtype=float)
    lvl = m[0] / math.sqrt(2.0)
    below = np.nonzero(m < lvl)[0]
    if not below.size or below[0] == 0:
        return math.nan
    i = below[0]
    lf0, lf1 = math.log(f[i - 1]), math.log(f[i])
    lm0, lm1 = math.log(m[i - 1]), math.log(m[i])
    return float(math.exp(lf0 + (lf1 - lf0) * (math.log(lvl) - lm0) / (lm1 - lm0)))


def second_order_step(t: np.ndarray, omega_n: float, zeta: float) -> np.ndarray:
    """Unit step response of ``omega_n^2 / (s^2 + 2 zeta omega_n s + omega_n^2)`` (any zeta > 0).

    ``t`` [s], ``omega_n`` [rad/s].  This is the PD loop ``Kp/(m s^2 + Kd s + Kp)`` of a
    position step (no velocity feed-forward) on a frictionless mass ``m``.
    """
    t = np.asarray(t, dtype=float)
    wn, z = float(omega_n), float(zeta)
    if abs(z - 1.0) < 1e-9:
        return 1.0 - (1.0 + wn * t) * np.exp(-wn * t)
    if z < 1.0:
        wd = wn * math.sqrt(1.0 - z * z)
        return 1.0 - np.exp(-z * wn * t) * (np.cos(wd * t) + z / math.sqrt(1.0 - z * z) * np.sin(wd * t))
    r = math.sqrt(z * z - 1.0)
    p1, p2 = -wn * (z - r), -wn * (z + r)
    return 1.0 + (p2 * np.exp(p1 * t) - p1 * np.exp(p2 * t)) / (p1 - p2)


def second_order_prediction(omega_n: float, zeta: float, duration_s: float | None = None,
                            dt: float = 1e-5) -> StepMetrics:
    """:func:`step_metrics` of the analytic second-order step (``dt`` [s] grid, fine by default)."""
    T = duration_s if duration_s is not None else 20.0 / (min(zeta, 1.0) * omega_n)
    t = np.arange(int(round(T / dt)) + 1) * dt
    return step_metrics(t, second_order_step(t, omega_n, zeta))


def overshoot_formula(zeta: float) -> float:
    """Closed-form overshoot ``exp(-pi zeta / sqrt(1 - zeta^2))`` (0 for zeta >= 1)."""
    return math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta)) if zeta < 1.0 else 0.0
