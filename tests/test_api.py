"""The Python API: ``ccs_mj.run("paper")``, ``result.frame()``, units with the data, a clean ``dir()``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import ccs_mj
from ccs_mj.app import runner
from ccs_mj.core.runlog import atomic_write_npz, load_log, load_log_units, log_frame

pytest.importorskip("pandas")


@pytest.fixture(scope="module")
def short_run(tmp_path_factory: pytest.TempPathFactory) -> tuple:
    """A 5 mm open-loop insertion of the paper scenario, written to a folder, and its RunResult."""
    out = tmp_path_factory.mktemp("run") / "ol"
    res = ccs_mj.run("paper", case="open-loop", open_loop="3,0", length=5.0, out_dir=out)
    return res, out


# --- ccs_mj.run("paper") -----------------------------------------------------------------------------


def test_run_defaults_to_the_papers_case_ii_on_target_1_with_seed_0(monkeypatch) -> None:
    seen = {}

    def fake(sc, target, seed, case, rng, **kw):
        seen.update(scenario=sc.name, target=target, seed=seed, case=case, draw=rng.random())
        return "ran"

    monkeypatch.setattr(runner, "run_closed_loop", fake)
    assert ccs_mj.run("paper") == "ran"
    assert seen == {"scenario": "paper", "target": 1, "seed": 0, "case": "intraop",
                    "draw": np.random.default_rng(0).random()}
    assert runner.run("paper", 2, 5, "preop") == "ran"  # positional calls keep working
    assert (seen["target"], seen["seed"], seen["case"]) == (2, 5, "preop")


# --- the log as a DataFrame, with its units ------------------------------------------------------------


def test_an_in_memory_result_becomes_a_frame_without_a_folder() -> None:
    res = ccs_mj.run("paper", case="open-loop", open_loop="3,0", length=3.0)
    assert res.out_dir is None
    df = res.frame()
    assert len(df) == len(res.log["t"])
    assert np.array_equal(df["delta_in"].to_numpy(), res.log["delta"][:, 0])
    assert np.array_equal(df["joint_torque_stylet"].to_numpy(), res.log["joint_force"][:, 2])
    assert ccs_mj.log_frame(res).equals(df)


def test_columns_say_what_they_hold_and_carry_their_units(short_run) -> None:
    res, out = short_run
    df = log_frame(out)
    units = df.attrs["units"]
    for col, unit in {"t": "s", "tip_x": "mm", "tip_beta": "rad", "delta_in": "mm", "delta_off": "mm",
                      "joints_s": "mm", "joints_theta": "rad", "joint_force_cannula": "N",
                      "joint_force_stylet": "N", "joint_torque_stylet": "N·m", "obstacles_0_x": "mm",
                      "tip_clearance": "mm"}.items():
        assert col in df.columns and units[col] == unit, col
    assert not {"joint_force_x", "joint_force_y", "joint_force_z", "delta_0", "delta_1"} & set(df.columns)
    assert df.equals(res.frame()) and df.attrs == res.frame().attrs


def test_log_npz_records_its_units_and_keeps_its_array_names(short_run) -> None:
    res, out = short_run
    with np.load(out / "log.npz") as z:
        files = set(z.files)
        units = json.loads(str(z["units"]))
    assert files - {"units"} == set(res.log)  # the arrays keep their names; one metadata entry beside them
    assert units["tip"] == ["mm", "mm", "mm", "rad", "rad"] and units["joint_force"] == ["N", "N", "N·m"]
    log, _ = load_log(out)
    assert set(log) == set(res.log)  # readers never see the entry as an array
    assert load_log_units(out) == units


def test_an_older_log_without_units_still_reads(short_run, tmp_path: Path) -> None:
    res, _ = short_run
    atomic_write_npz(tmp_path / "log.npz", res.log)  # as written before units were recorded
    df = log_frame(tmp_path)
    assert df.attrs["units"]["joint_torque_stylet"] == "N·m" and len(df) == len(res.log["t"])
    assert load_log_units(tmp_path)["t"] == "s"
    from ccs_mj.render.rundata import load_run

    assert load_run(tmp_path).n == len(res.log["t"])


def test_sweep_tables_carry_units_in_their_parquet_fields(tmp_path: Path) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    from ccs_mj.experiments.sweep.table import ResultsStore, read

    store = ResultsStore(tmp_path, parameters=("needle.k",))
    store.add({"key": "a", "job": 0, "needle.k": 2.5e-3, "status": "ok", "target_error_mm": 0.4,
               "tracking_error_mm.mean": 0.2, "replan_ms.p95": 3.0, "sim_time_s": 180.0, "outcome": "reached"})
    store.flush()
    store.close()
    schema = pq.read_schema(tmp_path / "results.parquet")
    unit = {f.name: (f.metadata or {}).get(b"unit") for f in schema}
    assert unit["needle.k"] == b"mm^-2" and unit["target_error_mm"] == b"mm"
    assert unit["tracking_error_mm.mean"] == b"mm" and unit["replan_ms.p95"] == b"ms" and unit["sim_time_s"] == b"s"
    assert unit["outcome"] is None and unit["key"] is None
    df = read(tmp_path)
    assert df.attrs["units"]["needle.k"] == "mm^-2" and df["target_error_mm"].tolist() == [0.4]


# --- dir() is the public API -----------------------------------------------------------------------------


@pytest.mark.parametrize("module", ["ccs_mj", "ccs_mj.experiments.sweep"])
def test_dir_lists_the_public_api_only(module: str) -> None:
    import importlib

    mod = importlib.import_module(module)
    import ccs_mj.experiments.sweep.driver  # noqa: F401  (attaches submodules to the packages)
    import ccs_mj.experiments.sweep.table  # noqa: F401

    names = dir(mod)
    assert names == sorted(mod.__all__)
    assert not [n for n in names if n.startswith("_") and n != "__version__"]
    assert "annotations" not in names and "Any" not in names and "spec" not in names and "table" not in names
    for n in names:
        assert getattr(mod, n) is not None
