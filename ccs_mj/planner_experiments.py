"""Planner experiments of paper §5.2 (Fig. 6-7): planners, max-iteration, goal-bias.

Each experiment is a list of independent tasks (setting × repeat); task k of an experiment
uses ``numpy.random.default_rng([seed, k])``, so the numbers do not depend on how many worker
processes run the tasks (timings of course do).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ccs_mj.assembly import problem_from_scenario
from ccs_mj.errors import UserError
from ccs_mj.planning.rrtstar import plan_static
from ccs_mj.plotting import pyplot, save_figure
from ccs_mj.scenario import load

# What the paper reports (§5.2, Fig. 6-7); None where it gives only a chart.
PAPER = {
    "planners": {"proposed": {"nodes": 3.73}, "conventional": {"nodes": "≈ 2 × proposed (≈ 7.5)"}},
    "max-iteration": "maxIteration = 40 chosen: success rate almost saturated, time and mean iterations acceptable",
    "goal-bias": "P_threshold = 15 % chosen; large values lose the exploration of unknown space",
}


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """One plan of ``task['trees']`` trees; returns the Fig. 6-7 metrics (picklable, top level)."""
    sc = load(task["scenario"])
    base = sc.planner
    params = replace(base, **task.get("overrides", {}))
    prob = problem_from_scenario(sc, task["target"])
    rng = np.random.default_rng([task["seed"], task["index"]])
    t0 = time.perf_counter()
    r = plan_static(prob, params, rng, variant=task["variant"], trees=task["trees"])
    dt = time.perf_counter() - t0
    valid = [t for t in r.trajectories if t.valid]
    return {
        "setting": task["setting"], "variant": task["variant"], "repeat": task["repeat"],
        "success_rate": len(valid) / max(1, len(r.trajectories)),
        "nodes": float(np.mean([t.nodes for t in valid])) if valid else None,
        "cost": float(np.mean([t.cost for t in valid])) if valid else None,
        "best_cost": float(min(t.cost for t in valid)) if valid else None,
        "iterations": float(np.mean([t.iterations for t in valid])) if valid else None,
        "time_s": dt, "rewires": int(r.info.get("rewires", 0)),
    }


def _run_all(tasks: list[dict[str, Any]], workers: int) -> list[dict[str, Any]]:
    if workers <= 1:
        return [run_task(t) for t in tasks]
    with ProcessPoolExecutor(max_workers=workers) as ex:
        return list(ex.map(run_task, tasks))


def _mean(xs: list[Any]) -> float | None:
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else None


def _std(xs: list[Any]) -> float | None:
    """Sample standard deviation (ddof = 1) over the repeats that have a value; None below two."""
    xs = [x for x in xs if x is not None]
    return float(np.std(xs, ddof=1)) if len(xs) >= 2 else None


SPREAD_METRICS = ("success_rate", "nodes", "cost", "best_cost", "iterations", "time_s")


def spread(res: dict[str, Any]) -> list[dict[str, Any]]:
    """Per row of ``res["rows"]``: ``repeats`` (plans of that setting) and the sample standard deviation
    over them of every metric of :data:`SPREAD_METRICS` (None where fewer than two plans have a value)."""
    out = []
    for row in res["rows"]:
        rs = [r for r in res["raw"] if r["setting"] == row["setting"]]
        out.append({"repeats": len(rs), **{k: _std([r[k] for r in rs]) for k in SPREAD_METRICS}})
    return out


def build_tasks(name: str, scenario: str, target: int, seed: int, repeats: int, trees: int) -> list[dict]:
    """The task list of experiment ``name`` (``planners``, ``max-iteration``, ``goal-bias``)."""
    if name == "planners":
        settings = [(v, v, {}) for v in ("proposed", "conventional")]
    elif name == "max-iteration":
        settings = [(m, "proposed", {"max_iterations": m}) for m in range(10, 101, 10)]
    elif name == "goal-bias":
        settings = [(b, "proposed", {"goal_bias": b / 100}) for b in range(5, 51, 5)]
    else:
        raise ValueError(f"unknown experiment {name!r}")
    tasks = []
    for setting, variant, ov in settings:
        for rep in range(repeats):
            tasks.append({"setting": setting, "variant": variant, "overrides": ov, "repeat": rep,
                          "scenario": scenario, "target": target, "seed": seed, "index": len(tasks),
                          "trees": trees})
    return tasks


def run_experiment(name: str, *, scenario: str = "paper", target: int = 1, seed: int = 0, repeats: int = 5,
                   trees: int = 100, workers: int = 1) -> dict[str, Any]:
    """Run experiment ``name``: per setting, means over ``repeats`` plans of ``trees`` trajectories
    (``rows``; every plan's own metrics in ``raw``, from which :func:`spread` gives the standard deviations)."""
    tasks = build_tasks(name, scenario, target, seed, repeats, trees)
    raw = _run_all(tasks, workers)
    rows = []
    for setting in dict.fromkeys(t["setting"] for t in tasks):
        rs = [r for r in raw if r["setting"] == setting]
        rows.append({
            "setting": setting, "variant": rs[0]["variant"],
            "success_rate": _mean([r["success_rate"] for r in rs]),
            "nodes": _mean([r["nodes"] for r in rs]), "cost": _mean([r["cost"] for r in rs]),
            "best_cost": _mean([r["best_cost"] for r in rs]),
            "iterations": _mean([r["iterations"] for r in rs]),
            "time_s": _mean([r["time_s"] for r in rs]), "rewires": int(sum(r["rewires"] for r in rs)),
        })
    return {"experiment": name, "scenario": scenario, "target": target, "seed": seed, "repeats": repeats,
            "trajectories_per_repeat": trees, "rows": rows, "raw": raw, "paper": PAPER[name]}


def _fmt(x: Any, nd: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{nd}f}"
    return str(x)


def to_markdown(res: dict[str, Any]) -> str:
    """Markdown table of ``res`` beside what the paper reports."""
    name = res["experiment"]
    key = {"planners": "planner", "max-iteration": "maxIteration", "goal-bias": "P_threshold [%]"}[name]
    lines = [f"# Experiment `{name}` — scenario {res['scenario']}, target {res['target']}, seed {res['seed']}",
             "", f"{res['repeats']} repeats × {res['trajectories_per_repeat']} trajectories; means over repeats; "
             "time = wall time for one set of trajectories.", "",
             f"| {key} | success rate | mean nodes | mean cost | mean best cost | mean iterations | time [s] |"
             + (" paper |" if name == "planners" else ""),
             "|---|---|---|---|---|---|---|" + ("---|" if name == "planners" else "")]
    for r in res["rows"]:
        row = (f"| {r['setting']} | {_fmt(r['success_rate'])} | {_fmt(r['nodes'], 2)} | {_fmt(r['cost'])} | "
               f"{_fmt(r['best_cost'])} | {_fmt(r['iterations'], 1)} | {_fmt(r['time_s'])} |")
        if name == "planners":
            row += f" nodes {PAPER['planners'][r['setting']]['nodes']} |"
        lines.append(row)
    if name != "planners":
        lines += ["", f"Paper: {res['paper']}."]
    return "\n".join(lines) + "\n"


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON to ``path`` via a temporary file and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=1)
    os.replace(tmp, path)


def write_text_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def plot_figure(res: dict[str, Any]) -> Any:
    """The experiment's chart (matplotlib ``Figure``): per metric the mean over repeats per setting,
    with error bars of ± one sample standard deviation over the repeats (none with a single repeat)."""
    plt = pyplot(f"the {res['experiment']} chart")
    rows = res["rows"]
    metrics = [("success_rate", "success rate"), ("nodes", "mean nodes"), ("cost", "mean cost"),
               ("time_s", "time [s]")]
    if res["experiment"] != "planners":
        metrics = [("success_rate", "success rate"), ("time_s", "time [s]"), ("iterations", "mean iterations")]
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.2))
    xs = [str(r["setting"]) for r in rows]
    sd = spread(res)
    for ax, (k, label) in zip(axes, metrics, strict=True):
        ys = np.array([r[k] if r[k] is not None else np.nan for r in rows], float)
        err = np.array([d[k] if d[k] is not None else 0.0 for d in sd], float)
        if res["experiment"] == "planners":
            ax.bar(xs, np.nan_to_num(ys), yerr=err, capsize=4, color=["gold", "seagreen"][:len(xs)])
        else:
            ax.errorbar(xs, ys, yerr=err, fmt="o-", capsize=3, ms=4)
            ax.tick_params(axis="x", labelrotation=45)
        ax.set_title(label)
        ax.set_xlabel({"planners": "planner", "max-iteration": "maxIteration",
                       "goal-bias": "P_threshold [%]"}.get(res["experiment"], "setting"))
    n = sorted({d["repeats"] for d in sd})
    fig.suptitle(f"{res['experiment']} ({res['scenario']}, target {res['target']}): mean ± std over "
                 f"{'/'.join(map(str, n))} repeats of {res['trajectories_per_repeat']} trajectories", fontsize=10)
    fig.tight_layout()
    return fig


def plot(res: dict[str, Any], path: Path) -> str | None:
    """Write the PNG chart (:func:`plot_figure`) atomically; None on success, or a message when matplotlib
    is missing."""
    try:
        fig = plot_figure(res)
    except UserError as exc:
        return f"skipped the PNG chart: {exc}"
    try:
        save_figure(fig, path)
    finally:
        pyplot("the chart").close(fig)
    return None
