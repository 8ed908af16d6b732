"""``[planner] parallel_trees``: one generator per preoperative tree, so the plan does not depend on
how the trees are spread over processes; never a pool inside a sweep's worker."""

from __future__ import annotations

import copy
import dataclasses
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ccs_mj.app.assembly import problem_from_scenario
from ccs_mj.core.workers import WORKER_ENV
from ccs_mj.planning import parallel
from ccs_mj.planning.rrtstar import plan_static
from ccs_mj.scenario import schema as S


def _key(res):
    return [(t.valid, t.cost if t.valid else None, t.iterations, t.nodes, t.rewires) for t in res.trajectories]


@pytest.fixture(scope="module")
def paper():
    sc = S.load("paper")
    return problem_from_scenario(sc, 2), dataclasses.replace(sc.planner, parallel_trees=True), sc.planner


def test_parallel_trees_are_the_trees_of_one_process(paper, monkeypatch):
    prob, par, _ = paper
    monkeypatch.setattr(parallel, "workers_for", lambda n: 2)  # a pool even on a one-core machine
    on_pool = plan_static(prob, par, np.random.default_rng(5), trees=40)
    monkeypatch.setattr(parallel, "workers_for", lambda n: 1)
    here = plan_static(prob, par, np.random.default_rng(5), trees=40)
    assert _key(on_pool) == _key(here)
    assert on_pool.status == here.status and on_pool.info["rewires"] == here.info["rewires"]
    assert sum(t.valid for t in here.trajectories) > 0  # a plan that finds something, not a vacuous match


def test_parallel_trees_are_another_random_stream_than_the_shared_generator(paper):
    prob, par, shared = paper
    a = plan_static(prob, par, np.random.default_rng(5), trees=40)
    b = plan_static(prob, shared, np.random.default_rng(5), trees=40)
    assert _key(a) != _key(b)  # documented: parallel_trees makes other plans for the same seed
    c = plan_static(prob, shared, np.random.default_rng(5), trees=40)
    assert _key(b) == _key(c)  # the default is the one shared stream, repeatable


def test_no_pool_inside_a_sweep_worker(monkeypatch):
    monkeypatch.setenv(WORKER_ENV, "1")
    assert parallel.workers_for(200) == 1
    monkeypatch.delenv(WORKER_ENV)
    assert parallel.workers_for(200) == min(200, parallel.available_cores())


def _square_or_die(parent: int, chunk: list[int]) -> list[int]:
    if os.getpid() != parent:  # a child process dies: the pool breaks
        os._exit(3)
    return [x * x for x in chunk]


def test_a_broken_pool_costs_time_not_the_result():
    items = list(range(10))
    assert parallel.map_chunks(_square_or_die, items, (os.getpid(),), 2) == [x * x for x in items]


def test_parallel_trees_key_is_checked_in_the_scenario():
    raw = tomllib.loads(Path(S.resolve("paper")).read_text())
    ok = copy.deepcopy(raw)
    ok["planner"]["parallel_trees"] = True
    assert S.from_dict(ok, source="test.toml").planner.parallel_trees is True
    bad = copy.deepcopy(raw)
    bad["planner"]["parallel_trees"] = "yes"
    with pytest.raises(S.ScenarioError, match="parallel_trees.*true or false") as ei:
        S.from_dict(bad, source="test.toml")
    assert "test.toml" in str(ei.value)
