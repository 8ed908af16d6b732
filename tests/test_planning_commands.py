"""CLI hooks: plan.json, error exits, experiments deterministic regardless of workers."""

import argparse
import json

import pytest

from ccs_mj.cli import plan_command as commands
from ccs_mj.experiments.planners import run_experiment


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


def _reference_rows(name: str, values: list, repeats: int, trees: int, seed: int) -> list[dict]:
    """Fig. 6-7 rows computed directly with plan_static, independently of the sweep machinery:
    plan i (setting-major, then repeat) uses default_rng([seed, i])."""
    from dataclasses import replace

    import numpy as np

    from ccs_mj.app.assembly import problem_from_scenario
    from ccs_mj.planning.rrtstar import plan_static
    from ccs_mj.scenario.schema import load

    sc = load("paper")
    prob = problem_from_scenario(sc, 1)
    key = {"max-iteration": "max_iterations", "goal-bias": "goal_bias"}.get(name)
    rows, i = [], 0
    for v in values:
        variant = v if name == "planners" else "proposed"
        params = sc.planner if key is None else replace(sc.planner, **{key: v})
        per = []
        for _ in range(repeats):
            r = plan_static(prob, params, np.random.default_rng([seed, i]), variant=variant, trees=trees)
            i += 1
            ok = [t for t in r.trajectories if t.valid]
            per.append((len(ok) / len(r.trajectories), np.mean([t.nodes for t in ok]) if ok else None))
        nodes = [n for _, n in per if n is not None]
        rows.append({"success_rate": float(np.mean([s for s, _ in per])),
                     "nodes": float(np.mean(nodes)) if nodes else None})
    return rows


def test_experiments_equal_direct_plans() -> None:
    """`experiment planners|goal-bias` (run as sweeps) give the numbers of plain plan_static calls."""
    for name, values, setting in (("planners", ["proposed", "conventional"], ["proposed", "conventional"]),
                                  ("goal-bias", [b / 100 for b in range(5, 51, 5)], list(range(5, 51, 5)))):
        res = run_experiment(name, repeats=2, trees=4, seed=5)
        assert [r["setting"] for r in res["rows"]] == setting
        ref = _reference_rows(name, values, 2, 4, 5)
        for mine, want in zip(res["rows"], ref, strict=True):
            assert mine["success_rate"] == pytest.approx(want["success_rate"], abs=1e-12)
            assert (mine["nodes"] is None) == (want["nodes"] is None)
            if want["nodes"] is not None:
                assert mine["nodes"] == pytest.approx(want["nodes"], abs=1e-12)
        assert len(res["raw"]) == 2 * len(values)


def test_experiment_resumes_from_its_sweep_folder(tmp_path) -> None:
    """A rerun into the same --out plans nothing new and gives the same rows."""
    a = run_experiment("planners", repeats=1, trees=3, out_dir=tmp_path)
    assert (tmp_path / "sweep" / "results.parquet").exists()
    b = run_experiment("planners", repeats=1, trees=3, out_dir=tmp_path)
    strip = [{k: v for k, v in r.items() if k != "time_s"} for r in a["rows"]]
    assert strip == [{k: v for k, v in r.items() if k != "time_s"} for r in b["rows"]]
    assert [r["time_s"] for r in a["rows"]] == [r["time_s"] for r in b["rows"]]  # kept rows, not recomputed


def test_max_iteration_experiment_is_the_paper_grid() -> None:
    from ccs_mj.experiments.planners import experiment_sweep
    from ccs_mj.experiments.sweep.jobs import expand

    jobs = expand(experiment_sweep("max-iteration", repeats=3, trees=7, seed=2))
    assert [dict(j.params)["planner.max_iterations"] for j in jobs] == [m for m in range(10, 101, 10) for _ in range(3)]
    assert [j.job for j in jobs] == list(range(30))
    assert {(j.seed, j.trees, j.variant) for j in jobs} == {(2, 7, "proposed")}
