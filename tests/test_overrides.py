"""One grammar of dotted scenario keys for ``--set``, sweep files and ``Scenario.with_overrides``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ccs_mj.cli.entry import main
from ccs_mj.core.errors import ScenarioError, UserError
from ccs_mj.experiments.sweep import overrides as sweep_overrides
from ccs_mj.experiments.sweep import spec
from ccs_mj.experiments.sweep.jobs import expand
from ccs_mj.scenario import overrides as keys
from ccs_mj.scenario import schema as S


def _err(capsys) -> str:
    return " ".join(capsys.readouterr().err.split())  # messages may be wrapped: compare their words


# --- the grammar -------------------------------------------------------------------------------------


@pytest.mark.parametrize("text,key,value", [
    ("needle.k=2.5e-3", "needle.k", 2.5e-3),
    ("sim.max_time=60", "sim.max_time", 60),
    ("obstacles[0].radius = 4.5", "obstacles[0].radius", 4.5),
    ("entry.position=[1.0, 0.0, 0.0]", "entry.position", [1.0, 0.0, 0.0]),
    ("targets[1].motion={ amplitude = 0.0 }", "targets[1].motion", {"amplitude": 0.0}),
    ("controller.normalised=true", "controller.normalised", True),
    ('planner.class="mypkg.mod:Planner"', "planner.class", "mypkg.mod:Planner"),
    ("planner.class=mypkg.mod:Planner", "planner.class", "mypkg.mod:Planner"),  # a bare word is a string
])
def test_key_value_assignments_parse_as_toml_values(text: str, key: str, value: object) -> None:
    assert keys.parse_assignment(text) == (key, value)


@pytest.mark.parametrize("text,fragment", [
    ("needle.k", "KEY=VALUE"),
    ("=3", "KEY=VALUE"),
    ("needle..k=1", "not a dotted scenario key"),
    ("entry.position=[1, 2", "not a TOML value"),
    (".".join(["a"] * 40) + "=1", "at most"),
])
def test_bad_assignments_are_refused_with_the_fix(text: str, fragment: str) -> None:
    with pytest.raises(ScenarioError, match="--set") as info:
        keys.parse_assignment(text)
    assert fragment in str(info.value)


def test_a_key_set_twice_is_refused() -> None:
    with pytest.raises(ScenarioError, match="given twice"):
        keys.parse_assignments(["needle.k=2e-3", "needle.k=3e-3"])


def test_the_sweep_module_uses_the_scenario_layers_grammar() -> None:
    """One implementation: the sweep's names are the scenario layer's functions."""
    for name in ("parse_path", "format_path", "apply", "set_in_place"):
        assert getattr(sweep_overrides, name) is getattr(keys, name)


# --- Scenario.with_overrides and with_settings ------------------------------------------------------


@pytest.mark.parametrize("key,suggestion", [
    ("needle.kk", "needle.k"), ("neddle.k", "needle.k"), ("planner.max_iter", "planner.max_iterations"),
    ("obstacles[0].radus", "obstacles[0].radius"), ("controller.k22", "controller.k2"),
])
def test_an_unknown_key_suggests_the_whole_dotted_name(key: str, suggestion: str) -> None:
    with pytest.raises(ScenarioError) as info:
        S.with_settings(S.load("paper"), [f"{key}=1.0"])
    msg = str(info.value)
    assert msg.startswith("--set:") and f"'{key}'" in msg and f"did you mean '{suggestion}'?" in msg


def test_settings_change_only_their_keys() -> None:
    sc = S.load("paper")
    new = S.with_settings(sc, ["needle.k=2.5e-3", "sim.max_time=60"])
    assert new.needle.k == 2.5e-3 and new.sim.max_time == 60.0
    assert new.targets == sc.targets and new.obstacles == sc.obstacles and new.planner == sc.planner
    assert S.with_settings(sc, None) is sc and S.with_settings(sc, []) is sc


def test_base_is_not_a_key_to_set() -> None:
    with pytest.raises(ScenarioError, match="--scenario"):
        S.with_settings(S.load("paper"), ["base=paper-sensed"])


def test_a_combination_of_valid_settings_is_checked_together() -> None:
    with pytest.raises(ScenarioError, match="together") as info:
        S.with_settings(S.load("paper"), ["needle.delta_min=5.0", "needle.delta_max=4.0"])
    assert "delta_max" in str(info.value)


# --- the command line -------------------------------------------------------------------------------


def test_run_with_set_changes_the_scenario_it_runs(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main(["run", "--open-loop", "3,0", "--length", "5", "--no-video", "--out", str(out),
                 "--set", "needle.k=2.5e-3", "--set", "sim.max_time=60"]) == 0
    raw = json.loads((out / "scenario.json").read_text())["raw"]
    assert raw["needle"]["k"] == 2.5e-3 and raw["sim"]["max_time"] == 60
    opts = json.loads((out / "summary.json").read_text())["provenance"]["options"]
    assert "needle.k=2.5e-3" in str(opts["set"])


def test_run_with_a_misspelt_key_stops_before_any_work(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    assert main(["run", "--no-video", "--out", str(out), "--set", "needle.kk=2.5e-3"]) == 2
    err = _err(capsys)
    assert "--set" in err and "did you mean 'needle.k'?" in err and "Traceback" not in err
    assert not out.exists()


def test_plan_takes_set_and_refuses_a_bad_value(tmp_path: Path, capsys) -> None:
    assert main(["plan", "--out", str(tmp_path / "p"), "--set", "sim.max_time=abc"]) == 2
    err = _err(capsys)
    assert "'sim.max_time'" in err and "must be a number" in err
    assert not (tmp_path / "p").exists()


def test_set_is_parsed_into_args_set_in_order() -> None:
    from ccs_mj.cli.entry import build_parser

    args = build_parser().parse_args(["run", "--set", "needle.k=2e-3", "--set", "sim.max_time=60"])
    assert args.set == ["needle.k=2e-3", "sim.max_time=60"]
    assert build_parser().parse_args(["run"]).set is None
    assert build_parser().parse_args(["plan", "--set", "needle.k=2e-3"]).set == ["needle.k=2e-3"]


# --- sweep files: a key given twice ------------------------------------------------------------------


@pytest.mark.parametrize("table", [
    '"needle.k" = [2e-3]\nneedle.k = [3e-3]\n',
    'needle.k = [3e-3]\n"needle.k" = [2e-3]\n',
    '"needle.k" = [2e-3]\n[overrides.needle]\nk = [3e-3]\n',
])
def test_a_sweep_key_given_quoted_and_as_a_table_is_refused(tmp_path: Path, table: str) -> None:
    path = tmp_path / "s.toml"
    path.write_text('scenario = "paper"\n[overrides]\n' + table)
    with pytest.raises(UserError) as info:
        expand(spec.load(path))
    msg = str(info.value)
    assert str(path) in msg and "'needle.k' is given twice" in msg and "keep one" in msg
