"""Planner experiments of paper §5.2 (Fig. 6-7): planners, max-iteration, goal-bias.

Each experiment is the shipped plan sweep of the same name (``ccs_mj/experiments/sweeps/NAME.toml``) with the
command line's scenario, target, seed, repeats and trees: it runs through :mod:`ccs_mj.experiments.sweep`, so it
shows progress, resumes from ``OUT/sweep`` after an interruption and runs on Dask with ``--dask``.
Job i plans with ``numpy.random.default_rng([seed, i])`` (i = setting × repeats + repeat), so the
numbers do not depend on how many workers run the jobs (timings of course do).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from ccs_mj.core.errors import UserError
from ccs_mj.render.mpl import pyplot, save_figure

# What the paper reports (§5.2, Fig. 6-7); None where it gives only a chart.
PAPER = {
    "planners": {"proposed": {"nodes": 3.73}, "conventional": {"nodes": "≈ 2 × proposed (≈ 7.5)"}},
    "max-iteration": "maxIteration = 40 chosen: success rate almost saturated, time and mean iterations acceptable",
    "goal-bias": "P_threshold = 15 % chosen; large values lose the exploration of unknown space",
}
NAMES = tuple(PAPER)


def experiment_sweep(name: str, scenario: Any = "paper", target: int = 1, seed: int = 0, repeats: int = 5,
                     trees: int = 100) -> Any:
    """The sweep of experiment ``name``: the shipped sweep's settings (variants, overrides) with these
    scenario, target, seed, repeats and trees."""
    from ccs_mj.experiments import sweep
    if name not in PAPER:
        raise ValueError(f"unknown experiment {name!r}: one of {', '.join(NAMES)}")
    shipped = sweep.spec.load(name)
    overrides = {o.name: list(o.values) for o in shipped.overrides}
    return sweep.make(scenario, name=name, kind="plan", targets=[target], seeds=[seed],
                      plan={"variant": list(shipped.plan.variants), "trees": trees, "repeats": repeats},
                      overrides=overrides)


def run_experiment(name: str, *, scenario: Any = "paper", target: int = 1, seed: int = 0, repeats: int = 5,
                   trees: int = 100, workers: int = 1, out_dir: Path | None = None, dask: str | None = None,
                   progress: str | None = "off") -> dict[str, Any]:
    """Run experiment ``name``: per setting, means over ``repeats`` plans of ``trees`` trajectories.

    With ``out_dir``, the sweep folder is ``out_dir/sweep`` (a rerun skips the plans already there).
    Returns ``rows`` (per setting, :func:`ccs_mj.experiments.sweep.aggregate.experiment_rows`) and ``raw`` (one
    row per plan, the sweep's table).
    """
    from ccs_mj.experiments import sweep
    from ccs_mj.experiments.sweep.aggregate import _SETTINGS, experiment_rows

    sw = experiment_sweep(name, scenario, target, seed, repeats, trees)
    t0 = time.perf_counter()
    df = sweep.run(sw, out_dir=None if out_dir is None else Path(out_dir) / "sweep", workers=workers, dask=dask,
                   progress=progress)
    elapsed = time.perf_counter() - t0
    return {"experiment": name, "scenario": scenario if isinstance(scenario, str) else getattr(scenario, "name", "?"),
            "target": target, "seed": seed, "repeats": repeats, "trajectories_per_repeat": trees,
            "workers": workers, "time_s": elapsed, "rows": experiment_rows(df, name),
            "raw": [{**r, "setting": _SETTINGS[name](r)} for r in df.to_dict(orient="records")],
            "paper": PAPER[name]}


def _std(xs: list[Any]) -> float | None:
    """Sample standard deviation (ddof = 1) over the repeats that have a finite value; None below two."""
    xs = [float(x) for x in xs if x is not None and np.isfinite(float(x))]
    return float(np.std(xs, ddof=1)) if len(xs) >= 2 else None


SPREAD_METRICS = ("success_rate", "nodes", "cost", "best_cost", "iterations", "time_s")


def spread(res: dict[str, Any]) -> list[dict[str, Any]]:
    """Per row of ``res["rows"]``: ``repeats`` (plans of that setting) and the sample standard deviation
    over them of every metric of :data:`SPREAD_METRICS` (None where fewer than two plans have a value)."""
    out = []
    for row in res["rows"]:
        rs = [r for r in res["raw"] if r["setting"] == row["setting"]]
        out.append({"repeats": len(rs), **{k: _std([r.get(k) for r in rs]) for k in SPREAD_METRICS}})
    return out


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
