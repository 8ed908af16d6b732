"""The end of a procedure (dwell, follow-the-leader retraction, the needle out) and the supervisor around
every commander: a plugin that steers into an obstacle is stopped before contact, or, unsupervised, is
reported as collided with its cause; so is an unavoidable disturbance into a static obstacle."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

from ccs_mj.app.runner import run
from ccs_mj.cli.entry import main
from ccs_mj.scenario import schema as S
from ccs_mj.sim.procedure import OUT_MM, ProcedureParams, RetractionPath

STRAIGHT_IN = str(Path(__file__).parent / "data" / "straight_in.py") + ":StraightIn"


def short_scene(*, moving: bool = False, procedure: dict | None = None, tissue: dict | None = None,
                disturbance: dict | None = None, speed: float = 2.5, name: str = "short") -> S.Scenario:
    """A 30 mm insertion at ``speed`` mm/s (below the chained gains' 2.76 mm/s) past two obstacles (moving
    ones: 1 mm, 10 s)."""
    motion = {"amplitude": 1.0, "period": 10.0} if moving else {"amplitude": 0.0, "period": 1.0}
    raw = {"needle": {"speed": speed},
           "targets": [{"position": [30.0, 2.0, 0.0], "tolerance": 1.0, "motion": {"amplitude": 0.0, "period": 1.0}}],
           "obstacles": [{"center": [14.0, -4.0, 0.0], "radius": 2.0, "motion": motion},
                         {"center": [22.0, 6.0, 1.0], "radius": 2.0, "motion": motion}],
           "planner": {"trees_static": 20, "trees_intraop": 2, "max_iterations": 40, "replan_interval_mm": 2.0},
           "sim": {"max_time": 30.0},
           "procedure": {"dwell_s": 1.0, "retract_speed_mm_s": 8.0, **(procedure or {})},
           "tissue": tissue or {}, "disturbance": disturbance or {}}
    return S.from_dict(raw, source=f"{name}-scene", name=name)


def plugin_scene(*, safety: str = "whole-needle", max_time: float = 80.0) -> S.Scenario:
    """The paper scene driven by a controller that inserts straight (into obstacle 0) and ignores every plan."""
    raw = copy.deepcopy(S.load("paper").raw)
    raw.setdefault("controller", {}).update({"class": STRAIGHT_IN, "safety": safety})
    raw["sim"]["max_time"] = max_time
    return S.from_dict(raw, source="straight-in", name="straight-in")


@pytest.fixture(scope="module")
def retracted():
    return run(short_scene(), 1, 0, "intraop")


@pytest.fixture(scope="module")
def kept_in():
    return run(short_scene(procedure={"retract": False}), 1, 0, "intraop")


def test_the_needle_dwells_then_leaves_along_its_own_path(retracted):
    log, s = retracted.log, retracted.summary
    phase = log["phase"]
    assert list(np.unique(phase)) == [0.0, 1.0, 2.0] and np.all(np.diff(phase) >= 0)  # in order, once each
    assert np.count_nonzero(phase == 1) == 100  # 1 s of dwell at 100 Hz
    assert s["stop_reason"] == "target_depth" and s["outcome"] == "reached" and not s["collided"]
    r = s["retraction"]
    assert r["outcome"] == "out" and r["needle_out"] and r["after"] == "target_depth"
    assert r["dwell_s"] == pytest.approx(1.0, abs=0.011) and r["contacts"] == 0
    assert log["joints"][-1, 0] <= OUT_MM  # the log runs until the needle is out
    assert np.linalg.norm(log["tip"][-1, :3]) < 0.1  # back at the entry point
    # follow-the-leader: on the way out the tip stays on the path it cut
    out = phase == 2
    path = log["tip"][phase == 0, :3]
    gap = np.min(np.linalg.norm(log["tip"][out, None, :3] - path[None, ::5], axis=2), axis=1)
    assert gap.max() < 0.2
    assert r["time_s"] == pytest.approx(log["joints"][phase == 0][-1, 0] / 8.0, rel=0.15)  # at 8 mm/s


def test_the_insertion_is_judged_at_arrival_and_unchanged_by_the_retraction(retracted, kept_in):
    a, b = retracted, kept_in
    n = len(b.log["t"])
    assert np.all(b.log["phase"] == 0) and b.summary["retraction"] is None  # the opt-out: the old end
    for key in ("tip", "joints", "joints_ref", "tip_clearance", "shaft_clearance", "desired"):
        np.testing.assert_array_equal(a.log[key][:n], b.log[key])
    for key in ("target_error_mm", "sim_time_s", "inserted_length_mm", "tip_final", "min_clearance_mm",
                "tracking_error_mm", "replans", "stylet_rotation_total_deg", "stop_reason", "outcome"):
        assert a.summary[key] == b.summary[key], key
    assert a.summary["procedure_time_s"] > a.summary["sim_time_s"] == b.summary["procedure_time_s"]


def test_the_cutting_force_resists_insertion_only():
    """A 5 N cutting force and no shaft friction: the cannula's servo pushes ≥ 5 N while inserting, and
    pulls far less while withdrawing (the symmetric friction term is the insertion's only)."""
    res = run(short_scene(tissue={"cutting_force_n": 5.0, "friction_n_per_mm": 0.0, "viscous_ns_per_m_per_mm": 0.0},
                          speed=2.0), 1, 0, "intraop")
    log = res.log
    f, phase, v = log["joint_force"][:, 0], log["phase"], np.gradient(log["joints"][:, 0], log["t"])
    steady_in = (phase == 0) & (v > 1.0)
    steady_out = (phase == 2) & (v < -4.0)
    assert steady_in.sum() > 100 and steady_out.sum() > 100
    assert np.median(f[steady_in]) > 5.0
    assert np.median(np.abs(f[steady_out])) < 1.0


def test_retraction_path_replays_the_stylet_by_inserted_length():
    joints = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.5], [1.0, 3.0, 0.7],  # a pause at s = 1: δ moved
                       [2.0, 4.0, 1.0], [1.9, 9.0, 9.0], [3.0, 6.0, 1.2]])  # the servo dipped back at 1.9
    p = RetractionPath(joints)
    assert p.stylet_at(1.0) == (2.0, 0.5)  # the tick where the insertion first reached s = 1
    assert p.stylet_at(1.5) == pytest.approx((3.0, 0.75))
    assert p.stylet_at(2.5) == pytest.approx((5.0, 1.1))  # the dip (s not growing) is no breakpoint
    assert p.stylet_at(-1.0) == (0.0, 0.0) and p.stylet_at(9.0) == (6.0, 1.2)


@pytest.mark.parametrize(("d", "message"), [({"dwell_s": -1.0}, "dwell_s"), ({"retract": "yes"}, "retract"),
                                             ({"retract_speed_mm_s": 0}, "retract_speed_mm_s"),
                                             ({"dwel_s": 2.0}, "dwel_s")])
def test_a_bad_procedure_key_is_refused_with_its_name(d, message):
    with pytest.raises(ValueError, match=message):
        ProcedureParams.from_dict(d)
    with pytest.raises(S.ScenarioError, match=r"procedure"):
        short_scene(procedure=d)


# --- the supervisor around a plugin controller ------------------------------------------------------


def test_a_plugin_steering_into_a_static_obstacle_is_stopped_before_contact_and_pulled_out():
    res = run(plugin_scene(), 1, 0, "preop", static=True, allow_plugins=True)
    s = res.summary
    assert s["outcome"] == "aborted_unsafe" and not s["collided"] and s["contacts"] == []
    sup = s["supervisor"]
    assert sup["wraps"] == "controller" and sup["pauses"] == 0 and sup["retractions"] == 1
    assert "static obstacle 0" in sup["abort_reason"] and "predicted to reach" not in sup["abort_reason"]
    assert s["min_clearance_mm"]["tip"] > 1.0  # stopped in front of it (50 - 7.5 mm, 2 mm off the path)
    assert s["retraction"]["outcome"] == "out" and res.log["joints"][-1, 0] <= OUT_MM


def test_a_plugin_steering_into_moving_obstacles_never_touches_one():
    s = run(plugin_scene(max_time=120.0), 1, 0, "preop", allow_plugins=True).summary
    assert not s["collided"] and s["outcome"] == "aborted_unsafe"
    assert s["supervisor"]["pauses"] >= 1  # it waited for the moving obstacle before giving up
    assert min(s["min_clearance_mm"].values()) > 0 and min(s["retraction"]["min_clearance_mm"].values()) > 0
    assert s["retraction"]["outcome"] == "out"


# --- figures that can fail, failing -----------------------------------------------------------------


def test_an_unsupervised_plugin_into_an_obstacle_is_reported_collided_with_its_cause(tmp_path, capsys):
    """The paper's semantics (safety = "tip": nothing supervises): the plugin goes into the obstacle and the
    summary and the CLI line say so, with the cause."""
    paper = (Path(S.__file__).parent / "builtin" / "paper.toml").read_text()
    path = tmp_path / "into.toml"  # the paper scene with the plugin, unsupervised, 60 s
    path.write_text(paper.replace("[sim]", "[sim]\nmax_time = 60.0", 1)
                    + f'\n[controller]\nclass = "{STRAIGHT_IN}"\nsafety = "tip"\n')
    rc = main(["run", "--scenario", str(path), "--case", "preop", "--static", "--no-video", "--out",
               str(tmp_path / "out"), "--allow-plugins"])
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("outcome:")][0]
    assert rc == 0
    assert line.startswith("outcome: COLLIDED (tip, cause plan) with obstacle 0")
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["collided"] and s["outcome"] == "collided"
    assert s["collision"]["cause"] == "plan" and s["collision"]["part"] == "tip"
    assert s["collision"]["max_depth_mm"] > 5.0 and s["contacts_by_cause"]["plan"] >= 1
    assert s["retraction"]["outcome"] == "collided"  # pulled out through the obstacle it went into


def ring_toml(path: Path) -> Path:
    """Six static obstacles in a ring of radius 6 mm round the straight path at x = 20 mm and a 6 mm
    disturbance there: whatever its direction, it pushes the tip into one (the nearest centre is
    ≤ 2·6·sin 15° = 3.11 mm from where it lands; the radius is 3.2 mm)."""
    obs = "".join(f"[[obstacles]]\ncenter = [20.0, {6.0 * math.cos(a):.6f}, {6.0 * math.sin(a):.6f}]\nradius = 3.2\n"
                  for a in np.radians(np.arange(0, 360, 60)))
    path.write_text(f"""name = "ring"
[needle]
speed = 2.5
[[targets]]
position = [40.0, 0.0, 0.0]
{obs}[disturbance]
depths = [20.0]
magnitude = 6.0
[sim]
max_time = 30.0
[procedure]
dwell_s = 1.0
retract_speed_mm_s = 8.0
""")
    return path


def test_an_unavoidable_disturbance_into_a_static_obstacle_is_reported_collided(tmp_path, capsys):
    scene = ring_toml(tmp_path / "ring.toml")
    rc = main(["run", "--scenario", str(scene), "--open-loop", "0,0", "--length", "30", "--no-video",
               "--out", str(tmp_path / "out")])
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("outcome:")][0]
    assert rc == 0 and line.startswith("outcome: COLLIDED (tip, cause disturbance)")
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["collided"] and s["outcome"] == "collided"
    assert (s["collision"]["cause"], s["collision"]["part"]) == ("disturbance", "tip")
    assert s["disturbance_contacts"] >= 1 and s["contacts_by_cause"]["disturbance"] >= 1
    assert s["min_clearance_mm"]["shaft"] < 0  # the pushed tip point is shaft from then on


# --- no plan is trusted unchecked ---------------------------------------------------------------------


def test_a_plugin_planners_unsafe_replans_are_refused_by_the_independent_check():
    """Replans straight ahead, wherever that goes (well-formed, so the plugin's structural check passes them):
    each fails the independent check, counts as a failed replan with the checker's reason, and is never
    tracked; the run keeps its checked plan and touches nothing."""
    raw = copy.deepcopy(short_scene().raw)
    raw["planner"]["class"] = str(Path(__file__).parent / "data" / "straight_replans.py") + ":StraightReplans"
    res = run(S.from_dict(raw, source="straight-replans", name="straight-replans"), 1, 0, "intraop",
              allow_plugins=True)
    s = res.summary
    reasons = s["replan_failure_reasons"]
    assert reasons.get("failed_check", 0) >= 1 and s["replan_failures"] >= reasons["failed_check"]
    why = reasons["first_check_rejection"]["reason"]
    assert "clearance violated" in why or "from the goal" in why
    assert len(res.extra["tracker"].trajectories) == 1 + s["replans"]  # only the checked ones were tracked
    assert not s["collided"] and s["outcome"] == "reached"
