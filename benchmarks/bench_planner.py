"""Planner speed benchmarks (paper scenario): static 200-tree plan and intraoperative replans.

Run ``python benchmarks/bench_planner.py [--quick]``; ``run(quick)`` returns rows
{name, value, unit, target, holds} for ``ccs-mj bench``.
Targets: static plan with 200 trees <= 0.25 s; intraoperative replan (3 trees)
median < 5 ms, p99 < 20 ms, both for the plain replans along a planned path and for the motion-aware ones
(Case II conditions: eq. 23 motion, time-aware clearance, failed replans keep the old plan).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ccs_mj.app.assembly import problem_from_scenario
from ccs_mj.planning.intraop import plan_intraop
from ccs_mj.planning.params import PlannerParams
from ccs_mj.planning.problem import StartState
from ccs_mj.planning.rrtstar import plan_static
from ccs_mj.scenario.schema import load


def _parallel_rows(sc, quick: bool) -> list[dict]:
    """``[planner] parallel_trees``: the same 200 trees per seed on the cores and in one process."""
    import dataclasses
    import os

    from ccs_mj.core.workers import WORKER_ENV, available_cores

    prm = dataclasses.replace(sc.planner, parallel_trees=True)
    times: dict[str, list[float]] = {"cores": [], "one": []}
    for ti in (1, 2, 3):
        prob = problem_from_scenario(sc, ti)
        plan_static(prob, prm, np.random.default_rng(99), trees=20)  # start the pool outside the timing
        for rep in range(1 if quick else 3):
            times["cores"].append(plan_static(prob, prm, np.random.default_rng(rep), trees=200).time_s)
            os.environ[WORKER_ENV] = "1"  # as inside a sweep's worker: the same trees, in this process
            try:
                times["one"].append(plan_static(prob, prm, np.random.default_rng(rep), trees=200).time_s)
            finally:
                os.environ.pop(WORKER_ENV, None)
    cores, one = float(np.median(times["cores"])), float(np.median(times["one"]))
    n = available_cores()
    return [
        {"name": f"static plan, 200 trees, parallel_trees on {n} cores", "value": cores,
         "unit": "s", "target": "<= 0.25 s", "holds": cores <= 0.25},
        {"name": "  the same trees in one process (as in a sweep worker)", "value": one, "unit": "s",
         "target": "info", "holds": None},
        {"name": "  speed-up of parallel_trees", "value": one / cores, "unit": "x", "target": "info", "holds": None},
    ]


def run(quick: bool = False) -> list[dict]:
    """Measure; ``quick`` uses fewer repetitions."""
    sc = load("paper")
    prm = sc.planner
    rows = []
    static_times, prop_nodes, conv_nodes = [], [], []
    for ti in (1, 2, 3):
        prob = problem_from_scenario(sc, ti)
        for rep in range(1 if quick else 3):
            r = plan_static(prob, prm, np.random.default_rng(rep), trees=200)
            static_times.append(r.time_s)
            prop_nodes += [t.nodes for t in r.trajectories if t.valid]
        rc = plan_static(prob, prm, np.random.default_rng(0), variant="conventional", trees=100)
        conv_nodes += [t.nodes for t in rc.trajectories if t.valid]
    med = float(np.median(static_times))
    rows.append({"name": "static plan, 200 trees (median over targets)", "value": med, "unit": "s",
                 "target": "<= 0.25 s", "holds": med <= 0.25})
    rows.append({"name": "static planning rate", "value": 200 / med, "unit": "trees/s", "target": "> 200",
                 "holds": 200 / med > 200})
    rows += _parallel_rows(sc, quick)
    ratio = float(np.mean(prop_nodes) / np.mean(conv_nodes))
    rows.append({"name": "nodes proposed / conventional", "value": ratio, "unit": "ratio", "target": "< 1",
                 "holds": ratio < 1})
    # intraoperative: walk along the best trajectory in 1 mm steps with moving obstacles/target
    rng = np.random.default_rng(11)
    times, fails = [], 0
    n_runs = 1 if quick else 3
    for ti in range(1, 1 + n_runs):
        prob = problem_from_scenario(sc, ti)
        prev = plan_static(prob, prm, np.random.default_rng(ti), trees=200).best_trajectory
        depth = 0.0
        while prev is not None and depth < 170:
            seg = prev.segments[0]
            st = StartState.from_segment(seg, min(1.0, seg.length))
            depth = float(st.position[0])
            ph = depth / 25.0
            obs = prob.obstacle_centers + 2.0 * np.sin(ph) * np.array([0, 1.0, 0.5])
            tgt = prob.goal + 1.0 * np.sin(depth / 300.0) * np.array([0, 1.0, 0])
            p2 = prob.with_environment(obstacles_mm=obs, target_mm=tgt, start=st)
            if np.linalg.norm(st.position - tgt) < 5.0:
                break
            r = plan_intraop(p2, prm, rng, prev)
            times.append(r.time_s)
            if r.best is None:
                fails += 1
                break
            prev = r.best_trajectory
    t = np.array(times) * 1e3
    rows.append({"name": f"intraop replan median ({t.size} replans)", "value": float(np.median(t)), "unit": "ms",
                 "target": "< 5 ms", "holds": float(np.median(t)) < 5})
    rows.append({"name": "intraop replan p99", "value": float(np.percentile(t, 99)), "unit": "ms",
                 "target": "< 20 ms", "holds": float(np.percentile(t, 99)) < 20})
    rows.append({"name": "intraop replans without solution", "value": fails, "unit": "count", "target": "info",
                 "holds": True})
    rows += _motion_aware_replans(sc, prm, n_runs)
    return rows


def _state_along(traj, s: float) -> StartState | None:
    """Tip state at arc length ``s`` [mm] along ``traj``, None past its end."""
    for seg in traj.segments:
        if s <= seg.length:
            return StartState.from_segment(seg, s)
        s -= seg.length
    return None


def _motion_aware_replans(sc, prm: PlannerParams, n_runs: int) -> list[dict]:
    """Replans as in Case II: eq. 23 obstacle/target motion, the motion-aware clearance
    (``motion_from_environment`` at t = depth / speed) and a replan every 1 mm along the
    previous best trajectory. This is where the latency tail comes from (failed replans run
    every tree to max_iterations against the time-aware check)."""
    from ccs_mj.app.assembly import environment_from_scenario
    from ccs_mj.sensing.world_model import motion_from_environment

    times, fails = [], 0
    v = sc.needle.speed
    for ti in range(1, 1 + n_runs):
        env = environment_from_scenario(sc, ti, np.random.default_rng(ti))
        prob = problem_from_scenario(sc, ti)
        moving = prob.with_environment(motion=motion_from_environment(env, 0.0, v))
        prev = plan_static(moving, prm, np.random.default_rng(ti), trees=200).best_trajectory
        rng = np.random.default_rng(100 + ti)
        s_off = 1.0  # arc length along ``prev`` of the tip (a failed replan keeps the old plan)
        while prev is not None:
            st = _state_along(prev, s_off)
            if st is None or st.position[0] > 170:
                break
            t = float(st.position[0]) / v  # depth as time at speed v
            p2 = prob.with_environment(env.obstacle_positions(t), env.target_position(t), st,
                                       motion=motion_from_environment(env, t, v))
            if np.linalg.norm(st.position - p2.goal) < 5.0:
                break
            r = plan_intraop(p2, prm, rng, prev)
            times.append(r.time_s)
            if r.best is None:
                fails += 1
                s_off += 1.0
            else:
                prev, s_off = r.best_trajectory, 1.0
    if not times:
        return []
    t_ms = np.array(times) * 1e3
    med, p99 = float(np.median(t_ms)), float(np.percentile(t_ms, 99))
    return [
        {"name": f"motion-aware replan median ({t_ms.size} replans)", "value": med, "unit": "ms",
         "target": "< 5 ms", "holds": med < 5},
        {"name": "motion-aware replan p99", "value": p99, "unit": "ms", "target": "< 20 ms", "holds": p99 < 20},
        {"name": "motion-aware replan max", "value": float(t_ms.max()), "unit": "ms", "target": "info",
         "holds": True},
        {"name": "motion-aware replans without solution", "value": fails, "unit": "count", "target": "info",
         "holds": True},
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    t0 = time.perf_counter()
    for r in run(a.quick):
        print(f"{r['name']:<48} {r['value']:>10.3f} {r['unit']:<8} target {r['target']:<8} "
              f"{'OK' if r['holds'] else 'MISS'}")
    print(f"(benchmark wall time {time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
