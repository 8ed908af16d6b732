"""A plugin's code cannot end or hang a run: ``sys.exit()`` is a clear error, and a plugin planner has a
wall-clock budget per call (``[planner] time_budget_s``) that the built-in planner never depends on."""

from __future__ import annotations

import copy
import json
import time
from pathlib import Path

import numpy as np
import pytest

from ccs_mj.app.plugins import OVER_BUDGET, CheckedPlanner
from ccs_mj.app.runner import run
from ccs_mj.cli.entry import main
from ccs_mj.planning.params import PlannerParams
from ccs_mj.planning.problem import StartState, make_problem
from ccs_mj.planning.result import PlanResult, Status
from ccs_mj.scenario import schema as S

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

PLUGINS = '''
import sys
from ccs_mj.planning.protocol import RRTStarPlanner


class Exits(RRTStarPlanner):
    def plan(self, problem, rng):
        sys.exit(0)

'''


def _scene(folder: Path, cls: str, extra: str = "") -> Path:
    text = (EXAMPLES / "straight_then_arc.toml").read_text().split("[planner]")[0]
    text += f'[planner]\ntrees_static = 10\nclass = "{cls}"\n{extra}\n[sim]\nmax_time = 2.0\n'
    path = folder / "scene.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("where", ["import", "plan"])
def test_a_plugin_calling_sys_exit_is_a_clear_error(tmp_path, capsys, where):
    if where == "import":
        (tmp_path / "exits.py").write_text("import sys\nsys.exit(0)\n")
        path = _scene(tmp_path, "exits.py:Anything")
    else:
        (tmp_path / "exits.py").write_text(PLUGINS)
        path = _scene(tmp_path, "exits.py:Exits")
    rc = main(["run", "--scenario", str(path), "--case", "preop", "--no-video", "--out", str(tmp_path / "o"),
               "--allow-plugins"])
    err = " ".join(capsys.readouterr().err.split())
    assert rc == 2 and "Traceback" not in err
    assert '[planner] class = "exits.py:' in err and "called sys.exit(0) (at exits.py:" in err


SLOW = '''

class SlowReplans(StraightThenArc):
    """The example planner, but every replan sleeps 1 s first."""

    def replan(self, problem, rng, previous):
        time.sleep(1.0)
        return super().replan(problem, rng, previous)
'''


def test_a_planner_over_its_budget_is_a_failed_replan_with_its_reason(tmp_path):
    (tmp_path / "slow.py").write_text((EXAMPLES / "straight_then_arc.py").read_text() + SLOW)
    # 4 bending planes: the preoperative plan takes about 0.05 s, well within the budget of 0.5 s
    path = _scene(tmp_path, "slow.py:SlowReplans", "options = { planes = 4 }\nreplan_interval_mm = 0.5\n"
                  "time_budget_s = 0.5\n")
    res = run(S.load(path), 1, 0, "intraop", allow_plugins=True)
    s = res.summary
    assert s["replans"] == 0 and s["replan_failures"] >= 2  # every replan slept 1 s: all discarded
    assert s["replan_failure_reasons"] == {OVER_BUDGET: s["replan_failures"]}
    assert s["inserted_length_mm"] > 1.0 and res.log["tip"].shape[0] > 100  # the run went on, tracking the plan


def test_a_cooperative_planner_polls_its_termination_condition():
    """``should_stop`` turns True before the budget ends, so a planner that polls it is in time."""

    class Polls:
        calls: list[float] = []

        def plan(self, problem, rng, should_stop=None):
            t0 = time.perf_counter()
            while not should_stop():
                time.sleep(0.002)
            self.calls.append(time.perf_counter() - t0)
            return PlanResult(Status.NO_SOLUTION, 0.0, None, ())

        def replan(self, problem, rng, previous):  # no keyword: an old plugin's method, called as before
            return PlanResult(Status.NO_SOLUTION, 0.0, None, ())

    inner = Polls()
    checked = CheckedPlanner(inner, "test", budget_s=1.0)
    problem = make_problem(StartState.make(np.zeros(3), np.array([1.0, 0.0, 0.0])), np.array([100.0, 5.0, 0.0]))
    res = checked.plan(problem, np.random.default_rng(0))
    assert "failure_reason" not in res.info  # returned in time: its own result, not discarded
    assert 0.5 < inner.calls[0] <= 1.0 and checked.overruns == 0
    assert checked.replan(problem, np.random.default_rng(0), None).status is Status.NO_SOLUTION


def _short(planner: dict) -> S.Scenario:
    raw = copy.deepcopy(S.load("paper").raw)
    raw["planner"].update(trees_static=30, **planner)
    raw["sim"]["max_time"] = 8.0
    raw.setdefault("controller", {})["safety"] = "tip"
    return S.from_dict(raw, source="short", name="short")


def test_the_built_in_planner_never_depends_on_the_budget():
    """A budget no replan can meet changes nothing for the built-in planner, by default or by its path."""
    ref = run(_short({}), 1, 0, "intraop")
    assert ref.summary["replans"] + ref.summary["replan_failures"] > 0  # replans ran
    for planner in ({"time_budget_s": 1e-6},
                    {"time_budget_s": 1e-6, "class": "ccs_mj.planning.protocol:RRTStarPlanner"}):
        res = run(_short(planner), 1, 0, "intraop")
        assert OVER_BUDGET not in res.summary["replan_failure_reasons"]
        for key in ref.log:
            assert np.array_equal(ref.log[key], res.log[key], equal_nan=True), (planner, key)


def test_the_budget_is_validated():
    with pytest.raises(S.ScenarioError, match="time_budget_s"):
        _short({"time_budget_s": 0.0})
    assert PlannerParams().time_budget_s == 10.0
    json.dumps(PlannerParams().time_budget_s)
