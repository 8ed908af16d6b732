"""The scenario suite: seeded generation, level ranges, the CLI, the experiment and its table."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ccs_mj.cli.entry import main
from ccs_mj.core.errors import UserError
from ccs_mj.experiments import suite as sx
from ccs_mj.experiments.sweep.aggregate import estimate
from ccs_mj.experiments.sweep.project import CODE_VERSION_ENV
from ccs_mj.scenario import schema as S
from ccs_mj.scenario import suite


@pytest.fixture(autouse=True)
def _pinned_code_version(monkeypatch: pytest.MonkeyPatch) -> None:
    """Rows of this test's sweeps have one code version (others commit while the tests run)."""
    monkeypatch.setenv(CODE_VERSION_ENV, "test-suite")


def _bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


# --- generation --------------------------------------------------------------------------------------


def test_same_seed_gives_byte_identical_files_and_another_seed_does_not(tmp_path: Path) -> None:
    a = suite.generate("hard", 6, 7, tmp_path / "a")
    suite.generate("hard", 6, 7, tmp_path / "b")
    suite.generate("hard", 6, 8, tmp_path / "c")
    assert [p.name for p in a] == [f"hard-{i:03d}.toml" for i in range(6)]
    assert _bytes(tmp_path / "a") == _bytes(tmp_path / "b")
    ca, cc = _bytes(tmp_path / "a"), _bytes(tmp_path / "c")
    assert all(ca[f] != cc[f] for f in ca if f.endswith(".toml"))
    meta = json.loads((tmp_path / "a" / "suite.json").read_text())
    assert (meta["level"], meta["count"], meta["seed"], meta["generator_version"]) == ("hard", 6, 7, 1)
    assert meta["files"] == [p.name for p in a]


def test_a_shorter_suite_is_a_prefix_of_a_longer_one(tmp_path: Path) -> None:
    suite.generate("medium", 3, 2, tmp_path / "short")
    suite.generate("medium", 5, 2, tmp_path / "long")
    short, long = _bytes(tmp_path / "short"), _bytes(tmp_path / "long")
    assert all(short[f] == long[f] for f in short if f.endswith(".toml"))


def _line_distance(c: np.ndarray, entry: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """(distance of ``c`` from the entry–target line [mm], depth of its foot point [mm])."""
    d = (target - entry) / np.linalg.norm(target - entry)
    s = float(np.dot(c - entry, d))
    foot = entry + s * d
    return float(np.linalg.norm(c - foot)), float(foot[0] - entry[0])


@pytest.mark.parametrize("name", ["easy", "medium", "hard"])
def test_every_file_loads_and_respects_its_level(tmp_path: Path, name: str) -> None:
    lv = suite.LEVELS[name]
    paths = suite.generate(name, 25, 11, tmp_path)
    counts = set()
    paper = S.load("paper")
    for p in paths:
        sc = S.load(p)  # validated by the scenario loader
        assert sc.name == f"{name}-s11-{p.stem[-3:]}"
        assert (sc.needle, sc.entry, sc.workspace, sc.planner, sc.controller, sc.joints, sc.tissue) == (
            paper.needle, paper.entry, paper.workspace, paper.planner, paper.controller, paper.joints, paper.tissue)
        assert len(sc.targets) == 1
        tgt = sc.targets[0]
        entry, target = np.array(sc.entry.position), np.array(tgt.position)
        assert tgt.position[0] == pytest.approx(185.0)
        assert max(abs(tgt.position[1]), abs(tgt.position[2])) <= 15.0
        assert tgt.motion.amplitude_mm == (5.0 if name == "hard" else 0.0)
        if name == "hard":
            assert tgt.motion.period_s == 600.0
            assert sc.disturbance.depths == (61.0, 122.0) and sc.disturbance.magnitude == 3.0
        else:
            assert sc.disturbance.depths == () and sc.disturbance.magnitude == 0.0
        assert lv.obstacles[0] <= len(sc.obstacles) <= lv.obstacles[1]
        counts.add(len(sc.obstacles))
        for ob in sc.obstacles:
            assert 3.5 <= ob.radius <= 7.0
            dist, depth = _line_distance(np.array(ob.center), entry, target)
            assert dist <= 10.0 + 2e-3
            assert 30.0 - 2e-3 <= depth <= 165.0 + 2e-3
            assert ob.motion.amplitude_mm == {"easy": 0.0, "medium": 4.0, "hard": 8.0}[name]
            if ob.motion.moving:
                assert ob.motion.period_s == 50.0
            gap = (np.linalg.norm(np.subtract(ob.center, tgt.position)) - ob.radius - ob.motion.amplitude_mm
                   - tgt.tolerance - tgt.motion.amplitude_mm)
            assert gap >= 3.0 - 1e-9
    assert len(counts) > 1  # the count is drawn


def test_toml_writer_round_trips() -> None:
    paper = S.load("paper").raw
    assert tomllib.loads(suite.to_toml(paper)) == paper
    doc = suite.scenes(suite.LEVELS["hard"], 1, 0, np.random.default_rng(0))[0]
    assert tomllib.loads(suite.to_toml(doc)) == doc
    odd = {"name": 'a "quoted"\nname', "t": {"x y": [1, 2.5, True], "sub": {"z": -0.0}}, "arr": [{"m": {"a": 1}}]}
    assert tomllib.loads(suite.to_toml(odd)) == odd


def test_generate_refuses_bad_input_before_writing(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="unknown suite level 'mediun': did you mean 'medium'"):
        suite.generate("mediun", 2, 0, tmp_path / "x")
    with pytest.raises(UserError, match="--count"):
        suite.generate("easy", 0, 0, tmp_path / "x")
    assert not (tmp_path / "x").exists()
    suite.generate("easy", 2, 0, tmp_path / "e")
    with pytest.raises(UserError, match="already holds a suite"):
        suite.generate("easy", 2, 1, tmp_path / "e")
    with pytest.raises(UserError, match="would not write"):
        suite.generate("easy", 1, 0, tmp_path / "e")
    suite.generate("easy", 3, 0, tmp_path / "e")  # same suite, more scenes: allowed


# --- the CLI -------------------------------------------------------------------------------------------


def test_cli_generate_and_its_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s"
    assert main(["suite", "generate", "--level", "medium", "--count", "3", "--seed", "4", "--out", str(out)]) == 0
    assert "wrote 3 medium scene(s)" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["medium-000.toml", "medium-001.toml", "medium-002.toml",
                                                     "suite.json"]
    (tmp_path / "file").write_text("x")
    for argv, msg in ((["--level", "extreme", "--count", "3"], "unknown suite level 'extreme'"),
                      (["--level", "easy", "--count", "0"], "--count must be an integer >= 1"),
                      (["--level", "easy", "--count", "2", "--out", str(tmp_path / "file")], "is an existing file")):
        assert main(["suite", "generate", *argv]) == 2
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err
    assert main(["suite"]) == 2
    assert "needs an action" in capsys.readouterr().err


# --- outcomes and aggregation ------------------------------------------------------------------------------


def test_outcome_is_read_or_derived() -> None:
    assert sx.outcome_of({"outcome": "aborted_unsafe", "target_error_mm": 0.0}) == "aborted_unsafe"
    assert sx.outcome_of({"outcome": "COLLIDED (shaft)"}) == "collided"
    assert sx.outcome_of({"collided": True, "target_error_mm": 0.1}) == "collided"
    assert sx.outcome_of({"collided": False, "target_error_mm": 0.9}) == "reached"
    assert sx.outcome_of({"collided": False, "target_error_mm": 1.2}) == "missed"
    assert sx.outcome_of({"collided": False, "target_error_mm": 1.2}, tolerance=1.5) == "reached"
    assert sx.outcome_of({"outcome": None, "collided": float("nan"), "stop_reason": "aborted_unsafe"}) == \
        "aborted_unsafe"


def _hand_made() -> tuple[pd.DataFrame, dict[str, dict]]:
    nan = math.nan
    rows = [  # medium: 4 intraop runs, two with the new columns, two with today's float clearance
        {"scenario": "m0", "case": "intraop", "status": "ok", "outcome": "reached", "target_error_mm": 0.1,
         "min_clearance_mm.tip": 2.0, "min_clearance_mm.shaft": 1.0, "min_clearance_mm": nan, "collided": False,
         "replans": 10, "replan_ms.median": 2.0, "safety.pauses": 1, "safety.pause_time_s": 4.0,
         "retraction.needle_out": True},
        {"scenario": "m1", "case": "intraop", "status": "ok", "outcome": "aborted_unsafe", "target_error_mm": 50.0,
         "min_clearance_mm.tip": 0.5, "min_clearance_mm.shaft": 0.2, "min_clearance_mm": nan, "collided": False,
         "replans": 20, "replan_ms.median": 4.0, "safety.pauses": 3, "safety.pause_time_s": 30.0},
        {"scenario": "m2", "case": "intraop", "status": "ok", "outcome": None, "target_error_mm": 0.3,
         "min_clearance_mm.tip": nan, "min_clearance_mm.shaft": nan, "min_clearance_mm": 4.0, "collided": False,
         "replans": 30, "replan_ms.median": nan, "safety.pauses": nan, "safety.pause_time_s": nan},
        {"scenario": "m3", "case": "intraop", "status": "ok", "outcome": None, "target_error_mm": 0.2,
         "min_clearance_mm.tip": nan, "min_clearance_mm.shaft": nan, "min_clearance_mm": -0.5, "collided": True,
         "collision.cause": "disturbance", "collision.part": "tip", "retraction.needle_out": True, "replans": 40,
         "replan_ms.median": 6.0, "safety.pauses": nan, "safety.pause_time_s": nan},
        {"scenario": "h0", "case": "intraop", "status": "ok", "outcome": "missed", "target_error_mm": 3.0,
         "min_clearance_mm.tip": 1.0, "min_clearance_mm.shaft": 1.5, "min_clearance_mm": nan, "collided": False,
         "replans": 5, "replan_ms.median": 1.0, "safety.pauses": 0, "safety.pause_time_s": 0.0},
        {"scenario": "h1", "case": "intraop", "status": "error", "error": "boom"},
    ]
    scenes = {"m0": {"level": "medium", "feasible": True}, "m1": {"level": "medium", "feasible": False},
              "m2": {"level": "medium", "feasible": True}, "m3": {"level": "medium", "feasible": None},
              "h0": {"level": "hard", "feasible": True}, "h1": {"level": "hard", "feasible": True}}
    return pd.DataFrame(rows), scenes


def test_aggregation_of_a_hand_made_table() -> None:
    df, scenes = _hand_made()
    agg = sx.aggregate(df, scenes)
    assert list(agg) == ["medium", "hard", "all"]
    m = agg["medium"]["intraop"]
    assert (m["runs"], m["errors"], m["scenes"]) == (4, 0, 4)
    o = m["outcomes"]
    assert [o[k]["count"] for k in sx.OUTCOMES] == [2, 0, 1, 1] and o["reached"]["n"] == 4
    # m2 is derived as reached (0.3 mm <= 1 mm), m3 as collided
    reached = estimate([1.0, 0.0, 1.0, 0.0])
    assert o["reached"]["mean"] == 0.5  # m0 reached (column), m2 derived
    assert o["reached"]["ci95"] == pytest.approx(reached.ci95) == pytest.approx(3.182446305 * 0.5773502692 / 2)
    lo, hi = o["reached"]["wilson95"]
    assert 0.0 < lo < 0.5 < hi < 1.0
    met = m["metrics"]
    assert met["target_error_mm"]["mean"] == pytest.approx((0.1 + 50.0 + 0.3 + 0.2) / 4)
    assert met["tip_clearance_mm"]["mean"] == pytest.approx((2.0 + 0.5 + 4.0 - 0.5) / 4)  # coalesced per row
    assert met["tip_clearance_mm"]["distribution"]["min"] == -0.5
    assert met["shaft_clearance_mm"]["n"] == 2 and met["shaft_clearance_mm"]["mean"] == pytest.approx(0.6)
    assert met["replan_ms_median"]["n"] == 3 and met["replan_ms_median"]["mean"] == pytest.approx(4.0)
    assert met["replan_ms_median"]["ci95"] == pytest.approx(estimate([2.0, 4.0, 6.0]).ci95)
    assert met["pauses"]["mean"] == 2.0 and met["pause_time_s"]["mean"] == 17.0
    assert met["replans"]["mean"] == 25.0
    f = m["feasibility"]
    assert (f["checked"], f["feasible"]) == (3, 2) and f["share"]["mean"] == pytest.approx(2 / 3)
    assert m["reached_among_feasible"]["count"] == 2 and m["reached_among_feasible"]["mean"] == 1.0
    assert m["reached_among_infeasible"] == {"count": 0, "n": 1}
    assert m["collisions"]["count"] == 1 and m["collisions"]["by_cause"] == {"disturbance": 1}
    assert m["retracted"]["count"] == 2
    h = agg["hard"]["intraop"]
    assert (h["runs"], h["errors"]) == (1, 1)
    assert h["outcomes"]["missed"]["count"] == 1 and math.isnan(h["outcomes"]["missed"]["ci95"])
    assert agg["all"]["intraop"]["runs"] == 5 and agg["all"]["intraop"]["errors"] == 1
    md = sx.markdown({"suite": ["x"], "cases": ["intraop"], "seeds": [0], "runs": sx.run_records(df, scenes),
                      "workers": 1, "time_s": 1.0, "feasibility_trees": 10, "feasibility_seed": 0, "levels": agg,
                      "scenes": [{"scenario": k, **v} for k, v in scenes.items()]})
    assert "| medium | intraop | 4 | 0 | 0.50 ± 0.92 (2/4) |" in md
    assert "| disturbance 1 | 2 / 4 |" in md  # collisions by cause and the retracted runs, in their own columns
    assert "| 0.67 ± 1.43 (2/3) | 1.00 ± 0.00 (2/2) |" in md  # share of feasible scenes, reach among them


# --- the experiment --------------------------------------------------------------------------------------


def test_experiment_on_a_tiny_suite_writes_the_table_and_resumes(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    folder, out = tmp_path / "easy", tmp_path / "out"
    suite.generate("easy", 2, 0, folder)
    argv = ["experiment", "suite", str(folder), "--case", "both", "--workers", "1", "--out", str(out),
            "--set", "sim.max_time=4", "--set", "planner.trees_static=10", "--feasibility-trees", "20",
            "--progress", "off"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    res = json.loads((out / "results.json").read_text())
    for case in ("preop", "intraop"):
        cell = res["levels"]["easy"][case]
        assert cell["runs"] == 2 and cell["errors"] == 0 and cell["scenes"] == 2
        assert sum(cell["outcomes"][o]["count"] for o in sx.OUTCOMES) == 2
        assert cell["feasibility"]["checked"] == 2
        assert cell["metrics"]["target_error_mm"]["n"] == 2 and cell["metrics"]["target_error_mm"]["ci95"] > 0
    assert len(res["runs"]) == 4 and {r["level"] for r in res["runs"]} == {"easy"}
    assert all(s["check"]["trees_grown"] <= 20 for s in res["scenes"])
    md = (out / "results.md").read_text()
    assert "| easy | preop | 2 | 0 |" in md and "| easy | intraop | 2 | 0 |" in md and " ± " in md
    assert "## Outcomes" in printed and "| easy | intraop | 2 | 0 |" in printed
    assert (out / "results.parquet").is_file() and (out / "suite.png").is_file()
    assert (out / "feasibility.json").is_file()
    # a rerun resumes: nothing runs again, the feasibility checks are reused
    assert main(argv) == 0
    sessions = json.loads((out / "sweep.json").read_text())["sessions"]
    assert sessions[-1]["to_run"] == 0 and sessions[-1]["kept"] == 4
    res2 = json.loads((out / "results.json").read_text())
    assert res2["levels"]["easy"]["intraop"]["metrics"] == res["levels"]["easy"]["intraop"]["metrics"]


def test_experiment_refuses_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "easy"
    suite.generate("easy", 1, 0, folder)
    cases = ((["experiment", "suite", str(tmp_path / "nope")], "does not exist"),
             (["experiment", "suite", str(tmp_path)], "has no scenario .toml files"),
             (["experiment", "suite", str(folder), "--case", "all"], "--case must be one of intraop, preop, both"),
             (["experiment", "suite", str(folder), "--seeds", "1,x"], "--seeds"),
             (["experiment", "suite", str(folder), "--set", "sim.max_time"], "--set expects KEY=VALUE"),
             (["experiment", "suite", str(folder), "--set", "sim.max_tme=3"], "sim.max_tme"),
             (["experiment", "suite", str(folder), "--feasibility-trees", "-1"], "--feasibility-trees"))
    for argv, msg in cases:
        assert main([*argv, "--out", str(tmp_path / "o"), "--workers", "1", "--progress", "off"]) == 2, argv
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err, err
    assert not (tmp_path / "o" / "results.parquet").exists()


def test_feasibility_check_stops_at_the_first_valid_chunk() -> None:
    doc = suite.scenes(suite.LEVELS["medium"], 1, 0, np.random.default_rng(0))[0]
    rec = sx.check_feasible(doc, "<test>", doc["name"], 0, trees=200, chunk=10)
    assert rec["feasible"] is True and rec["motion_model"] is True
    assert rec["valid_trees"] >= 1 and rec["trees_grown"] % 10 == 0 and rec["trees_grown"] <= 200
    again = sx.check_feasible(doc, "<test>", doc["name"], 0, trees=200, chunk=10)
    assert {k: v for k, v in again.items() if k != "time_s"} == {k: v for k, v in rec.items() if k != "time_s"}
