"""Names are not paths: a scenario's or a sweep's ``name`` becomes one safe folder name and reaches the
terminal escaped, whatever it holds (``../``, separators, NUL, escape codes, hundreds of characters)."""

from __future__ import annotations

import pytest

from ccs_mj.cli.entry import main
from ccs_mj.core.names import printable, safe_component

HOSTILE = {
    "dotdot": "../../escaped",
    "dots": "..",
    "separators": "a/b\\c",
    "nul": "\x00nul",
    "ansi": "\x1b[2J\x1b[31mFAKE",
    "long": "x" * 400,
    "empty": "",
    "dash": "-rf",
    "bidi": "abc\u202etxt.exe",
}


@pytest.mark.parametrize("name", HOSTILE.values(), ids=HOSTILE.keys())
def test_safe_component_is_one_portable_component(name):
    c = safe_component(name)
    assert c and len(c) <= 80 and c not in (".", "..") and c[0] not in ".-"
    assert all(ch.isascii() and (ch.isalnum() or ch in "._+-") for ch in c)
    assert safe_component(c) == c  # stable


def test_safe_component_keeps_ordinary_names_and_tells_cleaned_ones_apart():
    assert safe_component("paper") == "paper" and safe_component("paper-sensed") == "paper-sensed"
    assert safe_component("a/b") != safe_component("a:b")  # both clean to "a-b": the hash tells them apart
    assert safe_component("x" * 400) != safe_component("x" * 401)


@pytest.mark.parametrize("name", HOSTILE.values(), ids=HOSTILE.keys())
def test_printable_leaves_no_control_character(name):
    p = printable(name)
    assert p.isprintable()
    assert printable("line one\nline two") == "line one\\x0aline two"
    assert printable("line one\nline two", keep_newlines=True) == "line one\nline two"


def _toml_string(name: str) -> str:
    return '"' + "".join(c if c.isprintable() and c not in '"\\' else f"\\u{ord(c):04x}" for c in name) + '"'


@pytest.mark.parametrize("key", ["dotdot", "nul", "ansi", "long"])
def test_a_hostile_sweep_name_gives_a_safe_folder_and_an_escaped_line(tmp_path, monkeypatch, capsys, key):
    pytest.importorskip("pandas")
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "sw.toml"
    path.write_text(f'name = {_toml_string(HOSTILE[key])}\nscenario = "paper"\ncases = ["preop"]\n')
    assert main(["sweep", str(path), "--dry-run"]) == 0
    cap = capsys.readouterr()
    assert "\x1b" not in cap.out + cap.err and "\x00" not in cap.out + cap.err
    assert f"kept in renders/sweep-{safe_component(HOSTILE[key])}" in cap.out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sw.toml"]  # a dry run writes nothing


def test_a_hostile_plan_name_writes_under_renders(tmp_path, monkeypatch, capsys):
    from ccs_mj.scenario.schema import resolve

    monkeypatch.chdir(tmp_path)
    path = tmp_path / "s.toml"
    path.write_text(resolve("paper").read_text().replace('name = "paper"', 'name = "../../\\u001b[2Jplan"', 1))
    main(["plan", "--scenario", str(path), "--trees", "1"])  # planned or not, plan.json is written
    cap = capsys.readouterr()
    assert "\x1b" not in cap.out + cap.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["renders", "s.toml"]
    (folder,) = (tmp_path / "renders").iterdir()
    assert folder.name.startswith("plan-") and (folder / "plan.json").is_file()
