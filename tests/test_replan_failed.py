"""Failed replans are logged (``replan_failed_t``) and marked in the composed video's strip charts.

A Case II run of the paper's scenario with 50 preoperative trees, a 3 mm disturbance at 12 mm and
20 s of insertion has replans that find no trajectory (at 3-5 s, where the tip passes the first
obstacle, and right after the disturbance); the tracker keeps the last valid trajectory then.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from ccs_mj.app.runner import run
from ccs_mj.render.charts import EVENT_COLORS, StripCharts, legend_items, run_events
from ccs_mj.render.rundata import RunData
from ccs_mj.scenario import schema as S


@pytest.fixture(scope="module")
def result():
    raw = copy.deepcopy(S.load("paper").raw)
    raw["planner"]["trees_static"] = 50
    raw["disturbance"] = {"depths": [12.0], "magnitude": 3.0}
    raw.setdefault("sim", {})["max_time"] = 20.0
    raw.setdefault("controller", {})["safety"] = "tip"
    return run(S.from_dict(raw, source="test", name="failed-replans"), 1, 0, "intraop")


def test_failed_replans_are_logged(result):
    log, s = result.log, result.summary
    failed = log["replan_failed_t"]
    assert failed.size > 0 and failed.size == s["replan_failures"]
    assert failed.dtype == np.float64 and np.all(np.diff(failed) > 0)
    # every failure is at a logged tick, and none of them switched the trajectory
    assert np.all(np.isin(np.round(failed / 0.01), np.round(log["t"] / 0.01)))
    assert not np.intersect1d(np.round(failed, 6), np.round(log["replan_t"], 6)).size
    assert log["replan_t"].size == s["replans"]


def test_failed_replans_are_drawn_in_the_charts(result):
    rd = RunData.from_log(result.log, result.summary)
    assert rd.replan_failed_t.size == result.summary["replan_failures"]
    width, height = 800, 240
    ch = StripCharts(rd, width, height)
    color = np.array(EVENT_COLORS["failed replan"], np.uint8)
    # the depth of every failure, independently: the cannula joint at the last sample at or before it
    t, depth = result.log["t"], result.log["joints"][:, 0]
    at = depth[np.searchsorted(t, result.log["replan_failed_t"], side="right") - 1]
    x0, x1 = ch.left, width - ch.right
    cols = x0 + (at - depth.min()) / (depth.max() - depth.min()) * (x1 - x0 - 1)
    top, bot = 4, ch.strip_h - 4  # the first strip
    is_failed = (ch.background == color).all(axis=2)
    for c in np.round(cols).astype(int):
        column = is_failed[top + 2:bot - 2, c - 1:c + 2].any(axis=1)
        assert column.mean() > 0.5, (c, column.mean())  # curves drawn over the line may hide part of it
    # and nowhere far from a failure
    marked = np.flatnonzero(is_failed[top + 2:bot - 2].any(axis=0))
    assert np.all(np.min(np.abs(marked[:, None] - cols[None, :]), axis=1) <= 1.5)
    # the legend names them with their count
    texts = [text for _, text in legend_items(rd, run_events(rd))]
    assert f"failed replan ({result.summary['replan_failures']})" in texts
