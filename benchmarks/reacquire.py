"""Tip re-acquisition at clinical tracker noise: target errors against the same seed's perfect sensing.

    python benchmarks/reacquire.py                      # paper-clinical-tracker, target 1, seeds 0-5
    python benchmarks/reacquire.py --seeds 0-9 --target 2 --json out.json

Case II of ``paper-clinical-tracker`` (the paper scene, a third 3 mm disturbance at 155 mm, 30 mm of
path before the target; the tip seen through a 0.9 mm / 0.3° EM tracker at 40 Hz with 10 ms latency)
in three settings per seed: the same scene with a perfect tip sensor (the paper's), the tracker with
the tip filter's jump test off (``tip_jump_false_alarm = 0``), and the tracker with the test on (the
default). Each run's own seed draws the same plans' generator, disturbance directions and obstacle
motion in the three; only the tip estimate differs. Prints a markdown table: target errors, their
difference from perfect sensing, the detections (inserted length at detection minus the
disturbance's depth: the detection delay in mm of insertion) and the filter's largest estimation
error from 1 mm of insertion after the last disturbance to the end. Units: mm.
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ccs_mj.app.runner import run
from ccs_mj.core.runlog import atomic_write_json
from ccs_mj.scenario import schema as S


def settings(sc: S.Scenario) -> dict[str, S.Scenario]:
    """The three variants of ``sc``: perfect tip sensing, the tracker without and with the jump test."""
    raw = copy.deepcopy(sc.raw)
    raw.pop("sensing", None)
    perfect = S.from_dict(raw, source=f"{sc.source} (perfect sensing)", name=sc.name)
    return {"perfect": perfect, "no_test": sc.with_overrides({"sensing.tip_jump_false_alarm": 0.0}), "test": sc}


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def row(sc: S.Scenario, target: int, seed: int) -> dict[str, Any]:
    """One seed's three runs: errors [mm], detections and their delays [mm of insertion]."""
    out: dict[str, Any] = {"seed": seed}
    for name, variant in settings(sc).items():
        res = run(variant, target, seed, "intraop")
        s, log = res.summary, res.log
        out[f"{name}_outcome"] = s["outcome"]
        out[f"{name}_error_mm"] = s["target_error_mm"]
        if name == "perfect":
            continue
        depths = [d["depth_mm"] for d in s["disturbances_applied"]]
        jumps = s["tip_jumps"]
        out[f"{name}_detected"] = jumps["detected"]
        out[f"{name}_delay_mm"] = [min((m - d for m in jumps["inserted_mm"] if m >= d), default=None) for d in depths]
        after = log["joints"][:, 0] >= depths[-1] + 1.0
        err = np.linalg.norm(log["tip_estimate"][:, :3] - log["tip"][:, :3], axis=1)
        out[f"{name}_est_error_after_last_mm"] = float(err[after].max()) if after.any() else None
    return out


def table(rows: list[dict[str, Any]]) -> str:
    """The markdown table of ``rows``."""
    lines = ["| seed | perfect sensing: error | tracker, no jump test: error (Δ) | tracker + jump test: error (Δ) "
             "| detections | detection delay mm (per disturbance) | estimate error from 1 mm after the last jump "
             "(max), no test / test |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        p = r["perfect_error_mm"]
        delays = ", ".join("–" if d is None else f"{d:.2f}" for d in r["test_delay_mm"])
        lines.append(f"| {r['seed']} | {p:.3f} ({r['perfect_outcome']}) | {r['no_test_error_mm']:.3f} "
                     f"({r['no_test_error_mm'] - p:+.3f}) | {r['test_error_mm']:.3f} ({r['test_error_mm'] - p:+.3f}) "
                     f"| {r['test_detected']} | {delays} | {r['no_test_est_error_after_last_mm']:.2f} / "
                     f"{r['test_est_error_after_last_mm']:.2f} |")
    d = [abs(r["test_error_mm"] - r["perfect_error_mm"]) for r in rows]
    d0 = [abs(r["no_test_error_mm"] - r["perfect_error_mm"]) for r in rows]
    lines.append("")
    lines.append(f"|error − perfect-sensing error|: jump test max {max(d):.3f} mm, without it max {max(d0):.3f} mm "
                 f"({len(rows)} seeds)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="paper-clinical-tracker")
    ap.add_argument("--target", type=int, default=1)
    ap.add_argument("--seeds", default="0-5", help="e.g. 0-5 or 0,2,7")
    ap.add_argument("--json", type=Path, help="also write the rows here")
    a = ap.parse_args(argv)
    sc = S.load(a.scenario)
    rows = []
    for seed in _seeds(a.seeds):
        rows.append(row(sc, a.target, seed))
        print(f"seed {seed}: done", file=sys.stderr)
    print(table(rows))
    if a.json is not None:
        atomic_write_json(a.json, {"scenario": a.scenario, "target": a.target, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
