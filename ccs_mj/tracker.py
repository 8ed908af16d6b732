"""Closed loop: planner → arc reference → chained-form controller → joint references.

Case I (``preop``): the preoperative static plan (``trees_static`` trees, Algorithm 1)
is tracked to the end. Case II (``intraop``): every ``replan_interval_mm`` of insertion
(and at once when the tip is more than ``replan_deviation_mm`` off the desired point,
e.g. after a disturbance) the intraoperative planner (Algorithm 2) replans from the tip
state predicted at the hand-over tick, with obstacles and target where they are now; the
controller switches to the new trajectory at that tick. A failed replan keeps the last
valid trajectory. With ``motion_aware`` (default) both planners check moving obstacles
where they can be when the tip gets there (:mod:`ccs_mj.planning.motion`).

Per control tick (mm, s, rad):

    (ξ_d, u_d) from the reference at σ = v_d (t − t0)            (EQUATIONS §4, "arc" timing)
    v = N(q)·(u_d + e_u(ξ_d − ξ(q)))                               (§2-§5)
    commanded offsets (δ_in, δ_off) += (ω_y, ω_z)·dt, |δ| ≤ delta_cap   (eq. 7)
    joint references s += v_x·dt, (δ, θ) = joint map of the commanded offsets

θ is kept where it was while δ ≈ 0 (undefined there) and unwrapped so the reference is
continuous; the rate references are the finite differences of the next tick's values, so
the PD servo (inside ``mj_step``) sees continuous ramps.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ccs_mj import kinematics as kin
from ccs_mj.controllers import chained, fast
from ccs_mj.controllers.chained import ChainedGains
from ccs_mj.controllers.reference import ArcReference
from ccs_mj.cosim import STYLET_RANGE_MM, Command, RunResult, Tick, run_cosim
from ccs_mj.environment import Environment
from ccs_mj.errors import UserError
from ccs_mj.planning.intraop import plan_intraop
from ccs_mj.planning.motion import motion_from_environment
from ccs_mj.planning.params import PlannerParams
from ccs_mj.planning.problem import Problem, StartState, problem_from_scenario
from ccs_mj.planning.result import PlanResult, Trajectory
from ccs_mj.planning.rrtstar import plan_static
from ccs_mj.runlog import atomic_write_json
from ccs_mj.scenario import Scenario

_GAIN_KEYS = {"k1", "k2", "k3", "k4", "k5", "k6", "k7", "normalised"}


@dataclass(frozen=True)
class ControllerParams:
    """The scenario's ``[controller]`` section: chained gains plus execution options."""

    gains: ChainedGains = field(default_factory=ChainedGains)
    delta_cap_mm: float = 7.8  # largest commanded stylet offset (joint range is 0..8 mm)
    handover_ticks: int = 1  # a replan starts from the state predicted this many ticks ahead
    stop_replan_mm: float = 2.0  # no replanning within this depth of the target
    replan_deviation_mm: float = 0.5  # Case II also replans at once when |tip - desired| exceeds this (0: off)
    theta_hold_mm: float = 1e-3  # below this commanded δ, θ is held (undefined at δ = 0)
    motion_aware: bool = True  # plans avoid where moving obstacles can be when the tip gets there

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ControllerParams:
        own = {f.name for f in fields(cls)} - {"gains"}
        unknown = set(d) - own - _GAIN_KEYS
        if unknown:
            raise ValueError(f"unknown key '{sorted(unknown)[0]}' (allowed: {', '.join(sorted(own | _GAIN_KEYS))})")
        gains = ChainedGains.from_dict({k: v for k, v in d.items() if k in _GAIN_KEYS})
        kw: dict[str, Any] = {}
        for key in own & set(d):
            v = d[key]
            if key == "motion_aware":
                if not isinstance(v, bool):
                    raise ValueError(f"'motion_aware' must be true or false, got {v!r}")
                kw[key] = v
            elif isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                raise ValueError(f"'{key}' must be a finite number >= 0, got {v!r}")
            else:
                kw[key] = int(v) if key == "handover_ticks" else float(v)
        p = cls(gains=gains, **kw)
        if not 0 < p.delta_cap_mm <= STYLET_RANGE_MM[1]:
            raise ValueError(f"'delta_cap_mm' must be in (0, {STYLET_RANGE_MM[1]}] mm (the stylet joint range)")
        return p


def reference_from_trajectory(traj: Trajectory) -> ArcReference:
    """The planner's arcs as an :class:`ArcReference` (start point, tangent, normals)."""
    segs = traj.segments
    return ArcReference.from_arcs(segs[0].start, segs[0].start_tangent, np.array([s.normal for s in segs]),
                                  np.array([s.curvature for s in segs]), np.array([s.length for s in segs]))


def start_state_of(q: np.ndarray, k: float) -> StartState:
    """Planner start state of a tip state: position, tangent and the current bending plane."""
    beta, gamma, d_in, d_off = q[3], q[4], q[5], q[6]
    R = kin.rotation(beta, gamma)
    t, y_t, z_t = R[:, 0], R[:, 1], R[:, 2]
    curv = k * (d_off * math.cos(beta) * y_t - d_in * z_t)  # dt/ds (EQUATIONS §7)
    b = np.cross(t, curv) if np.linalg.norm(curv) > 1e-9 else None
    return StartState.make(q[:3], t, b)


@dataclass
class ReplanStats:
    times_ms: list[float] = field(default_factory=list)
    replan_t: list[float] = field(default_factory=list)  # times of successful replans (switch time) [s]
    failures: int = 0
    failure_t: list[float] = field(default_factory=list)
    failure_status: list[str] = field(default_factory=list)


class ChainedTracker:
    """Commander that tracks planned arcs with the chained-form law (and replans in Case II)."""

    def __init__(self, sc: Scenario, env: Environment, problem: Problem | None, plan: PlanResult | None, case: str,
                 ctrl: ControllerParams, params: PlannerParams, rng: np.random.Generator,
                 reference: ArcReference | None = None) -> None:
        """Track ``plan``'s best trajectory (or a given ``reference``, for tests: case ``preop``)."""
        self.sc, self.env, self.problem, self.case = sc, env, problem, case
        self.ctrl, self.params, self.rng = ctrl, params, rng
        self.k = sc.needle.k
        self.v_d = sc.needle.speed
        self.dt = sc.sim.control_dt
        self.trajectory: Trajectory | None = plan.best_trajectory if plan is not None else None
        self.reference = reference if reference is not None else reference_from_trajectory(self.trajectory)
        self.sampler = fast.ArcSampler(self.reference)
        self.t0 = 0.0
        self.trajectories: list[tuple[float, Trajectory]] = [(0.0, self.trajectory)] if self.trajectory else []
        self.pending: tuple[int, Trajectory, ArcReference] | None = None
        self.stats = ReplanStats()
        self.next_replan_mm = params.replan_interval_mm
        self.s_ref = 0.0
        self.d_cmd: tuple[float, float] = (0.0, 0.0)
        self.theta_ref = 0.0

    # -- replanning ---------------------------------------------------------------------------

    def _replan(self, tick: Tick, v: tuple[float, float, float]) -> None:
        """Plan from the tip state predicted ``handover_ticks`` ahead under the current input ``v``."""
        q = tick.tip.copy()
        h = self.ctrl.handover_ticks * self.dt
        if h > 0:
            q = kin.rk4_step(q, np.array(v), self.k, h)
        start = start_state_of(q, self.k)
        motion = None
        if self.ctrl.motion_aware and self.env.obstacles.amplitude.any():
            motion = motion_from_environment(self.env, tick.t + h, self.v_d)
        prob = self.problem.with_environment(tick.obstacles, tick.target, start, motion=motion)
        t_wall = time.perf_counter()
        res = plan_intraop(prob, self.params, self.rng, self.trajectory)
        self.stats.times_ms.append(1e3 * (time.perf_counter() - t_wall))
        traj = res.best_trajectory
        if traj is None:
            self.stats.failures += 1
            self.stats.failure_t.append(tick.t)
            self.stats.failure_status.append(res.status.name)
            return
        self.pending = (tick.index + self.ctrl.handover_ticks, traj, reference_from_trajectory(traj))

    # -- the commander -------------------------------------------------------------------------

    def command(self, tick: Tick) -> Command:
        q = tick.tip
        if self.pending is not None and tick.index >= self.pending[0]:
            _, self.trajectory, self.reference = self.pending
            self.sampler = fast.ArcSampler(self.reference)
            self.t0 = tick.t
            self.pending = None
            self.stats.replan_t.append(tick.t)
            self.trajectories.append((tick.t, self.trajectory))
        if tick.tip[0] >= tick.target[0]:
            return self._hold(tick, "target_depth")
        sigma = self.v_d * (tick.t - self.t0)
        if self.case == "preop" and sigma > self.reference.total_length + 2.0:
            return self._hold(tick, "trajectory_end")
        # v = N(q)(u_d + e_u): the scalar fast path of chained.control (tests/test_fast.py)
        (vx, wy, wz), p = fast.track(q.tolist(), self.sampler, tick.t, self.t0, self.v_d, self.ctrl.gains, self.k)
        if not (math.isfinite(vx) and math.isfinite(wy) and math.isfinite(wz)):
            return self._hold(tick, "controller_singular")
        if self.case == "intraop" and self.pending is None and tick.target[0] - q[0] > self.ctrl.stop_replan_mm:
            due = tick.joints[0] >= self.next_replan_mm
            if not due and self.ctrl.replan_deviation_mm > 0:  # event trigger, e.g. after a disturbance
                due = math.dist(p, q[:3]) > self.ctrl.replan_deviation_mm
            if due:
                self.next_replan_mm = tick.joints[0] + self.params.replan_interval_mm
                self._replan(tick, (max(vx, 0.0), wy, wz))
        vx = max(vx, 0.0)  # the needle only moves forward
        # commanded offsets for the next tick, capped at delta_cap
        d_next = (self.d_cmd[0] + wy * self.dt, self.d_cmd[1] + wz * self.dt)
        mag = math.hypot(*d_next)
        if mag > self.ctrl.delta_cap_mm:
            d_next = (d_next[0] * self.ctrl.delta_cap_mm / mag, d_next[1] * self.ctrl.delta_cap_mm / mag)
        q_ref, qd_ref = self._joint_reference(self.s_ref, self.d_cmd, self.s_ref + vx * self.dt, d_next)
        self.s_ref += vx * self.dt
        self.d_cmd = d_next
        return Command(q_ref, qd_ref, np.array(p))

    def _theta_of(self, d: tuple[float, float], theta_prev: float) -> float:
        if math.hypot(d[0], d[1]) < self.ctrl.theta_hold_mm:
            return theta_prev
        th = math.atan2(d[1], d[0])
        return th + 2.0 * math.pi * round((theta_prev - th) / (2.0 * math.pi))  # continuous

    def _joint_reference(self, s0: float, d0: tuple[float, float], s1: float, d1: tuple[float, float]) -> tuple:
        th0 = self.theta_ref
        th1 = self._theta_of(d1, th0)
        self.theta_ref = th1
        dl0, dl1 = math.hypot(*d0), math.hypot(*d1)
        q_ref = np.array([s0, dl0, th0])
        qd_ref = np.array([(s1 - s0) / self.dt, (dl1 - dl0) / self.dt, (th1 - th0) / self.dt])
        return q_ref, qd_ref

    def _hold(self, tick: Tick, reason: str) -> Command:
        q_ref = np.array([self.s_ref, math.hypot(*self.d_cmd), self.theta_ref])
        p = np.array(self.sampler.sample(self.v_d * (tick.t - self.t0))[0])
        return Command(q_ref, np.zeros(3), p, stop=reason)


def _stats(x: np.ndarray) -> dict[str, float]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"mean": math.nan, "std": math.nan, "max": math.nan, "median": math.nan, "p99": math.nan}
    return {"mean": float(x.mean()), "std": float(x.std()), "max": float(x.max()),
            "median": float(np.median(x)), "p99": float(np.percentile(x, 99))}


def closed_loop_summary(log: dict[str, np.ndarray], tracker: ChainedTracker) -> dict[str, Any]:
    """The closed-loop fields of ``summary.json`` (names documented in README)."""
    from ccs_mj.controllers.pd import JOINT_NAMES

    err = np.linalg.norm(log["tip"][:, :3] - log["desired"], axis=1)
    joints, ref = log["joints"], log["joints_ref"]
    rms = np.sqrt(np.nanmean((ref - joints) ** 2, axis=0)) if len(joints) else np.full(3, np.nan)
    rt = np.array(tracker.stats.times_ms)
    return {
        "tracking_error_mm": _stats(err),
        "replans": len(tracker.stats.replan_t),
        "replan_failures": tracker.stats.failures,
        "replan_ms": ({"median": float(np.median(rt)), "p95": float(np.percentile(rt, 95)), "max": float(rt.max())}
                      if rt.size else {"median": None, "p95": None, "max": None}),
        "stylet_rotation_total_deg": float(np.degrees(np.abs(np.diff(joints[:, 2])).sum())),
        "stylet_translation_travel_mm": float(np.abs(np.diff(joints[:, 1])).sum()),
        "joint_tracking_rms": {name: float(v) for name, v in zip(JOINT_NAMES, rms, strict=True)},
        "joint_tracking_rms_units": {"cannula_translation": "mm", "stylet_translation": "mm",
                                     "stylet_rotation": "rad"},
        "controller_gains": tracker.ctrl.gains.to_dict(),
    }


def preoperative_plan(sc: Scenario, target_index: int, rng: np.random.Generator, params: PlannerParams,
                      env: Environment | None = None, motion_aware: bool = True) -> tuple[Problem, PlanResult]:
    """Algorithm 1 from the entry point with the initial environment; UserError if infeasible.

    With ``env`` and ``motion_aware``, moving obstacles are checked where they can be when the
    tip gets there (their motion as known at t = 0, see :mod:`ccs_mj.planning.motion`). If no
    tree finds such a trajectory, the plan falls back to the obstacles' initial positions
    (``plan.info["motion_aware"]`` says which; the intraoperative replans stay motion-aware).
    """
    problem = problem_from_scenario(sc, target_index)
    plan = None
    if motion_aware and env is not None and env.obstacles.amplitude.any():
        robust = problem.with_environment(motion=motion_from_environment(env, 0.0, sc.needle.speed))
        plan = plan_static(robust, params, rng)
        plan.info["motion_aware"] = True
    if plan is None or plan.best_trajectory is None:
        plan = plan_static(problem, params, rng)
        plan.info["motion_aware"] = False
    if plan.best_trajectory is None:
        raise UserError(
            f"no feasible trajectory to target {target_index} of scenario '{sc.name}' "
            f"(planner status {plan.status.name}, {len(plan.trajectories)} trees of {params.max_iterations} "
            "iterations): move the target or obstacles, or raise [planner] trees_static / max_iterations"
        )
    return problem, plan


def run_closed_loop(sc: Scenario, target_index: int, seed: int | None, case: str, rng: np.random.Generator, *,
                    static: bool = False, disturbances: bool = True, out_dir: Path | None = None) -> RunResult:
    """Case I (``preop``) or Case II (``intraop``) through the co-simulation."""
    if case not in ("preop", "intraop"):
        raise ValueError(f"case must be 'preop' or 'intraop', got {case!r}")
    ctrl = sc.controller if isinstance(sc.controller, ControllerParams) else ControllerParams()
    params = sc.planner if isinstance(sc.planner, PlannerParams) else PlannerParams()
    try:
        chained.check_speed(ctrl.gains, sc.needle.speed)
    except ValueError as exc:
        raise UserError(f"{sc.source}: [controller] / [needle].speed: {exc}") from None
    plan_rng, run_rng = rng.spawn(2)
    holder: dict[str, Any] = {}

    def factory(env: Environment, _sim: Any) -> ChainedTracker:
        problem, plan = preoperative_plan(sc, target_index, plan_rng, params, env, ctrl.motion_aware)
        holder["plan"] = plan
        holder["t"] = ChainedTracker(sc, env, problem, plan, case, ctrl, params, plan_rng)
        return holder["t"]

    res = run_cosim(sc, target_index, factory, run_rng, case=case, seed=seed, static=static,
                    disturbances=disturbances, out_dir=out_dir,
                    extra_summary=lambda log: closed_loop_summary(log, holder["t"]),
                    extra_log=lambda: {"replan_t": np.array(holder["t"].stats.replan_t)})
    tracker, plan = holder["t"], holder["plan"]
    res.extra["tracker"] = tracker
    res.extra["plan"] = plan
    res.summary["preop_plan"] = {"status": plan.status.name, "time_s": plan.time_s,
                                 "motion_aware": plan.info.get("motion_aware", False),
                                 "valid_trees": sum(t.valid for t in plan.trajectories),
                                 "nodes": plan.best_trajectory.nodes, "cost": plan.best_trajectory.cost}
    if out_dir is not None:
        write_closed_loop(Path(out_dir), res, tracker)
    return res


def write_closed_loop(out: Path, res: RunResult, tracker: ChainedTracker) -> None:
    """``trajectories.json`` (every tracked trajectory, the preoperative candidates) and the final summary."""
    atomic_write_json(out / "trajectories.json", {
        "tracked": [{"t_switch": t, **traj.to_json()} for t, traj in tracker.trajectories],
        "preop_candidates": [tr.to_json() for tr in res.extra["plan"].trajectories if tr.valid],
    })
    atomic_write_json(out / "summary.json", res.summary)
