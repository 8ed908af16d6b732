"""The composed video's strip charts: readable labels, spikes kept on a log axis, the shaft clearance
only in its exact band, the stylet offset from 0 (synthetic runs; no GL needed)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ccs_mj.render.charts import BG, CURVE_COLORS, LABEL, TEXT, StripCharts, envelope
from ccs_mj.render.rundata import load_run
from ccs_mj.render.synthetic import write_synthetic_run


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return load_run(write_synthetic_run(tmp_path_factory.mktemp("run") / "r", duration_s=60.0, rate_hz=50.0))


def _luminance(rgb) -> float:
    c = np.asarray(rgb, float) / 255.0
    c = np.where(c <= 0.03928, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return float(c @ [0.2126, 0.7152, 0.0722])


def test_labels_have_at_least_7_to_1_contrast_on_the_background():
    for fg in (LABEL, TEXT):
        hi, lo = _luminance(fg), _luminance(BG)
        assert (hi + 0.05) / (lo + 0.05) >= 7.0


def test_envelope_keeps_a_one_sample_spike_among_thousands():
    cols = np.linspace(0.0, 99.0, 10_000)
    rows = np.full(10_000, 50.0)
    rows[4321] = 2.0
    pts = envelope(cols, rows)
    assert min(y for _, y in pts) == 2.0 and len(pts) <= 4 * 100
    assert max(x for x, y in pts if y == 2.0) == round(cols[4321])


def test_tracking_error_is_on_a_log_axis_and_a_disturbance_spike_reaches_near_the_top(run):
    err = np.full(run.n, 2e-4)
    k = run.n // 3
    err[k] = 3.0  # one sample: a lateral disturbance
    desired = run.tip[:, :3] + np.c_[err, np.zeros(run.n), np.zeros(run.n)]
    ch = StripCharts(replace(run, desired=desired), 1280, 288)
    assert 0 in ch.log_strips
    lo, hi = ch.strips[0][3]
    assert lo == pytest.approx(1e-4) and hi == 5.0
    top, h = 4, ch.strip_h - 8
    # the steady error sits near the bottom, the spike in the top fifth of the strip
    assert ch._rows[0][0][0] > top + 0.7 * h and ch._rows[0][0][k] < top + 0.2 * h
    col = int(round(ch._cols[k]))
    strip = ch.background[top:top + h, col - 1:col + 2]
    assert (strip == CURVE_COLORS["tracking error"]).all(axis=2).any(axis=1)[: h // 5].any()


def test_shaft_clearance_is_drawn_only_in_its_exact_band(run):
    sc = np.linspace(0.5, 9.0, run.n)  # above 2 mm the monitor reports a lower bound only
    ch = StripCharts(replace(run, shaft_clearance=sc, summary={**run.summary,
                                                               "shaft_clearance_exact_below_mm": 2.0}), 1280, 288)
    k = next(i for i, s in enumerate(ch.strips) if s[0] == "clearance")
    names = [n for n, _ in ch.strips[k][2]]
    shaft = ch.strips[k][2][names.index("shaft clearance")][1]
    assert shaft.max() == 2.0 and shaft.min() == 0.5
    np.testing.assert_array_equal(shaft[sc < 2.0], sc[sc < 2.0])  # exact values are drawn as they are


def test_stylet_offset_axis_starts_at_zero(run):
    joints = run.joints.copy()
    joints[:, 1] = np.linspace(0.0, 6.0, run.n)
    ch = StripCharts(replace(run, joints=joints), 1280, 288)
    lo, hi = next(s[3] for s in ch.strips if s[0] == "stylet offset")
    assert lo == 0.0 and hi == pytest.approx(6.6)
    joints[:, 1] -= 1.0  # a negative offset keeps its padded range
    lo, _ = next(s[3] for s in StripCharts(replace(run, joints=joints), 1280, 288).strips if s[0] == "stylet offset")
    assert lo < -1.0
