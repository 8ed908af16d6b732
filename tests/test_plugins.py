"""Bring your own planner or controller (docs/plugins.md): the examples end to end, the defaults
unchanged, and every bad import path refused with exit status 2 before the simulation."""

from __future__ import annotations

import copy
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ccs_mj.app.assembly import environment_from_scenario, preoperative_plan
from ccs_mj.app.plugins import CheckedPlanner, plugins_allowed
from ccs_mj.app.plugins import planner_from_scenario as _planner_from_scenario
from ccs_mj.app.runner import run
from ccs_mj.cli.entry import main
from ccs_mj.planning.checker import check_trajectory
from ccs_mj.planning.protocol import Planner, RRTStarPlanner, plan_problems
from ccs_mj.scenario import schema as S
from ccs_mj.sensing.world_model import motion_from_environment

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PLANNER_TOML = EXAMPLES / "straight_then_arc.toml"
CONTROLLER_TOML = EXAMPLES / "pid_lateral.toml"


def planner_from_scenario(sc: S.Scenario):
    with plugins_allowed(True):
        return _planner_from_scenario(sc)


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


# --- the examples ---------------------------------------------------------------------------------


@pytest.mark.parametrize("safety", ["tip", "whole-needle"])
def test_the_example_planners_path_passes_the_independent_checker(safety):
    sc = S.load(PLANNER_TOML)
    planner = planner_from_scenario(sc)
    assert isinstance(planner, CheckedPlanner) and isinstance(planner, Planner)
    env = environment_from_scenario(sc, 1, np.random.default_rng(0))
    problem, plan = preoperative_plan(sc, 1, np.random.default_rng(0), sc.planner, env, True, safety, planner)
    assert plan.info["motion_aware"] is True  # planned against the moving obstacle, no fallback
    traj = plan.best_trajectory
    assert traj is not None and len(traj.segments) == 2 and traj.kind == "straight_then_arc"
    assert traj.segments[0].curvature == pytest.approx(problem.rho_min)  # the "straight" part
    moving = problem.with_environment(motion=motion_from_environment(env, 0.0, sc.needle.speed), clearance=safety)
    for prob in (problem, moving):
        report = check_trajectory(traj, prob, sc.planner)
        assert report.ok, report.violations
    assert plan_problems(plan, problem) == []


def test_the_example_planner_runs_through_ccs_mj_run(tmp_path):
    out = tmp_path / "run"
    rc = main(["run", "--scenario", str(PLANNER_TOML), "--case", "preop", "--no-video", "--out", str(out),
               "--allow-plugins"])
    assert rc == 0
    s = _summary(out)
    assert s["plugins"] == {"planner": "straight_then_arc.py:StraightThenArc"}
    assert s["outcome"] == "reached" and s["target_error_mm"] < 1.0 and not s["collided"]
    assert s["preop_plan"]["nodes"] == 3 and s["preop_plan"]["motion_aware"] is True
    tracked = json.loads((out / "trajectories.json").read_text())["tracked"]
    assert [t["kind"] for t in tracked] == ["straight_then_arc"]


def test_the_example_controller_with_the_example_planner_in_case_ii(tmp_path):
    """Both plugins: the PID follows the straight-then-arc plans and replans with it every 5 mm."""
    out = tmp_path / "run"
    rc = main(["run", "--scenario", str(CONTROLLER_TOML), "--case", "intraop", "--no-video", "--out", str(out),
               "--allow-plugins", "--planner-class", str(EXAMPLES / "straight_then_arc.py") + ":StraightThenArc"])
    assert rc == 0
    s = _summary(out)
    assert s["plugins"]["controller"] == "pid_lateral.py:PIDLateral"
    assert s["pid_gains"] == {"kp": 0.01, "ki": 0.0, "kd": 0.16}
    assert s["stop_reason"] == "target_depth" and s["outcome"] == "reached" and s["target_error_mm"] < 1.0
    assert s["replans"] >= 15 and s["replan_failures"] == 0  # 100 mm at one replan per 5 mm
    assert "controller_gains" not in s  # the chained-form gains are not what ran
    tracked = json.loads((out / "trajectories.json").read_text())["tracked"]
    assert len(tracked) == s["replans"] + 1 and {t["kind"] for t in tracked} == {"straight_then_arc"}


def test_the_example_controller_pulls_the_tip_back_after_the_disturbance(tmp_path):
    """Case I with the paper's planner: the 1 mm offset at 30 mm is corrected (tracking error back under 0.1 mm)."""
    res = run(S.load(CONTROLLER_TOML), 1, 0, "preop", allow_plugins=True)
    log, s = res.log, res.summary
    assert s["outcome"] == "reached" and s["stop_reason"] == "trajectory_end"
    ins = log["phase"] == 0  # the insertion's rows (the dwell and the retraction follow)
    err = np.linalg.norm(log["tip"][ins, :3] - log["desired"][ins], axis=1)
    depth = log["joints"][ins, 0]
    assert np.nanmax(err[(depth > 29) & (depth < 32)]) > 0.9  # the disturbance
    assert np.nanmax(err[depth > 70]) < 0.1  # corrected (the last tick holds: no desired point)


def test_the_example_sweep_runs_both_planners(tmp_path):
    out = tmp_path / "sweep"
    rc = main(["sweep", str(EXAMPLES / "straight_then_arc-sweep.toml"), "--workers", "2", "--out", str(out),
               "--progress", "off", "--allow-plugins"])
    assert rc == 0
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 2 and (df["status"] == "ok").all() and (df["outcome"] == "reached").all()
    classes = df["planner.class"].tolist()
    assert classes[0] == "ccs_mj.planning.protocol:RRTStarPlanner"
    assert classes[1] == f"{(EXAMPLES / 'straight_then_arc.py').resolve()}:StraightThenArc"  # next to the sweep file
    assert df["plugins.planner"].tolist() == classes


# --- the defaults are unchanged -----------------------------------------------------------------------


def _short(raw_edit: dict | None = None) -> S.Scenario:
    raw = copy.deepcopy(S.load("paper").raw)
    raw["planner"]["trees_static"] = 30
    raw["sim"]["max_time"] = 8.0
    raw.setdefault("controller", {})["safety"] = "tip"  # a plan with few trees (as tests/test_pin.py)
    for k, v in (raw_edit or {}).items():
        raw.setdefault(k.split(".")[0], {})[k.split(".")[1]] = v
    return S.from_dict(raw, source="short", name="short")


def test_a_default_scenario_uses_the_built_in_planner_and_the_builtin_by_path_gives_the_same_log():
    default = _short()
    assert type(planner_from_scenario(default)) is RRTStarPlanner
    by_path = _short({"planner.class": "ccs_mj.planning.protocol:RRTStarPlanner"})
    a, b = run(default, 1, 0, "intraop"), run(by_path, 1, 0, "intraop")  # no consent needed
    assert a.summary["replans"] + a.summary["replan_failures"] > 0 and "plugins" not in a.summary  # replans ran
    assert b.summary["plugins"] == {"planner": "ccs_mj.planning.protocol:RRTStarPlanner"}
    assert set(a.log) == set(b.log)
    for key in a.log:
        assert np.array_equal(a.log[key], b.log[key], equal_nan=True), key  # bit-identical


# --- bad paths ------------------------------------------------------------------------------------------

BAD_MODULE = '''
import math
import numpy as np
from ccs_mj.sim.cosim import Command
from ccs_mj.planning.result import PlanResult, Segment, Status, Trajectory

class NoReplan:
    def __init__(self, params):
        pass
    def plan(self, problem, rng):
        raise AssertionError("never called")

class WrongArity:
    def __init__(self, params):
        pass
    def plan(self, problem):
        raise AssertionError("never called")
    def replan(self, problem, rng, previous):
        raise AssertionError("never called")

class ReturnsNone:
    def __init__(self, params):
        pass
    def plan(self, problem, rng):
        return None
    def replan(self, problem, rng, previous):
        return None

class NaNCurvature:
    def __init__(self, params):
        pass
    def plan(self, problem, rng):
        p, t = problem.start.position, problem.start.tangent
        n = np.array([0.0, 1.0, 0.0])
        seg = Segment(p, t, p, t, n, math.nan, 0.0, 10.0)
        return PlanResult(Status.EXACT_SOLUTION, 0.0, 0, (Trajectory(True, 2, 1.0, 1, (seg,)),))
    def replan(self, problem, rng, previous):
        return self.plan(problem, rng)

class PlanRaises:
    def __init__(self, params):
        pass
    def plan(self, problem, rng):
        return 1 / 0
    def replan(self, problem, rng, previous):
        return 1 / 0

class Boom:
    def __init__(self, params):
        raise RuntimeError("boom")

class NoCommand:
    def __init__(self, ctx):
        pass

class BadCommand:
    def __init__(self, ctx):
        pass
    def command(self, tick):
        return Command(np.array([0.0, math.nan, 0.0]), np.zeros(3))

NOT_A_CLASS = 3
'''


@pytest.fixture
def scene(tmp_path: Path) -> Path:
    """A folder with the example scene, the example modules and the bad module."""
    for f in ("straight_then_arc.py", "pid_lateral.py"):
        shutil.copy(EXAMPLES / f, tmp_path / f)
    (tmp_path / "bad.py").write_text(BAD_MODULE)
    (tmp_path / "broken.py").write_text("import math\nthis is not python\n")
    return tmp_path


def _scenario(folder: Path, section: str, cls: str, options: str = "") -> Path:
    text = PLANNER_TOML.read_text().split("[planner]")[0]
    text += "[planner]\nreplan_interval_mm = 5.0\ntrees_static = 20\n"
    if section == "planner":
        text += f'class = "{cls}"\n{options}\n'
    else:
        text += f'\n[controller]\nclass = "{cls}"\n{options}\n'
    path = folder / "scene.toml"
    path.write_text(text)
    return path


BAD = [
    ("planner", "no_such_module_xyz:Planner", "", "no module named 'no_such_module_xyz'"),
    ("planner", "nowhere.py:Planner", "", "no file nowhere.py"),
    ("planner", "straight_then_arc.py:StraightThenArcc", "", "did you mean 'StraightThenArc'"),
    ("planner", "broken.py:Planner", "", "importing"),
    ("planner", "bad.py:NOT_A_CLASS", "", "not a class or function"),
    ("planner", "bad.py:NoReplan", "", "has no method replan()"),
    ("planner", "bad.py:WrongArity", "", "WrongArity.plan must take 2 argument(s)"),
    ("planner", "bad.py:Boom", "", "building it failed: RuntimeError: boom"),
    ("planner", "straight_then_arc.py:StraightThenArc", "options = { plane = 3 }", "unexpected keyword argument"),
    ("planner", "bad.py:ReturnsNone", "", "plan() returned an unusable result: returned a NoneType"),
    ("planner", "bad.py:NaNCurvature", "", "curvature must be a finite number > 0"),
    ("planner", "bad.py:PlanRaises", "", "plan() raised ZeroDivisionError: division by zero (at bad.py:"),
    ("planner", "no-colon", "", "must be \"module.path:Attribute\""),
    ("controller", "bad.py:NoCommand", "", "has no method command()"),
    ("controller", "pid_lateral.py:PIDLateral", "options = { kp = -1.0 }", "gains must be >= 0"),
    ("controller", "pid_lateral.py:PIDLateral", "options = { gain = 1.0 }", "unexpected keyword argument 'gain'"),
]


@pytest.mark.parametrize(("section", "cls", "options", "message"), BAD, ids=[b[1] + b[2] for b in BAD])
def test_a_bad_plugin_is_refused_before_the_simulation(scene, capsys, section, cls, options, message):
    out = scene / "out"
    rc = main(["run", "--scenario", str(_scenario(scene, section, cls, options)), "--case", "preop", "--no-video",
               "--out", str(out), "--allow-plugins"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "Traceback" not in err
    assert re.search(rf"\[{section}(\.|\] )class", err) and "scene.toml" in err  # the file and the key
    assert message in err
    assert not (out / "log.npz").exists()  # nothing was simulated


def test_a_controller_returning_garbage_stops_the_run_with_a_message(scene, capsys):
    rc = main(["run", "--scenario", str(_scenario(scene, "controller", "bad.py:BadCommand")), "--case", "preop",
               "--no-video", "--out", str(scene / "out"), "--allow-plugins"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    assert "[controller] class = \"bad.py:BadCommand\"" in err and "q_ref" in err and "tick 0" in err


def test_a_typo_in_the_plugin_keys_suggests_the_right_one(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(PLANNER_TOML.read_text().replace("class = ", "clas = "))
    assert main(["run", "--scenario", str(path), "--no-video", "--out", str(tmp_path / "o")]) == 2
    assert "did you mean 'class'" in " ".join(capsys.readouterr().err.split())  # wrapped by path length


def test_plugin_options_on_the_cli_and_open_loop(tmp_path, capsys):
    base = ["run", "--scenario", str(PLANNER_TOML), "--no-video", "--out", str(tmp_path / "o")]
    assert main([*base, "--open-loop", "2,0", "--planner-class", "x:Y"]) == 2
    assert "closed-loop cases" in capsys.readouterr().err
    assert main([*base, "--controller-class", "nocolon"]) == 2
    assert "--controller-class" in capsys.readouterr().err


def test_a_sweep_with_a_bad_class_is_refused_before_any_job(scene, capsys):
    sweep = scene / "sw.toml"
    sweep.write_text(f'scenario = "{PLANNER_TOML}"\ncases = ["preop"]\nmode = "zip"\n\n[overrides]\n'
                     '"planner.class" = ["straight_then_arc.py:StraightThenArc", "bad.py:NoReplan"]\n'
                     '"planner.options" = [{}, {}]\n')
    out = scene / "out"
    assert main(["sweep", str(sweep), "--workers", "1", "--out", str(out), "--progress", "off",
                 "--allow-plugins"]) == 2
    err = capsys.readouterr().err
    assert "sw.toml" in err and "bad.py:NoReplan" in err and "has no method replan()" in err
    assert "Traceback" not in err
    assert not (out / "results.parquet").exists()


def test_the_minimal_planner_of_the_docs_works():
    """The ``OneArc`` example of docs/plugins.md, executed as written: a usable plan that passes the checker."""
    from ccs_mj.planning.params import PlannerParams
    from ccs_mj.planning.problem import StartState, make_problem

    doc = (Path(__file__).resolve().parents[1] / "docs" / "plugins.md").read_text()
    code = doc.split("## A minimal planner")[1].split("```python")[1].split("```")[0]
    ns: dict = {}
    exec(compile(code, "docs/plugins.md", "exec"), ns)  # noqa: S102 (our own documentation)
    params = PlannerParams()
    planner = ns["OneArc"](params)
    assert isinstance(planner, Planner)
    problem = make_problem(StartState.make(np.zeros(3), np.array([1.0, 0.0, 0.0])), np.array([120.0, 15.0, -10.0]))
    res = planner.plan(problem, np.random.default_rng(0))
    assert plan_problems(res, problem) == []
    assert check_trajectory(res.best_trajectory, problem, params).ok
    blocked = make_problem(problem.start, problem.goal, obstacles=np.array([[60.0, 3.75, -2.5]]), radii=np.array([5.0]))
    assert planner.plan(blocked, np.random.default_rng(0)).best is None
