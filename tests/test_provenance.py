"""Self-describing outputs: every summary.json names its code, its scenario and its options."""

import json
from pathlib import Path

import pytest

from ccs_mj.app import runner
from ccs_mj.core import provenance as P
from ccs_mj.experiments.sweep import spec
from ccs_mj.experiments.sweep.jobs import expand
from ccs_mj.scenario.schema import from_dict, load


def test_run_records_code_scenario_and_options(tmp_path: Path) -> None:
    sc = load("paper").with_overrides({"sim.max_time": 3.0})
    res = runner.run(sc, 1, 4, "open-loop", open_loop="3,0", out_dir=tmp_path, options={"why": "test"})
    prov = json.loads((tmp_path / "summary.json").read_text())["provenance"]
    assert prov == res.summary["provenance"]
    assert prov["schema_version"] == P.SCHEMA_VERSION and prov["options"] == {"why": "test"}
    assert prov["code_version"].startswith(prov["ccs_mj_version"])
    if prov["git_rev"] is not None:
        assert len(prov["git_rev"]) == 40 and prov["code_version"].endswith(prov["git_rev"][:12])
    # the copy of the resolved scenario beside the run is that scenario, with the same hash
    doc = json.loads((tmp_path / "scenario.json").read_text())
    again = from_dict(doc["raw"], name=doc["name"])
    assert doc["hash"] == prov["scenario_hash"] == P.scenario_digest(again.name, again.raw)
    assert again.sim.max_time == 3.0


def test_run_and_sweep_hash_a_scenario_alike() -> None:
    sc = load("paper")
    job = expand(spec.make("paper", cases=["preop"], targets=[1], seeds=[0]))[0]
    assert job.scenario_hash == P.scenario_digest(sc.name, sc.raw)


def test_digest_is_canonical() -> None:
    assert P.digest({"b": 1, "a": [1.0, 2]}) == P.digest({"a": [1.0, 2], "b": 1})
    assert P.digest({"a": 1}) != P.digest({"a": 2}) and len(P.digest({}, 20)) == 20


def test_a_checkout_records_its_git_revision():
    """Run from a git checkout, the code records that checkout's commit (the package's place in the tree
    decides where the checkout is: moving a module must not lose it)."""
    import subprocess

    from ccs_mj.core.provenance import git_revision

    root = Path(__file__).resolve().parents[1]
    if not (root / ".git").exists():
        pytest.skip("not a git checkout")
    head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    assert git_revision() == head


def test_the_bench_finds_its_scripts():
    from ccs_mj.tools.bench import BENCH_DIR

    assert (BENCH_DIR / "bench_planner.py").is_file(), BENCH_DIR
