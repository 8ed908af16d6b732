"""The planner's speed-ups change nothing: pinned static trees, and the exact early-outs decide as the full checks.

``tests/data/static_plan_pin.json`` holds, for two (target, seed) pairs of the paper scenario, every
one of the 200 preoperative trees' iterations, nodes, rewires and cost (None = no solution) and the
selected tree, as planned by the code before its speed-ups (same random stream, so the
same trees). Costs are compared to 1e-9 (another CPU may round a last bit differently); the
integers exactly.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ccs_mj.app.assembly import problem_from_scenario
from ccs_mj.planning.geometry import plane_angle, steer
from ccs_mj.planning.problem import StartState, make_problem
from ccs_mj.planning.rrtstar import Planner, Tree, plan_static, random_sampler
from ccs_mj.planning.space import Sampler
from ccs_mj.planning.validity import _constraint_rows
from ccs_mj.scenario.schema import load

PIN = Path(__file__).parent / "data" / "static_plan_pin.json"


@pytest.mark.parametrize("key", ["target1_seed0", "target3_seed1"])
def test_static_plan_gives_the_pinned_trees(key: str) -> None:
    want = json.loads(PIN.read_text())[key]
    target, seed = int(key[6]), int(key.split("seed")[1])
    sc = load("paper")
    r = plan_static(problem_from_scenario(sc, target), sc.planner, np.random.default_rng(seed), trees=200)
    assert r.best == want["best"]
    assert [t.iterations for t in r.trajectories] == want["iterations"]
    assert [t.nodes for t in r.trajectories] == want["nodes"]
    assert [t.rewires for t in r.trajectories] == want["rewires"]
    got = [t.cost if t.valid else None for t in r.trajectories]
    assert [c is None for c in got] == [c is None for c in want["cost"]]
    assert np.allclose([c for c in got if c is not None], [c for c in want["cost"] if c is not None],
                       rtol=0, atol=1e-9)


def _random_arcs(rng: np.random.Generator, planner: Planner, n: int) -> list[tuple]:
    """(p, t, b_in, q) with the start state of ``planner`` and random targets ahead of it."""
    st = planner.problem.start
    out = []
    for _ in range(n):
        q = st.position + np.array([rng.uniform(5, 160), *rng.uniform(-40, 40, 2)])
        b = rng.normal(size=3)
        b -= (b @ st.tangent) * st.tangent
        out.append((st.position, st.tangent, b / np.linalg.norm(b), q))
    return out


def test_connect_with_a_cost_limit_rejects_only_arcs_that_cannot_beat_it() -> None:
    sc = load("paper")
    planner = Planner(problem_from_scenario(sc, 1), sc.planner)
    rng = np.random.default_rng(3)
    pruned = kept = 0
    for p, t, b, q in _random_arcs(rng, planner, 400):
        full = planner.connect(p, t, b, q)
        c0 = float(rng.uniform(0.0, 2.0))
        c_max = c0 + float(rng.uniform(0.0, 3.0))
        lim = planner.connect(p, t, b, q, (c0, c_max))
        if lim is None:
            # either infeasible, or no cheaper than c_max with the full check as well
            assert full is None or c0 + planner.seg_cost(full[0], full[6], full[7]) >= c_max
            pruned += full is not None
        else:
            assert full is not None and all(np.array_equal(x, y) for x, y in zip(lim, full, strict=True))
            kept += 1
    assert pruned > 10 and kept > 10  # both branches are exercised


def test_opt_new_parent_early_out_keeps_the_best_parent() -> None:
    # a tree grown on the paper problem: the parent chosen with the early-out is the one of the full search
    sc = load("paper")
    prob = problem_from_scenario(sc, 2)
    planner = Planner(prob, sc.planner)
    tree = Tree(prob.start, 60)
    planner.grow(tree, random_sampler(Sampler(prob, sc.planner, np.random.default_rng(5))), "proposed", 60)
    rng = np.random.default_rng(6)
    checked = 0
    for _ in range(200):
        q = np.array([rng.uniform(20, 170), *rng.uniform(-30, 30, 2)])
        cand = np.flatnonzero(tree.P[: tree.n, 0] < q[0])
        if cand.size < 2:
            continue
        i0 = int(cand[0])
        a = planner.connect(tree.P[i0], tree.T[i0], tree.B[i0], q)
        if a is None:
            continue
        rho, _phi, L, n, b, tq, rot, dmin = a
        best = (i0, rho, n, b, tq, L, rot, dmin, tree.cost[i0] + planner.seg_cost(rho, rot, dmin))
        got = planner._opt_new_parent(tree, q, cand, best)
        # brute force: every feasible candidate's cost, the strictly cheapest first in lower-bound order wins
        costs = {}
        for i in cand.tolist():
            arc = planner.connect(tree.P[i], tree.T[i], tree.B[i], q)
            if arc is not None:
                costs[i] = tree.cost[i] + planner.seg_cost(arc[0], arc[6], arc[7])
        assert math.isclose(got[8], min(costs.values()), rel_tol=0, abs_tol=1e-12)
        checked += 1
    assert checked > 20


def test_constraint_rows_are_built_once_and_read_only() -> None:
    u1, b1, m1 = _constraint_rows(45.0)
    u2, _b2, m2 = _constraint_rows(45.0)
    assert u1 is u2 and m1 is m2
    assert not m1.flags.writeable and not b1.flags.writeable
    t, n = np.array([0.6, 0.0, 0.8]), np.array([-0.8, 0.0, 0.6])
    a, b = m1 @ np.concatenate((t, n))
    assert np.allclose(a[:5], u1 @ t) and np.allclose(b[:5], u1 @ n)  # u·t(s) = (u·t) cos + (u·n) sin
    assert np.allclose(a[5:8], -n) and np.allclose(b[5:8], t)  # p(s) − c = (−n cos + t sin)/ρ


def test_segment_plane_angles_match_one_call_per_segment() -> None:
    prob = make_problem(StartState.make(np.zeros(3), np.array([1.0, 0, 0])), [150, 20, 10])
    sc = load("paper")
    r = plan_static(prob, sc.planner, np.random.default_rng(0), trees=5)
    segs = r.best_trajectory.segments
    assert len(segs) >= 1
    for s in segs:
        assert s.plane_angle == float(plane_angle(s.start_tangent, s.normal))
        a = steer(s.start.tolist(), s.start_tangent.tolist(), s.end.tolist())
        assert a is not None and math.isclose(a[0], s.curvature, rel_tol=1e-9)
