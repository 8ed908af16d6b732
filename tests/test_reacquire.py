"""Tip-jump detection and re-acquisition of the tip filter (a χ² GLR test on the position
innovations, ccs_mj/sensing/estimation.py): its false-alarm rate, its delay at clinical tracker noise, no
false detection without jumps, and the closed loop on the paper scene seen through a clinical tracker."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from ccs_mj.app.runner import run
from ccs_mj.needle.kinematics import advance_tip
from ccs_mj.scenario import schema as S
from ccs_mj.sensing.estimation import FilterParams, TipEKF, jump_threshold
from ccs_mj.sensing.sensing import SensingParams, TipTracker

K = 3e-3
CLINICAL = SensingParams(tip_position_noise_mm=0.9, tip_angle_noise_deg=0.3, tip_rate_hz=40.0, tip_latency_ms=10.0)
LAB = SensingParams(tip_position_noise_mm=0.2, tip_angle_noise_deg=1.0, tip_rate_hz=40.0, tip_latency_ms=10.0)


def _joints(i: int, dt: float = 0.01) -> np.ndarray:
    t = i * dt
    return np.array([t, 3.0 + math.sin(0.05 * t), 0.02 * t])  # insertion at 1 mm/s, a slowly turning stylet


def _insert(seed: int, sensing: SensingParams, alpha: float, ticks: int, jump_tick: int | None = None,
            k_true: float = K) -> tuple[TipEKF, np.ndarray, int]:
    """Insert at 1 mm/s for ``ticks`` 10 ms ticks, the tip jumping 3 mm normal to its tangent at
    ``jump_tick``; returns the filter, |estimate − truth| per tick [mm] and the number of samples."""
    rng = np.random.default_rng(seed)
    tracker = TipTracker(sensing, 0.01, rng)
    q = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 3.0, 0.0])
    f = TipEKF(q, K, sensing.measurement_sigma, jump_false_alarm=alpha)
    err, samples = np.zeros(ticks), 0
    for i in range(1, ticks + 1):
        j0, j1 = _joints(i - 1), _joints(i)
        q = advance_tip(q, j0, j1, k_true)
        if i == jump_tick:
            t = np.array([math.cos(q[4]) * math.cos(q[3]), math.sin(q[4]) * math.cos(q[3]), -math.sin(q[3])])
            d = np.cross(t, rng.standard_normal(3))
            q[:3] += 3.0 * d / np.linalg.norm(d)
        f.predict(i * 0.01, j0, j1)
        for s in tracker.observe(i * 0.01, q):
            f.update(s.t_taken, s.z)
            samples += 1
        err[i - 1] = np.linalg.norm(f.x[:3] - q[:3])
    return f, err, samples


def test_the_threshold_is_the_chi2_quantile_of_the_stated_false_alarm_rate():
    w = FilterParams().jump_window
    assert jump_threshold(1e-7, w) == pytest.approx(stats.chi2.isf(1e-7 / w, 3), rel=1e-12)
    assert SensingParams().tip_jump_false_alarm == 1e-7
    assert math.isinf(TipEKF(np.zeros(7), K, CLINICAL.measurement_sigma, jump_false_alarm=0.0).jump_h)


def test_the_false_alarm_rate_is_at_most_the_stated_one():
    """Without jumps at a (deliberately high) α = 1 %, the test fires on at most 1 % of the samples,
    and does fire (a Bonferroni bound over the window's onsets: conservative, not dead)."""
    fired = samples = 0
    for seed in range(2):
        f, _, n = _insert(seed, CLINICAL, 0.01, 6000)
        fired, samples = fired + len(f.jumps), samples + n
    assert samples == 2 * 2400
    assert 0 < fired <= 0.01 * samples


@pytest.mark.parametrize("seed", range(5))
def test_a_3mm_jump_at_clinical_noise_is_detected_within_2mm_and_reacquired(seed):
    """0.9 mm / 0.3° at 40 Hz, a 3 mm jump at 20 mm of insertion: one detection within 2 mm of
    insertion (measured: 0.06-0.11 mm), the estimate back within 0.5 mm 1 mm later. Without the
    test the filter is still more than 1.5 mm off 5 mm after the jump (it needs 24-27 mm)."""
    f, err, _ = _insert(seed, CLINICAL, 1e-7, 2500, jump_tick=2000)
    assert len(f.jumps) == 1
    delay_mm = f.jumps[0].t_s - 20.0  # 1 mm/s
    assert 0.0 <= delay_mm <= 2.0
    assert f.jumps[0].onset_t_s == pytest.approx(20.0, abs=0.1)
    assert 2.0 < np.linalg.norm(f.jumps[0].jump_mm) < 4.5
    assert err[2100:].max() < 0.5
    _, err_off, _ = _insert(seed, CLINICAL, 0.0, 2500, jump_tick=2000)
    assert err_off[-1] > 1.5


@pytest.mark.parametrize("sensing", [CLINICAL, LAB], ids=["0.9mm", "0.2mm"])
def test_no_false_detection_without_jumps(sensing):
    """5 seeds of 185 mm of insertion (7,400 samples each; 100 mm at 0.2 mm noise) without jumps, the
    tissue's k 20 % below the model's in the last two (the filter then tracks a systematic model
    error): no detection."""
    ticks = 18500 if sensing is CLINICAL else 10000
    for seed in range(5):
        f, err, n = _insert(seed, sensing, 1e-7, ticks, k_true=K if seed < 3 else 0.8 * K)
        assert n == ticks * 40 // 100 and f.jumps == [], (seed, f.jumps)


def test_a_late_sample_that_reveals_a_jump_gives_the_on_time_estimate():
    """The same samples on time and 30 ms late, a 3 mm jump among them: the same detection, the same
    estimate after the replay."""
    rng = np.random.default_rng(3)
    q = np.array([0.0, 0.0, 0.0, 0.05, -0.02, 2.0, 1.0, 0.0])[:7]
    a = TipEKF(q, K, CLINICAL.measurement_sigma)
    b = TipEKF(q, K, CLINICAL.measurement_sigma)
    late: list[tuple[float, np.ndarray]] = []
    for i in range(1, 800):
        j0, j1 = _joints(i - 1), _joints(i)
        q = advance_tip(q, j0, j1, K)
        if i == 400:
            q[1] += 3.0
        for f in (a, b):
            f.predict(i * 0.01, j0, j1)
        if i % 4 == 0:
            z = q[:5] + rng.standard_normal(5) * CLINICAL.measurement_sigma
            a.update(i * 0.01, z)
            late.append((i * 0.01, z))
        while late and late[0][0] <= i * 0.01 - 0.03:
            b.update(*late.pop(0))
    for t, z in late:
        b.update(t, z)
    assert len(a.jumps) == len(b.jumps) == 1 and a.jumps[0].onset_t_s == b.jumps[0].onset_t_s
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.P, a.P, rtol=0, atol=1e-12)


def test_closed_loop_at_clinical_noise_detects_every_disturbance():
    """paper-clinical-tracker, Case II, target 1, seed 0: three disturbances (61, 122, 155 mm), three
    detections, each within 2 mm of insertion of its disturbance; the target is reached; the log's
    ``tip_jump_t`` and the summary's ``tip_jumps`` agree."""
    res = run(S.load("paper-clinical-tracker"), 1, 0, "intraop")
    s = res.summary
    depths = [d["depth_mm"] for d in s["disturbances_applied"]]
    assert depths == [61.0, 122.0, 155.0]
    jumps = s["tip_jumps"]
    assert jumps["detected"] == 3 and jumps["false_alarm_per_sample"] == 1e-7
    for d, at in zip(depths, jumps["inserted_mm"], strict=True):
        assert 0.0 <= at - d <= 2.0
    # the log holds every detection (the retraction pulls the tip back past the jumps too)
    np.testing.assert_array_equal(res.log["tip_jump_t"][:3], jumps["t_s"])
    assert s["outcome"] == "reached"


def test_closed_loop_without_disturbances_detects_nothing():
    sc = S.load("paper-clinical-tracker").with_overrides({"sim.max_time": 100.0})
    s = run(sc, 2, 1, "intraop", disturbances=False).summary
    assert s["disturbances_applied"] == [] and s["tip_jumps"]["detected"] == 0


def test_runs_without_a_tracker_have_no_jump_test():
    sc = S.load("paper").with_overrides({"sim.max_time": 2.0})
    res = run(sc, 1, 0, "intraop")
    assert res.summary["tip_jumps"] is None and "tip_jump_t" not in res.log
