"""Code named in a scenario or sweep file runs only with the user's consent (docs/security.md).

The plugin here writes a marker file beside itself when it is imported: the marker says whether
any code of the file ran (validation, ``--dry-run``, a run without consent import nothing).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from ccs_mj.app.plugins import current_consent, plugins_allowed, require_consent
from ccs_mj.app.runner import run
from ccs_mj.cli.entry import main
from ccs_mj.core.errors import ScenarioError
from ccs_mj.scenario import schema as S

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

MARKED = '''
from pathlib import Path
from ccs_mj.planning.protocol import RRTStarPlanner

Path(__file__).with_name("imported.txt").write_text("the plugin file ran")


class Marked(RRTStarPlanner):
    """The built-in planner, from a file that leaves a marker when imported."""
'''


@pytest.fixture
def scene(tmp_path: Path) -> Path:
    """A scenario (the example scene, few trees) whose [planner] class is the marker plugin."""
    (tmp_path / "marked.py").write_text(MARKED)
    text = (EXAMPLES / "straight_then_arc.toml").read_text().split("[planner]")[0]
    text += '[planner]\ntrees_static = 10\nclass = "marked.py:Marked"\n\n[sim]\nmax_time = 3.0\n'
    (tmp_path / "scene.toml").write_text(text)
    return tmp_path


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_a_run_without_consent_imports_nothing_and_says_the_fix(scene, capsys):
    out = scene / "out"
    rc = main(["run", "--scenario", str(scene / "scene.toml"), "--case", "preop", "--no-video", "--out", str(out)])
    err = _flat(capsys.readouterr().err)
    assert rc == 2 and "Traceback" not in err
    assert 'scene.toml: [planner] class = "marked.py:Marked"' in err  # the file, the key, the class
    assert "--allow-plugins" in err and "allow_plugins=True" in err  # the fix
    assert not (scene / "imported.txt").exists()
    assert not out.exists()  # before any work


def test_with_allow_plugins_the_plugin_runs(scene, capsys):
    out = scene / "out"
    rc = main(["run", "--scenario", str(scene / "scene.toml"), "--case", "preop", "--no-video", "--out", str(out),
               "--allow-plugins"])
    assert rc == 0, capsys.readouterr().err
    assert (scene / "imported.txt").exists() and (out / "summary.json").is_file()


def test_the_api_keyword_and_the_allowlist(scene):
    sc = S.load(scene / "scene.toml")  # validation: the syntax only
    assert not (scene / "imported.txt").exists()
    with pytest.raises(ScenarioError, match="allow-plugins"):
        run(sc, 1, 0, "preop")
    with pytest.raises(ScenarioError, match="allow-plugins"):
        run(sc, 1, 0, "preop", allow_plugins=["some_other_module", str(scene / "other.py")])
    assert not (scene / "imported.txt").exists()
    res = run(sc, 1, 0, "preop", allow_plugins=[str(scene / "marked.py")])  # an allowlist of paths
    assert (scene / "imported.txt").exists() and res.summary["plugins"] == {"planner": "marked.py:Marked"}
    assert current_consent() is False  # the consent ends with the call


def test_a_module_allowlist_entry_covers_its_submodules_only():
    sc = S.from_dict({**S.load("paper").raw, "planner": {"class": "mypkg.planning.mine:MyPlanner"}})
    with pytest.raises(ScenarioError, match="the module 'mypkg.planning.mine'"):
        require_consent(sc)  # checked without importing (mypkg does not exist)
    for ok in (["mypkg"], ["mypkg.planning"], ["mypkg.planning.mine:MyPlanner"], True):
        with plugins_allowed(ok):
            require_consent(sc)
    for no in (["mypkg.plan"], ["mypkg.planning.mine:Other"], False, None):
        with plugins_allowed(no), pytest.raises(ScenarioError):
            require_consent(sc)
    builtin = S.from_dict({**S.load("paper").raw, "planner": {"class": "ccs_mj.planning.protocol:RRTStarPlanner"}})
    require_consent(builtin)  # the project's own planner by its documented path
    other = S.from_dict({**S.load("paper").raw, "planner": {"class": "ccs_mj.core.runlog:atomic_write_json"}})
    with pytest.raises(ScenarioError):
        require_consent(other)  # any other callable of the package would be called with the file's options


def test_a_module_with_side_effects_is_not_imported_without_consent(tmp_path, capsys):
    """``class = "this:X"`` printed the Zen of Python (the import of ``this``) before any check."""
    path = tmp_path / "zen.toml"
    path.write_text((EXAMPLES / "straight_then_arc.toml").read_text().replace(
        'class = "straight_then_arc.py:StraightThenArc"', 'class = "this:X"'))
    assert main(["run", "--scenario", str(path), "--case", "preop", "--no-video", "--out", str(tmp_path / "o")]) == 2
    cap = capsys.readouterr()
    assert "Beautiful is better" not in cap.out + cap.err
    assert "the module 'this'" in _flat(cap.err)


def test_the_command_line_class_is_consent_for_that_class_only(scene, capsys):
    """``--planner-class`` is the user's own choice; the scenario's [controller] class still needs consent."""
    text = (scene / "scene.toml").read_text().replace('class = "marked.py:Marked"\n', "")
    text += '\n[controller]\nclass = "marked.py:Marked"\n'
    (scene / "both.toml").write_text(text)
    rc = main(["run", "--scenario", str(scene / "both.toml"), "--case", "preop", "--no-video",
               "--out", str(scene / "o"), "--planner-class", "ccs_mj.planning.protocol:RRTStarPlanner"])
    err = _flat(capsys.readouterr().err)
    assert rc == 2 and '[controller] class = "marked.py:Marked"' in err and "--allow-plugins" in err
    assert not (scene / "imported.txt").exists()
    (scene / "plain.toml").write_text(text.split("[controller]")[0])
    rc = main(["run", "--scenario", str(scene / "plain.toml"), "--case", "preop", "--no-video",
               "--out", str(scene / "o"), "--planner-class", "marked.py:Marked"], )
    assert rc == 2  # a relative file on the command line is the working directory's: not found there
    rc = main(["run", "--scenario", str(scene / "plain.toml"), "--case", "preop", "--no-video",
               "--out", str(scene / "o"), "--planner-class", f"{scene / 'marked.py'}:Marked"])
    assert rc == 0, capsys.readouterr().err
    assert (scene / "imported.txt").exists()


def _sweep_file(scene: Path) -> Path:
    path = scene / "sw.toml"
    path.write_text('scenario = "scene.toml"\ncases = ["preop"]\nseeds = [0, 1]\n')
    return path


def test_a_sweep_dry_run_never_imports_plugin_code(scene, capsys):
    sweep = _sweep_file(scene)
    for extra in ([], ["--allow-plugins"]):
        rc = main(["sweep", str(sweep), "--dry-run", "--out", str(scene / "out"), *extra])
        out = _flat(capsys.readouterr().out)
        assert rc == 0 and "2 jobs" in out
        assert ("--allow-plugins" in out) is (not extra)  # without consent: the note says what a run needs
        assert not (scene / "imported.txt").exists()


def test_a_sweep_without_consent_is_refused_before_any_job(scene, capsys):
    out = scene / "out"
    rc = main(["sweep", str(_sweep_file(scene)), "--workers", "1", "--out", str(out), "--progress", "off"])
    err = _flat(capsys.readouterr().err)
    assert rc == 2 and 'class = "marked.py:Marked"' in err and "--allow-plugins" in err
    assert not (scene / "imported.txt").exists() and not (out / "results.parquet").exists()


def test_the_consent_reaches_the_pool_workers(scene):
    """The job carries the consent: the pool's workers (started after the expansion) run the plugin."""
    from ccs_mj.experiments import sweep
    from ccs_mj.experiments.sweep.jobs import execute, expand

    sw = sweep.load(_sweep_file(scene))
    df = sweep.run(sw, workers=2, out_dir=scene / "out", progress="off", allow_plugins=True)
    assert list(df["status"]) == ["ok", "ok"], list(df["error"])
    assert set(df["plugins.planner"]) == {"marked.py:Marked"}
    jobs = expand(sw, allow_plugins=[str(scene / "marked.py")])
    assert all(j.plugins == (str((scene / "marked.py").resolve()),) for j in jobs)
    from dataclasses import replace

    row = execute(replace(jobs[0], plugins=False))  # a worker without the consent refuses the plugin
    assert row["status"] == "error" and "consent" in row["error"]


def test_a_gym_environment_never_imports_plugin_code(scene):
    pytest.importorskip("gymnasium")
    from ccs_mj.app.gym import NeedleSteeringEnv

    env = NeedleSteeringEnv(str(scene / "scene.toml"))
    env.reset(seed=0)
    env.close()
    assert not (scene / "imported.txt").exists()


def test_the_consent_reaches_dask_workers(scene):
    """Dask's workers are fresh processes (spawned): they import the plugin only because the job says so."""
    pytest.importorskip("distributed")
    from ccs_mj.experiments import sweep
    (scene / "imported.txt").unlink(missing_ok=True)
    df = sweep.run(sweep.load(_sweep_file(scene)), dask="local", workers=1, progress="off", allow_plugins=True)
    assert list(df["status"]) == ["ok", "ok"], list(df["error"])


def test_the_allowlist_hint_of_the_message_works(scene, monkeypatch, tmp_path_factory):
    """The entry the message suggests allows the class, from any working directory."""
    import re

    monkeypatch.chdir(tmp_path_factory.mktemp("elsewhere"))
    sc = S.load(scene / "scene.toml")
    with pytest.raises(ScenarioError) as err:
        require_consent(sc)
    entry = re.search(r'allow_plugins=\["([^"]+)"\]', str(err.value)).group(1)
    assert entry == f"{(scene / 'marked.py').resolve()}:Marked"
    with plugins_allowed([entry]):
        require_consent(sc)


def test_a_class_set_on_the_command_line_is_consent_for_it(scene, capsys):
    """``--set planner.class=...`` is typed by the user, as ``--planner-class`` is."""
    (scene / "plain.toml").write_text((scene / "scene.toml").read_text().replace('class = "marked.py:Marked"\n', ""))
    rc = main(["run", "--scenario", str(scene / "plain.toml"), "--case", "preop", "--no-video",
               "--out", str(scene / "o"), "--set", f"planner.class={scene / 'marked.py'}:Marked"])
    assert rc == 0, capsys.readouterr().err
    assert (scene / "imported.txt").exists()
