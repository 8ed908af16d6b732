"""CLI hooks: plan.json, error exits, experiments deterministic regardless of workers."""

import argparse
import json

from ccs_mj import plan_command as commands
from ccs_mj.planner_experiments import run_experiment


def _args(add, argv):
    p = argparse.ArgumentParser()
    add(p)
    return p.parse_args(argv)


def test_cmd_plan_writes_plan_json(tmp_path, capsys):
    a = _args(commands.add_plan_arguments, ["--trees", "20", "--out", str(tmp_path)])
    assert a.scenario == "paper" and a.target == 1 and a.seed == 0
    assert commands.cmd_plan(a) == 0
    data = json.loads((tmp_path / "plan.json").read_text())
    assert {"status", "time_s", "best", "trajectories"} <= set(data)
    seg = data["trajectories"][data["best"]]["segments"][0]
    assert {"start", "start_tangent", "end", "end_tangent", "curvature", "plane_angle", "length"} <= set(seg)
    assert "exact_solution" in capsys.readouterr().out


def test_bad_target_is_a_message_not_a_traceback(tmp_path, capsys):
    a = _args(commands.add_plan_arguments, ["--target", "7", "--out", str(tmp_path)])
    assert commands.cmd_plan(a) == 2
    err = capsys.readouterr().err
    assert "target 7" in err and "Traceback" not in err
    add, run = commands.EXPERIMENTS["planners"]
    assert run(_args(add, ["--target", "0", "--out", str(tmp_path)])) == 2


def test_experiment_same_numbers_regardless_of_workers(tmp_path):
    a = run_experiment("goal-bias", repeats=1, trees=4, workers=1, seed=3)
    b = run_experiment("goal-bias", repeats=1, trees=4, workers=2, seed=3)
    strip = [{k: v for k, v in r.items() if k != "time_s"} for r in a["rows"]]
    assert strip == [{k: v for k, v in r.items() if k != "time_s"} for r in b["rows"]]
    add, run = commands.EXPERIMENTS["max-iteration"]
    assert run(_args(add, ["--repeats", "1", "--trees", "3", "--out", str(tmp_path)])) == 0
    assert (tmp_path / "results.json").exists() and (tmp_path / "results.md").exists()
