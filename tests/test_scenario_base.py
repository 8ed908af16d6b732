"""``base = "..."``: a scenario that starts from another; ``ccs-mj scenarios show|export``."""

from __future__ import annotations

from pathlib import Path

import pytest

from ccs_mj.cli.entry import main
from ccs_mj.scenario import schema as S


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_a_one_section_file_with_a_base_is_the_base_with_that_change(tmp_path: Path) -> None:
    path = _write(tmp_path / "soft.toml", 'base = "paper"\n[needle]\nk = 2.5e-3\n')
    sc = S.load(path)
    want = S.load("paper").with_overrides({"needle.k": 2.5e-3})
    for f in ("needle", "entry", "workspace", "targets", "obstacles", "disturbance", "sim", "planner",
              "controller", "joints", "tissue", "sensing"):
        assert getattr(sc, f) == getattr(want, f), f
    assert sc.name == "soft"  # the base's name is not inherited
    assert "base" not in sc.raw and sc.raw["needle"]["speed"] == 1.0  # .raw is whole: tables merged key by key


def test_without_a_base_a_one_section_file_is_still_refused(tmp_path: Path) -> None:
    with pytest.raises(S.ScenarioError, match="targets"):
        S.load(_write(tmp_path / "soft.toml", "[needle]\nk = 2.5e-3\n"))


def test_lists_of_tables_replace_the_bases(tmp_path: Path) -> None:
    path = _write(tmp_path / "one.toml", 'base = "paper"\nname = "one obstacle"\n'
                  "[[obstacles]]\ncenter = [100.0, 40.0, 40.0]\nradius = 3.0\n")
    sc = S.load(path)
    assert sc.name == "one obstacle" and len(sc.obstacles) == 1 and sc.obstacles[0].radius == 3.0
    assert len(sc.targets) == 3  # untouched
    empty = S.load(_write(tmp_path / "none.toml", 'base = "paper"\nobstacles = []\n'))
    assert empty.obstacles == ()


def test_a_relative_base_is_the_files_folder_and_chains_resolve(tmp_path: Path, monkeypatch) -> None:
    _write(tmp_path / "lib" / "soft.toml", 'base = "paper"\n[needle]\nk = 2.5e-3\n')
    _write(tmp_path / "lib" / "slow.toml", 'base = "soft.toml"\n[needle]\nspeed = 0.5\n')
    top = _write(tmp_path / "exp" / "slow-short.toml", 'base = "../lib/slow.toml"\n[sim]\nmax_time = 60.0\n')
    monkeypatch.chdir(tmp_path / "exp")  # not where the bases are
    sc = S.load(top)
    assert (sc.needle.k, sc.needle.speed, sc.sim.max_time) == (2.5e-3, 0.5, 60.0)


@pytest.mark.parametrize("files,fragment", [
    ({"a.toml": 'base = "a.toml"\n'}, "cycle"),
    ({"a.toml": 'base = "b.toml"\n', "b.toml": 'base = "a.toml"\n'}, "cycle"),
    ({"a.toml": 'base = "papr"\n'}, "did you mean 'paper'?"),
    ({"a.toml": 'base = "missing.toml"\n'}, "is not a file"),
    ({"a.toml": "base = 3\n"}, "must be a built-in scenario name"),
    ({"a.toml": 'base = "b.toml"\n', "b.toml": "not toml ["}, "not valid TOML"),
])
def test_bad_bases_are_refused_with_the_file_and_the_fix(tmp_path: Path, files: dict, fragment: str) -> None:
    for name, text in files.items():
        _write(tmp_path / name, text)
    with pytest.raises(S.ScenarioError) as info:
        S.load(tmp_path / "a.toml")
    assert fragment in str(info.value) and ".toml" in str(info.value)


def test_a_deep_chain_of_bases_is_refused(tmp_path: Path) -> None:
    n = S.MAX_BASE_DEPTH + 2
    _write(tmp_path / f"s{n}.toml", 'base = "paper"\n')
    for i in range(n):
        _write(tmp_path / f"s{i}.toml", f'base = "s{i + 1}.toml"\n')
    with pytest.raises(S.ScenarioError, match=f"deeper than {S.MAX_BASE_DEPTH}"):
        S.load(tmp_path / "s0.toml")
    assert S.load(tmp_path / f"s{n - S.MAX_BASE_DEPTH + 1}.toml").needle.k == 3e-3  # a chain within the limit


def test_merge_replaces_lists_and_merges_tables() -> None:
    base = {"a": {"x": 1, "y": {"p": 1}}, "l": [{"q": 1}, {"q": 2}]}
    assert S.merge(base, {"a": {"y": {"r": 2}}, "l": [{"q": 3}]}) == {"a": {"x": 1, "y": {"p": 1, "r": 2}},
                                                                       "l": [{"q": 3}]}
    assert base == {"a": {"x": 1, "y": {"p": 1}}, "l": [{"q": 1}, {"q": 2}]}  # not changed in place


def test_a_sweep_over_a_derived_scenario_carries_the_whole_document(tmp_path: Path) -> None:
    from ccs_mj.experiments.sweep import spec

    _write(tmp_path / "soft.toml", 'base = "paper"\n[needle]\nk = 2.5e-3\n')
    sw = spec.load(_write(tmp_path / "sw.toml", 'scenario = "soft.toml"\ntargets = [1]\n'))
    assert "base" not in sw.scenarios[0].raw and sw.scenarios[0].raw["needle"]["k"] == 2.5e-3
    assert len(sw.scenarios[0].raw["targets"]) == 3


# --- ccs-mj scenarios [show NAME | export NAME FILE] -------------------------------------------------


def test_scenarios_alone_lists_them(capsys) -> None:
    assert main(["scenarios"]) == 0
    assert capsys.readouterr().out.split() == S.builtin_scenarios()


def test_scenarios_show_prints_the_builtin_text(capsys) -> None:
    assert main(["scenarios", "show", "paper"]) == 0
    assert capsys.readouterr().out == Path(S.resolve("paper")).read_text()


def test_scenarios_show_an_unknown_name_suggests_one(capsys) -> None:
    assert main(["scenarios", "show", "papr"]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "did you mean 'paper'?" in err and "Traceback" not in err


def test_scenarios_export_writes_the_file_and_never_overwrites_without_force(tmp_path: Path, capsys) -> None:
    out = tmp_path / "mine.toml"
    assert main(["scenarios", "export", "paper-sensed", str(out)]) == 0
    assert out.read_text() == Path(S.resolve("paper-sensed")).read_text()
    assert S.load(out).sensing == S.load("paper-sensed").sensing
    out.write_text("# my own edits\n")
    assert main(["scenarios", "export", "paper", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and out.read_text() == "# my own edits\n"
    assert main(["scenarios", "export", "paper", str(out), "--force"]) == 0
    assert out.read_text() == Path(S.resolve("paper")).read_text()
    assert main(["scenarios", "export", "paper", str(tmp_path)]) == 2  # a folder is not a file
    assert "is a folder" in capsys.readouterr().err


def test_scenarios_show_and_export_only_read_the_text(tmp_path: Path, monkeypatch, capsys) -> None:
    """They never load the scenario (so never resolve, import or run a [planner] / [controller] class)."""
    import ccs_mj.app.plugins

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a scenario was loaded or a plugin resolved")

    for name in ("load", "from_dict", "resolve"):
        monkeypatch.setattr(S, name, refuse)
    for name in ("check_plugins", "planner_from_scenario", "controller_from_scenario"):
        monkeypatch.setattr(ccs_mj.app.plugins, name, refuse)
    assert main(["scenarios", "show", "paper"]) == 0
    assert main(["scenarios", "export", "paper", str(tmp_path / "p.toml")]) == 0
    assert "Traceback" not in capsys.readouterr().err
