"""Capture the intraoperative replans of Case II runs, replay them under any version of the code.

This is the A/B harness of docs/perf.md. It gives load-robust CPU times and bitwise identity checks
of planner changes.

    python benchmarks/replay_replans.py capture paper.pkl              # paper, targets 1-3, seeds 0-2
    python benchmarks/replay_replans.py capture suite.pkl --suite 10   # 10 medium-suite scenes
    python benchmarks/replay_replans.py replay paper.pkl a.json        # this checkout
    PYTHONPATH=/path/to/other/checkout python benchmarks/replay_replans.py replay paper.pkl b.json
    python benchmarks/replay_replans.py compare a.json b.json          # same results?

``capture`` records every ``plan_intraop`` call of the runs: problem, parameters, the generator's
state before the call, and the previous trajectory. ``replay`` runs them again from those states.
It also plans 6 static plans (paper, targets 1-3 × seeds 0-1, 200 trees). It prints the CPU time
(``time.process_time``) per replan (p50, p99, total) and the motion-validity checks per replan.
It writes a sha256 fingerprint of every result (status, every tree's iterations, nodes, cost and
segments, and the generator's state after the call) to a JSON file. Alternate replays of two
checkouts (A, B, A, B, ...) on a shared machine. Pickles are only read from files you wrote.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import pickle
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def fingerprint(res: Any, rng: np.random.Generator | None = None) -> str:
    """sha256 of a PlanResult (status, best, every trajectory and segment) and of ``rng``'s state."""
    h = hashlib.sha256(repr((res.status.value, res.best)).encode())
    for t in res.trajectories:
        h.update(repr((t.valid, t.nodes, t.cost, t.iterations, t.rewires, t.kind)).encode())
        for s in t.segments:
            for v in (s.start, s.start_tangent, s.end, s.end_tangent, s.normal):
                h.update(np.asarray(v, float).tobytes())
            h.update(repr((s.curvature, s.plane_angle, s.length, s.rotation, s.cost)).encode())
    if rng is not None:
        h.update(repr(rng.bit_generator.state).encode())
    return h.hexdigest()


def capture(out: Path, suite: int | None, seeds: int) -> None:
    """Run the Case II runs and pickle every replan's inputs to ``out``."""
    import ccs_mj.planning.protocol as tracker  # RRTStarPlanner.replan calls this module's plan_intraop
    from ccs_mj.app.runner import run_closed_loop
    from ccs_mj.core.runlog import atomic_write_bytes
    from ccs_mj.scenario.schema import load
    from ccs_mj.scenario.suite import generate

    plan = tracker.plan_intraop
    calls: list[dict] = []

    def recorded(problem: Any, params: Any, rng: np.random.Generator, previous: Any) -> Any:
        calls.append({"problem": problem, "params": params, "rng_state": copy.deepcopy(rng.bit_generator.state),
                      "previous": previous})
        return plan(problem, params, rng, previous)

    tracker.plan_intraop = recorded
    try:
        if suite:
            with tempfile.TemporaryDirectory() as tmp:
                generate("medium", 100, 0, Path(tmp))
                for p in sorted(Path(tmp).glob("medium-*.toml"))[:: max(1, 100 // suite)][:suite]:
                    run_closed_loop(load(str(p)), 1, 0, "intraop", np.random.default_rng(0))
        else:
            sc = load("paper")
            for target in (1, 2, 3):
                for seed in range(seeds):
                    run_closed_loop(sc, target, seed, "intraop", np.random.default_rng(seed))
    finally:
        tracker.plan_intraop = plan
    atomic_write_bytes(out, pickle.dumps(calls))
    print(f"captured {len(calls)} replans to {out}")


def replay(src: Path, out: Path) -> None:
    """Replay the replans of ``src`` and 6 static plans; print the CPU times, write fingerprints to ``out``."""
    import ccs_mj
    from ccs_mj.app.assembly import problem_from_scenario
    from ccs_mj.core.runlog import atomic_write_json
    from ccs_mj.planning import validity
    from ccs_mj.planning.intraop import plan_intraop
    from ccs_mj.planning.rrtstar import plan_static
    from ccs_mj.scenario.schema import load

    calls = pickle.loads(Path(src).read_bytes())
    count = [0]
    motion = validity.Validator.motion

    def counted(self: Any, *a: Any, **kw: Any) -> Any:
        count[0] += 1
        return motion(self, *a, **kw)

    ms, checks, fps = [], [], []
    for c in calls:
        rng = np.random.default_rng()
        rng.bit_generator.state = c["rng_state"]
        validity.Validator.motion = counted
        c0 = count[0]
        t0 = time.process_time()
        try:
            res = plan_intraop(c["problem"], c["params"], rng, c["previous"])
        finally:
            validity.Validator.motion = motion
        ms.append(1e3 * (time.process_time() - t0))
        checks.append(count[0] - c0)
        fps.append(fingerprint(res, rng))
    sc = load("paper")
    static_s, static_fp = [], []
    for target in (1, 2, 3):
        prob = problem_from_scenario(sc, target)
        for seed in (0, 1):
            t0 = time.process_time()
            res = plan_static(prob, sc.planner, np.random.default_rng(seed), trees=200)
            static_s.append(time.process_time() - t0)
            static_fp.append(fingerprint(res))
    t = np.array(ms)
    print(f"{ccs_mj.__file__}: {t.size} replans, CPU p50 {np.median(t):.2f} ms, p99 {np.percentile(t, 99):.2f} ms, "
          f"total {t.sum() / 1e3:.2f} s; validity checks per replan mean {np.mean(checks):.1f}, "
          f"p99 {np.percentile(checks, 99):.0f}; static plan (200 trees) median {np.median(static_s):.3f} s CPU")
    atomic_write_json(out, {"code": ccs_mj.__file__, "replan_ms": ms, "checks": checks, "replan_fp": fps,
                            "static_s": static_s, "static_fp": static_fp})


def compare(a: Path, b: Path) -> bool:
    """Whether two replays gave the same results; prints the counts of differing results."""
    x, y = (json.loads(Path(p).read_text()) for p in (a, b))
    dr = sum(u != v for u, v in zip(x["replan_fp"], y["replan_fp"], strict=True))
    ds = sum(u != v for u, v in zip(x["static_fp"], y["static_fp"], strict=True))
    print(f"{len(x['replan_fp'])} replans: {dr} differ; {len(x['static_fp'])} static plans: {ds} differ")
    return dr == 0 and ds == 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("out", type=Path)
    c.add_argument("--suite", type=int, default=None, help="medium-suite scenes instead of the paper scenario")
    c.add_argument("--seeds", type=int, default=3, help="paper: seeds 0..N-1 for each target (default 3)")
    r = sub.add_parser("replay")
    r.add_argument("src", type=Path)
    r.add_argument("out", type=Path)
    k = sub.add_parser("compare")
    k.add_argument("a", type=Path)
    k.add_argument("b", type=Path)
    args = ap.parse_args()
    if args.cmd == "capture":
        capture(args.out, args.suite, args.seeds)
    elif args.cmd == "replay":
        replay(args.src, args.out)
    else:
        raise SystemExit(0 if compare(args.a, args.b) else 1)


if __name__ == "__main__":
    main()
