"""Tip estimation: the EKF against its own covariance (NEES), late samples replayed, dropouts, and the
sensed closed loop on the paper scenario."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from scipy import stats

from ccs_mj.app.runner import run
from ccs_mj.needle.kinematics import advance_tip
from ccs_mj.scenario import schema as S
from ccs_mj.sensing.estimation import FilterParams, TipEKF
from ccs_mj.sensing.sensing import SensingParams, TipTracker

K = 3e-3
SIGMA = SensingParams(tip_position_noise_mm=0.2, tip_angle_noise_deg=1.0).measurement_sigma
FP = FilterParams()


def _truth_step(q, j0, j1, rng):
    """The tip model plus the process noise the filter assumes (so that the filter is consistent)."""
    q1 = advance_tip(q, j0, j1, K)
    ds = abs(j1[0] - j0[0])
    q1[:3] += rng.standard_normal(3) * math.sqrt(FP.q_pos_mm2_per_mm * ds)
    q1[3:5] += rng.standard_normal(2) * math.sqrt(FP.q_ang_rad2_per_mm * ds)
    return q1


def _joints(i, dt=0.01):
    t = i * dt
    return np.array([t, 3.0 + math.sin(0.05 * t), 0.02 * t])  # insertion at 1 mm/s, a slowly turning stylet


def test_nees_within_chi2_bounds_on_a_known_trajectory():
    """Normalised estimation error squared, averaged over 20 runs, inside its 99 % χ²₅ band at every check."""
    runs, n, every = 20, 1500, 4  # 15 s at 100 Hz, a sample every 4 ticks (25 Hz)
    nees = np.zeros((runs, n // 100))
    for r in range(runs):
        rng = np.random.default_rng(r)
        q = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 3.0, 0.0])
        f = TipEKF(q + np.concatenate([rng.standard_normal(5) * np.sqrt(np.diag(np.diag([FP.p0_pos_mm2] * 3 + [
            FP.p0_ang_rad2] * 2))), [0, 0]]), K, SIGMA, FP)
        for i in range(1, n + 1):
            j0, j1 = _joints(i - 1), _joints(i)
            q = _truth_step(q, j0, j1, rng)
            f.predict(i * 0.01, j0, j1)
            if i % every == 0:
                f.update(i * 0.01, q[:5] + rng.standard_normal(5) * SIGMA)
            if i % 100 == 0:
                e = q[:5] - f.x
                nees[r, i // 100 - 1] = e @ np.linalg.solve(f.P, e)
    lo, hi = stats.chi2.ppf([0.005, 0.995], 5 * runs) / runs
    mean = nees.mean(axis=0)
    assert np.all((mean > lo) & (mean < hi)), (mean.min(), mean.max(), lo, hi)


def test_a_late_sample_gives_the_on_time_estimate_after_replay():
    rng = np.random.default_rng(4)
    q0 = np.array([0.0, 0.0, 0.0, 0.05, -0.02, 2.0, 1.0])
    a, b = TipEKF(q0, K, SIGMA, FP), TipEKF(q0, K, SIGMA, FP)
    late: list[tuple[float, np.ndarray]] = []
    for i in range(1, 400):
        j0, j1 = _joints(i - 1), _joints(i)
        for f in (a, b):
            f.predict(i * 0.01, j0, j1)
        if i % 10 == 0:
            z = q0[:5] + rng.standard_normal(5) * SIGMA + np.array([0.01 * i, 0, 0, 0, 0])
            a.update(i * 0.01, z)  # on time
            late.append((i * 0.01, z))
        while late and late[0][0] <= i * 0.01 - 0.03:  # 30 ms late
            b.update(*late.pop(0))
    for t, z in late:
        b.update(t, z)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.P, a.P, rtol=0, atol=1e-12)


def test_the_tracker_delivers_late_noisy_samples_and_loses_some():
    p = SensingParams(tip_position_noise_mm=0.5, tip_rate_hz=40.0, tip_latency_ms=20.0, tip_dropout=0.3)
    tr = TipTracker(p, 0.01, np.random.default_rng(0))
    got = [s for i in range(4000) for s in tr.observe(i * 0.01, np.zeros(5))]
    assert 0.6 * 1600 < len(got) < 0.8 * 1600  # 40 Hz for 40 s, 30 % lost
    assert all(s.t_ready - s.t_taken == pytest.approx(0.02) for s in got)
    assert np.std([s.z[0] for s in got]) == pytest.approx(0.5, rel=0.1)


def test_dropouts_keep_a_bounded_estimate():
    rng = np.random.default_rng(7)
    p = SensingParams(tip_position_noise_mm=0.2, tip_angle_noise_deg=1.0, tip_rate_hz=40.0, tip_latency_ms=10.0,
                      tip_dropout=0.5)
    tr = TipTracker(p, 0.01, rng)
    q = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 3.0, 0.0])
    f = TipEKF(q, K, p.measurement_sigma, FP)
    err = []
    for i in range(1, 3000):
        j0, j1 = _joints(i - 1), _joints(i)
        q = advance_tip(q, j0, j1, K)
        f.predict(i * 0.01, j0, j1)
        for s in tr.observe(i * 0.01, q):
            f.update(s.t_taken, s.z)
        err.append(np.linalg.norm(f.x[:3] - q[:3]))
    assert max(err[500:]) < 0.5 and np.mean(err[500:]) < 0.15


def test_a_disturbance_is_reacquired_within_a_few_samples():
    """The robot does not know a disturbance happened: the innovation tells it."""
    rng = np.random.default_rng(1)
    q = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0])
    f = TipEKF(q, K, SIGMA, FP)
    for i in range(1, 2000):
        j0, j1 = _joints(i - 1), _joints(i)
        q = advance_tip(q, j0, j1, K)
        if i == 1000:
            q[1] += 3.0
        f.predict(i * 0.01, j0, j1)
        if i % 4 == 0:
            f.update(i * 0.01, q[:5] + rng.standard_normal(5) * SIGMA)
        if i == 1040:  # 10 samples later
            assert np.linalg.norm(f.x[:3] - q[:3]) < 0.3


@pytest.fixture(scope="module")
def sensed_paper():
    return [run(S.load("paper-sensed"), t, 0, "intraop").summary for t in (1, 2)]


def test_sensed_case2_on_the_paper_scenario(sensed_paper):
    """0.2 mm / 1° tracker noise at 40 Hz with 10 ms latency: the loop acts on the estimate, judged on the truth."""
    for s in sensed_paper:
        assert s["outcome"] == "reached" and s["target_error_mm"] < 0.5
        assert s["estimation_error_mm"]["rms"] < 0.1
        assert s["replans"] < 300  # noise does not trigger replans (it did 6,200 times when fed raw)
        assert s["sensing"]["tip_rate_hz"] == 40.0


def test_tissue_k_mismatch_is_absorbed():
    raw = copy.deepcopy(S.load("paper").raw)
    raw.setdefault("tissue", {})["k_scale"] = 0.8
    s = run(S.from_dict(raw, source="k", name="k"), 2, 0, "intraop").summary
    assert s["k_scale"] == 0.8 and s["outcome"] == "reached" and s["target_error_mm"] < 0.5


def test_k_is_estimated_online_from_the_tracker():
    """A tissue with 0.8× the model's k, seen through the noisy tracker: the augmented filter's k
    converges within 5 % by 50 mm of insertion, and its covariance covers the error (3σ)."""
    rng = np.random.default_rng(4)
    k_true = 0.8 * K
    q = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 3.0, 0.0])
    ekf = TipEKF(q, K, SIGMA, estimate_k=True)
    tracker = TipTracker(SensingParams(tip_position_noise_mm=0.2, tip_angle_noise_deg=1.0, tip_rate_hz=40.0,
                                       tip_latency_ms=10.0), 0.01, rng)
    assert ekf.k_estimate == K and ekf.P.shape == (6, 6)
    j_prev = _joints(0)
    for i in range(1, 5001):  # 50 mm
        j = _joints(i)
        q = advance_tip(q, j_prev, j, k_true)
        ekf.predict(i * 0.01, j_prev, j)
        for s in tracker.observe(i * 0.01, q):
            ekf.update(s.t_taken, s.z)
        j_prev = j
    err = ekf.k_estimate - k_true
    assert abs(err) < 0.05 * k_true
    assert abs(err) < 3.0 * math.sqrt(ekf.P[5, 5])
    assert np.linalg.norm(ekf.state()[:3] - q[:3]) < 0.3


def test_estimated_k_closes_a_tissue_mismatch():
    """k_scale 0.8 without noise: with estimate_k the loop knows k to 5 % after 50 mm and reaches the target."""
    raw = copy.deepcopy(S.load("paper").raw)
    raw.setdefault("tissue", {})["k_scale"] = 0.8
    raw.setdefault("sensing", {})["estimate_k"] = True
    res = run(S.from_dict(raw, source="k", name="k"), 2, 0, "intraop")
    s = res.summary
    assert abs(s["k_estimate"]["at_50mm_rel_error"]) < 0.05 and s["k_estimate"]["true"] == pytest.approx(0.8 * K)
    assert s["outcome"] == "reached" and s["target_error_mm"] < 0.1
    assert "k_estimate" in res.log and len(res.log["k_estimate"]) == len(res.log["t"])
