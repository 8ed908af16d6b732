"""The CLI's messages: one line each, whatever the length of the paths in them, with nothing raw from data.

A message is not wrapped by the tool (the terminal wraps): a path, a key and a suggestion stay on one
line, so they can be copied and grepped. Control characters that come from data are shown escaped.
"""

from __future__ import annotations

import pytest

from ccs_mj.cli.entry import _fail, main


@pytest.mark.parametrize("depth", [1, 7, 23, 61])
def test_a_message_with_a_long_path_stays_on_one_line(tmp_path, capsys, depth):
    folder = tmp_path.joinpath(*["d" * 9] * depth)  # paths from ~30 to ~650 characters past tmp_path
    folder.mkdir(parents=True)
    path = folder / "s.toml"
    path.write_text('[needle]\nkk = 1.0\n')
    assert main(["run", "--scenario", str(path), "--no-video", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.endswith("\n"), err  # one line
    assert str(path) in err and "did you mean 'k'" in err


def test_the_error_printer_does_not_wrap_and_escapes_control_characters(capsys):
    assert _fail("x " * 200 + "did you mean 'class'") == 2
    err = capsys.readouterr().err
    assert err == "ccs-mj: error: " + "x " * 200 + "did you mean 'class'\n"
    _fail("name \x1b[2J\x1b[31mFAKE\x00 end")
    err = capsys.readouterr().err
    assert "\x1b" not in err and "\x00" not in err
    assert "\\x1b[2J\\x1b[31mFAKE\\x00 end" in err
