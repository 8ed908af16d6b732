"""`ccs-mj experiment sensing`: the sweep it runs and its aggregation (on a synthetic table)."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ccs_mj.experiments import sensing as se
from ccs_mj.experiments.sweep.jobs import expand


def test_the_sweep_is_the_shipped_grid() -> None:
    jobs = expand(se.sensing_sweep(seeds=2))
    cells = {(dict(j.params)[se.NOISE], dict(j.params)[se.KSCALE], j.case, j.seed) for j in jobs}
    assert len(jobs) == len(cells) == 4 * 3 * 2 * 2
    assert {c[0] for c in cells} == {0.0, 0.1, 0.2, 0.5} and {c[1] for c in cells} == {0.8, 1.0, 1.2}
    assert all(j.scenario.name == "paper-sensed" and j.target == 1 for j in jobs)
    assert jobs[0].scenario.raw["sensing"]["obstacle_motion"] == "estimated"


def _table(rng: np.random.Generator) -> pd.DataFrame:
    recs = []
    for noise in (0.0, 0.2):
        for ks in (0.8, 1.0):
            for case in ("intraop", "preop"):
                for seed in range(3):
                    recs.append({se.NOISE: noise, se.KSCALE: ks, "case": case, "seed": seed, "status": "ok",
                                 "outcome": "reached" if seed else "aborted_unsafe", "collided": False,
                                 "target_error_mm": rng.uniform(0, 1), "estimation_error_mm.rms": noise / 4,
                                 "replans": 180 + seed, "stylet_rotation_total_deg": 700 + 10 * seed,
                                 "stylet_translation_travel_mm": 20.0})
    recs.append({**recs[0], "status": "error"})  # a failed run is not aggregated
    return pd.DataFrame(recs)


def test_rows_are_means_with_t_intervals(tmp_path: Path) -> None:
    df = _table(np.random.default_rng(0))
    rows = se.rows(df)
    assert len(rows) == 8 and all(r["n"] == 3 and r["reached"] == 2 and r["aborted_unsafe"] == 1 for r in rows)
    first = df[(df[se.NOISE] == 0.0) & (df[se.KSCALE] == 0.8) & (df["case"] == "intraop") & (df["status"] == "ok")]
    te = first["target_error_mm"].to_numpy()
    assert rows[0]["target_error_mm"]["mean"] == pytest.approx(te.mean())
    assert rows[0]["target_error_mm"]["ci95"] == pytest.approx(4.302652729749464 * te.std(ddof=1) / np.sqrt(3))
    assert rows[0]["stylet_rotation_total_deg"]["mean"] == pytest.approx(710.0)
    res = {"scenario": "paper-sensed", "seeds": 3, "workers": 1, "time_s": 1.0, "rows": rows}
    md = se.markdown(res)
    assert md.count("\n| II |") == 4 and md.count("\n| I |") == 4
    assert se.plot(res, tmp_path / "s.png") is None and (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"
