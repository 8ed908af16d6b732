"""OMPL peer benchmark: our RRT* (Algorithm 1) vs OMPL's control planners on the same problems.

Run ``python benchmarks/bench_ompl.py [--quick] [--budget 1,10] [--json FILE]`` (``ccs-mj bench
--peer ompl`` runs it in a subprocess). Needs ``pip install ompl`` (the ``ompl`` extra).
Problems: the paper scenario's 3 targets + random problems (``planning.problem.random_problem``).
Per problem and planner, in the same run: success within the budget, time to first solution,
path cost by our eq. 9, segments (= needle rotations + 1), and ours / OMPL ratios.
How the comparison is made fair: benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ccs_mj.app.assembly import problem_from_scenario
from ccs_mj.planning.params import PlannerParams
from ccs_mj.planning.peers.ompl import PlannerUnavailable, plan_ompl
from ccs_mj.planning.problem import Problem, random_problem
from ccs_mj.planning.rrtstar import plan_static
from ccs_mj.scenario.schema import load

OMPL_PLANNERS = ("rrt", "kpiece1", "est", "sst")


def problems(quick: bool) -> list[tuple[str, Problem, PlannerParams]]:
    sc = load("paper")
    prm = sc.planner
    out = [(f"paper t{i}", problem_from_scenario(sc, i), prm) for i in ((1,) if quick else (1, 2, 3))]
    out += [(f"random {s}", random_problem(s), PlannerParams()) for s in ((3,) if quick else (1, 2, 3))]
    return out


def ours(prob: Problem, prm: PlannerParams, seed: int, budget: float) -> dict[str, Any]:
    """Time to first valid tree (trees planned one at a time) and the 200-tree preoperative plan."""
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    first = None
    while time.perf_counter() - t0 < budget:
        r = plan_static(prob, prm, rng, trees=1)
        if r.best_trajectory is not None:
            first = time.perf_counter() - t0
            break
    full = plan_static(prob, prm, np.random.default_rng(seed), trees=prm.trees_static)
    best = full.best_trajectory
    ok = best is not None and full.time_s <= budget
    return {"planner": "ours", "success": ok, "time_first_s": first, "time_total_s": full.time_s,
            "cost": best.cost if best else None, "segments": len(best.segments) if best else None}


def _f(x: Any, nd: int = 3) -> str:
    return "–" if x is None else f"{x:.{nd}f}" if isinstance(x, float) else str(x)


def run(quick: bool = False, budgets: tuple[float, ...] | None = None, seed: int = 1) -> tuple[list[dict], str]:
    """Rows {name, value, unit, target, holds} and a per-problem text table."""
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_ERROR)
    ou.RNG.setSeed(seed)
    budgets = budgets or ((0.3,) if quick else (1.0, 10.0))
    results: list[dict[str, Any]] = []
    unavailable: dict[str, str] = {}
    for name, prob, prm in problems(quick):
        for b in budgets:
            results.append({"problem": name, "budget_s": b, **ours(prob, prm, seed, b)})
            for pl in OMPL_PLANNERS:
                if pl in unavailable or (b != budgets[0] and pl != "rrt"):
                    continue  # the long budget only for oc.RRT (time)
                try:
                    results.append({"problem": name, "budget_s": b, **plan_ompl(prob, prm, pl, b)})
                except PlannerUnavailable as exc:
                    unavailable[pl] = str(exc)
    lines = [f"{'problem':<10} {'budget':>6} {'planner':<8} {'ok':>3} {'t_first s':>9} {'cost':>7} {'segs':>5} "
             f"{'closest mm':>10} {'verified':>8}"]
    for r in results:
        lines.append(f"{r['problem']:<10} {r['budget_s']:>6.1f} {r['planner']:<8} {'y' if r['success'] else 'n':>3} "
                     f"{_f(r.get('time_first_s')):>9} {_f(r.get('cost')):>7} {_f(r.get('segments')):>5} "
                     f"{_f(r.get('closest_mm'), 1):>10} {_f(r.get('verified')):>8}")
    for pl, msg in unavailable.items():
        lines.append(f"{pl}: unavailable — {msg}")
    rows = []
    for b in budgets:
        for pl in ("ours", *OMPL_PLANNERS):
            rs = [r for r in results if r["planner"] == pl and r["budget_s"] == b]
            if not rs:
                continue
            sr = sum(r["success"] for r in rs) / len(rs)
            rows.append({"name": f"peer {pl}: success within {b:g} s ({len(rs)} problems)", "value": 100 * sr,
                         "unit": "%", "target": "info", "holds": None})
            tf = [r["time_first_s"] for r in rs if r.get("time_first_s") is not None]
            if tf:
                rows.append({"name": f"peer {pl}: time to first solution (median, {b:g} s budget)",
                             "value": float(np.median(tf)), "unit": "s", "target": "info", "holds": None})
            if pl != "ours":
                pairs = [(o, r) for r in rs if r.get("cost") is not None for o in results
                         if o["planner"] == "ours" and o["problem"] == r["problem"] and o["budget_s"] == b
                         and o.get("cost") is not None]
                if pairs:
                    cr = float(np.median([o["cost"] / r["cost"] for o, r in pairs]))
                    sg = float(np.median([o["segments"] / r["segments"] for o, r in pairs]))
                    rows.append({"name": f"peer cost ours/{pl} (median over {len(pairs)} solved)", "value": cr,
                                 "unit": "ratio", "target": "< 1", "holds": cr < 1})
                    rows.append({"name": f"peer segments ours/{pl}", "value": sg, "unit": "ratio", "target": "< 1",
                                 "holds": sg < 1})
                elif not math.isnan(sr):
                    rows.append({"name": f"peer cost ours/{pl}: OMPL solved none within {b:g} s", "value": None,
                                 "unit": "ratio", "target": "info", "holds": None})
    return rows, "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--budget", default=None, help="comma-separated time budgets [s] (default 1,10; quick 0.3)")
    ap.add_argument("--json", type=Path, default=None, help="write {rows, table, results} here")
    a = ap.parse_args()
    try:
        import ompl  # noqa: F401
    except ImportError:
        print("bench_ompl: the OMPL peer needs the 'ompl' package: pip install -e '.[ompl]'", file=sys.stderr)
        return 3
    budgets = tuple(float(x) for x in a.budget.split(",")) if a.budget else None
    rows, table = run(a.quick, budgets)
    print(table)
    for r in rows:
        print(f"{r['name']:<60} {_f(r['value'])} {r['unit']}")
    if a.json:
        from ccs_mj.core.runlog import atomic_write_json

        atomic_write_json(a.json, {"rows": rows, "table": table})
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
