"""A short closed-loop run pinned against stored values: a behaviour change must be deliberate.

Case II on the paper's scenario (moving obstacles and target, a disturbance at 12 mm, 50
preoperative trees, 30 s of insertion) and an open-loop arc. Every 50th tick's tip state and
joints are compared with ``tests/data/pin.json`` to 1e-9 (mm, rad), and the replan decisions
exactly. A change that alters behaviour on purpose regenerates the pin in the same commit
(``CCS_MJ_UPDATE_PIN=1 python -m pytest tests/test_pin.py``) and says why in the message.
"""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path

import numpy as np
import pytest

from ccs_mj.app.runner import run
from ccs_mj.scenario import schema as S

PIN = Path(__file__).parent / "data" / "pin.json"
EVERY = 50


def _scenario() -> S.Scenario:
    raw = copy.deepcopy(S.load("paper").raw)
    raw["planner"]["trees_static"] = 50
    raw["disturbance"] = {"depths": [12.0], "magnitude": 3.0}
    raw.setdefault("sim", {})["max_time"] = 30.0
    raw.setdefault("controller", {})["safety"] = "tip"  # the pin predates the supervisor
    return S.from_dict(raw, source="pin", name="pin")


def _record(res) -> dict:
    log, s = res.log, res.summary
    out = {"tip": log["tip"][::EVERY].tolist(), "joints": log["joints"][::EVERY].tolist(),
           "n_ticks": len(log["t"]), "stop_reason": s["stop_reason"]}
    for key in ("replans", "replan_failures"):
        if key in s:
            out[key] = s[key]
    if "replan_t" in log:
        out["replan_t"] = log["replan_t"].tolist()
    return out


@pytest.fixture(scope="module")
def runs() -> dict:
    sc = _scenario()
    return {"intraop": _record(run(sc, 1, 0, "intraop")),
            "open-loop": _record(run(sc, 2, 3, "open-loop", open_loop="3.0,60", length=25.0))}


def test_short_runs_match_the_pin(runs):
    if os.environ.get("CCS_MJ_UPDATE_PIN"):
        PIN.parent.mkdir(exist_ok=True)
        PIN.write_text(json.dumps(runs, indent=1) + "\n")
    pin = json.loads(PIN.read_text())
    for case, want in pin.items():
        got = runs[case]
        assert got["n_ticks"] == want["n_ticks"], case
        assert got["stop_reason"] == want["stop_reason"], case
        for key in ("replans", "replan_failures", "replan_t"):
            assert got.get(key) == want.get(key), (case, key)
        for key in ("tip", "joints"):
            np.testing.assert_allclose(got[key], want[key], rtol=0, atol=1e-9, err_msg=f"{case} {key}")
