"""The co-simulation loop: MuJoCo physics + the needle-tip model + a commander.

Data flow of one control tick (every ``control_dt``, a whole number of physics steps)::

    measured joints (MuJoCo) ──► tip model integrated over the last tick from the
    *measured* joint motion (v_x = ṡ, δ_in = δcosθ, δ_off = δsinθ) ──► disturbances ──►
    log row ──► commander (open-loop program, or planner + chained-form controller)
    ──► joint references (PD inside mj_step) + tissue load + mocap bodies ──► physics

Units: mm, s, rad here; :mod:`ccs_mj.robot.plant` converts to SI. The commander is any object
with ``command(tick) -> Command``; see :class:`OpenLoopProgram`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ccs_mj.controllers.pd import PDGains
from ccs_mj.environment import Disturbances, Environment
from ccs_mj.robot import plant as mjm
from ccs_mj.runlog import Recorder, atomic_write_json, atomic_write_npz
from ccs_mj.scenario import ProgramStep, Scenario
from ccs_mj.tissue import TissueParams

# Joint limits of the shipped robot (models/ccs_robot.xml), needle units.
CANNULA_RANGE_MM = (0.0, 210.0)
STYLET_RANGE_MM = (0.0, 8.0)


@dataclass(frozen=True)
class Tick:
    """What a commander sees at a control tick (needle units, world frame)."""

    index: int
    t: float  # [s]
    tip: np.ndarray  # (7,) tip state q = [x, y, z, β, γ, δ_in, δ_off]
    joints: np.ndarray  # (3,) measured [s mm, δ mm, θ rad]
    joint_rates: np.ndarray  # (3,)
    obstacles: np.ndarray  # (M, 3) obstacle centres now [mm]
    obstacle_radius: np.ndarray  # (M,)
    target: np.ndarray  # (3,) target now [mm]


@dataclass(frozen=True)
class Command:
    """Joint references for the next tick; ``desired`` is the tracked point (or None)."""

    q_ref: np.ndarray  # (3,) [s mm, δ mm, θ rad]
    qd_ref: np.ndarray  # (3,) [mm/s, mm/s, rad/s]
    desired: np.ndarray | None = None  # (3,) [mm]
    stop: str | None = None  # a stop reason, e.g. "target_depth"


class Commander(Protocol):
    def command(self, tick: Tick) -> Command: ...


class OpenLoopProgram:
    """Insert at speed ``v_d`` with a constant or piecewise-constant stylet (δ, θ).

    ``steps`` are held until their ``until_mm`` of inserted length; after the last step
    the last (δ, θ) is kept. The run stops at ``length_mm`` of inserted length.
    """

    def __init__(self, steps: tuple[ProgramStep, ...], v_d: float, length_mm: float) -> None:
        if not steps:
            raise ValueError("an open-loop program needs at least one (delta, theta) step")
        for st in steps:
            if not STYLET_RANGE_MM[0] <= st.delta <= STYLET_RANGE_MM[1]:
                raise ValueError(f"open-loop delta {st.delta} mm is outside the stylet range "
                                 f"{STYLET_RANGE_MM[0]}..{STYLET_RANGE_MM[1]} mm")
        if not 0 < length_mm <= CANNULA_RANGE_MM[1]:
            raise ValueError(f"insertion length {length_mm} mm must be in (0, {CANNULA_RANGE_MM[1]}] mm")
        self.steps = steps
        self.v_d = v_d
        self.length_mm = length_mm
        self._ends = np.array([s.until_mm for s in steps])

    def stylet_at(self, s_mm: float) -> tuple[float, float]:
        """(δ [mm], θ [rad]) the program asks for at inserted length ``s_mm``."""
        i = min(int(np.searchsorted(self._ends, s_mm, side="right")), len(self.steps) - 1)
        return self.steps[i].delta, math.radians(self.steps[i].theta_deg)

    def command(self, tick: Tick) -> Command:
        s_ref = min(self.v_d * tick.t, self.length_mm)
        delta, theta = self.stylet_at(s_ref)
        sd = self.v_d if s_ref < self.length_mm else 0.0
        # the cannula settles against friction: stop within 0.01 mm, or 1 s after the ramp ended
        done = s_ref >= self.length_mm and (tick.joints[0] >= self.length_mm - 0.01
                                             or tick.t > self.length_mm / self.v_d + 1.0)
        stop = "length_reached" if done else None
        return Command(np.array([s_ref, delta, theta]), np.array([sd, 0.0, 0.0]), None, stop)


def advance_tip(q: np.ndarray, j0: np.ndarray, j1: np.ndarray, k: float) -> np.ndarray:
    """Integrate the tip model over one tick from measured joints ``j0`` to ``j1``.

    Inserted length and offsets are taken linear in time over the tick. β and γ are then
    exact quadratics, and the position is Simpson's rule (= RK4 for this system) of the
    tangent over the tick: fourth order in the tick, in pure Python for speed.
    """
    ds = float(j1[0] - j0[0])
    a0, b0 = j0[1] * math.cos(j0[2]), j0[1] * math.sin(j0[2])
    a1, b1 = j1[1] * math.cos(j1[2]), j1[1] * math.sin(j1[2])
    x, y, z, beta, gamma = (float(v) for v in q[:5])
    kd = k * ds

    def ang(tau: float) -> tuple[float, float]:
        return (beta + kd * (a0 * tau + 0.5 * (a1 - a0) * tau * tau),
                gamma + kd * (b0 * tau + 0.5 * (b1 - b0) * tau * tau))

    px = py = pz = 0.0
    for tau, w in ((0.0, 1.0), (0.5, 4.0), (1.0, 1.0)):
        bt, gt = ang(tau)
        cb = math.cos(bt)
        px += w * math.cos(gt) * cb
        py += w * math.sin(gt) * cb
        pz -= w * math.sin(bt)
    b1_, g1_ = ang(1.0)
    f = ds / 6.0
    return np.array([x + f * px, y + f * py, z + f * pz, b1_, g1_, a1, b1])


@dataclass
class RunResult:
    summary: dict[str, Any]
    log: dict[str, np.ndarray]
    out_dir: Path | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def _clearance(tip_p: np.ndarray, obstacles: np.ndarray, radius: np.ndarray, needle_r: float) -> float:
    """Smallest tip-to-obstacle-surface distance over a run: tip (N, 3), obstacles (N, M, 3)."""
    if len(radius) == 0 or len(tip_p) == 0:
        return math.inf
    return float((np.linalg.norm(obstacles - tip_p[:, None, :], axis=2) - radius - needle_r).min())


def run_cosim(
    sc: Scenario,
    target_index: int,
    commander: Commander | Callable[[Environment, Any], Commander],
    rng: np.random.Generator,
    *,
    case: str = "open-loop",
    seed: int | None = None,
    static: bool = False,
    disturbances: bool = True,
    out_dir: Path | None = None,
    checkpoint_every_s: float = 30.0,
    extra_summary: Callable[[dict[str, np.ndarray]], dict[str, Any]] | None = None,
    extra_log: Callable[[], dict[str, np.ndarray]] | None = None,
    on_tick: Callable[[Tick, Command], None] | None = None,
) -> RunResult:
    """Run one co-simulation and (if ``out_dir``) write ``log.npz`` and ``summary.json``.

    ``commander`` is a :class:`Commander` or a factory ``f(environment, sim_model)`` that
    builds one (closed-loop commanders need the environment). ``static`` freezes
    obstacles and target; ``disturbances=False`` disables the tip offsets.
    ``extra_summary(log)`` and ``extra_log()`` add fields to every summary/log written
    (checkpoints included), so an interrupted closed-loop run keeps them too.
    """
    wall0 = time.perf_counter()
    sim_p = sc.sim
    n_sub = sim_p.steps_per_tick
    dt = sim_p.control_dt
    env = Environment.from_scenario(sc, target_index, rng, static=static)
    dist = Disturbances(sc.disturbance if disturbances else type(sc.disturbance)(), rng)
    gains = sc.joints if isinstance(sc.joints, PDGains) else PDGains()
    tissue = sc.tissue if isinstance(sc.tissue, TissueParams) else TissueParams()
    tgt = sc.target(target_index)
    sim = mjm.build_model([(o.center, o.radius) for o in sc.obstacles], tgt.position, tgt.tolerance,
                          sc.needle.diameter, gains)
    sim.model.opt.timestep = sim_p.physics_dt
    if callable(commander) and not hasattr(commander, "command"):
        commander = commander(env, sim)
    setup_s = time.perf_counter() - wall0  # model build and commander (e.g. the preoperative plan)
    wall0 = time.perf_counter()
    k = sc.needle.k
    needle_r = 0.5 * sc.needle.diameter
    m = len(sc.obstacles)
    rec = Recorder({"t": (), "tip": (5,), "delta": (2,), "joints": (3,), "joints_ref": (3,),
                    "joint_force": (3,), "disturbance_offset": (3,), "target": (3,), "obstacles": (m, 3),
                    "desired": (3,)}, capacity=int(sim_p.max_time / dt) + 2)
    q = np.array([*sc.entry.position, sc.entry.beta, sc.entry.gamma, 0.0, 0.0])
    joints, rates = mjm.read_joints(sim)
    offset_total = np.zeros(3)
    stop_reason = "max_time"
    complete = False
    radius = env.obstacle_radius
    max_ticks = int(round(sim_p.max_time / dt))
    next_ckpt = checkpoint_every_s
    nan3 = np.full(3, np.nan)
    # 1 mm of slack: at the entry point the tip sits on the workspace boundary
    ws_lo, ws_hi = [v - 1.0 for v in sc.workspace.min], [v + 1.0 for v in sc.workspace.max]
    io = mjm.TickIO(sim, tissue)
    next_dist_depth = dist.depths[0] if dist.depths else math.inf

    times = np.arange(max_ticks + 1) * dt
    obs_all = env.obstacles.at_many(times)
    tgt_all = env.target.at_many(times)[:, 0]
    moving = bool(env.obstacles.amplitude.any() or env.target.amplitude.any())

    def summary(done: bool, t_now: float) -> dict[str, Any]:
        wall = time.perf_counter() - wall0
        log = rec.arrays()
        clear = _clearance(log["tip"][:, :3], log["obstacles"], radius, needle_r)
        out = {
            "scenario": sc.name, "seed": seed, "case": case, "target_index": target_index,
            "complete": done, "stop_reason": stop_reason if done else "interrupted",
            "sim_time_s": t_now, "wall_time_s": wall, "realtime_factor": t_now / wall if wall > 0 else None,
            "setup_time_s": setup_s,
            "inserted_length_mm": float(joints[0]), "tip_final": q[:5].tolist(),
            "min_clearance_mm": clear, "collided": bool(clear <= 0.0),
            "target_error_mm": float(np.linalg.norm(q[:3] - env.target_position(t_now))),
            "disturbances_applied": [{"depth_mm": dd, "offset_mm": o.tolist()} for dd, o in dist.applied],
            "physics_dt": sim_p.physics_dt, "control_dt": dt,
            "mujoco_warnings": mjm.warnings(sim),
        }
        if extra_summary is not None and len(log["t"]):
            out.update(extra_summary(log))
        return out

    def write(done: bool, t_now: float) -> dict[str, Any]:
        s = summary(done, t_now)
        if out_dir is not None:
            log = rec.arrays()
            log["obstacle_radius"] = radius.copy()
            if extra_log is not None:
                log.update(extra_log())
            atomic_write_npz(Path(out_dir) / "log.npz", log)
            atomic_write_json(Path(out_dir) / "summary.json", s)
        return s

    t = 0.0
    try:
        for i in range(max_ticks + 1):
            t = i * dt
            jl, rl = io.read()
            joints_new, rates = np.array(jl), np.array(rl)
            if i > 0:
                q = advance_tip(q, joints, joints_new, k)
            joints = joints_new
            if jl[0] >= next_dist_depth:
                cb = math.cos(q[3])
                off = dist.offset(jl[0], np.array([math.cos(q[4]) * cb, math.sin(q[4]) * cb, -math.sin(q[3])]))
                next_dist_depth = dist.depths[len(dist.applied)] if len(dist.applied) < len(dist.depths) else math.inf
                if off is not None:
                    q[:3] += off
                    offset_total = offset_total + off
            obs = obs_all[i]
            tgt_now = tgt_all[i]
            tick = Tick(i, t, q, joints, rates, obs, radius, tgt_now)
            cmd = commander.command(tick)
            rec.append(t=t, tip=q[:5], delta=q[5:], joints=joints, joints_ref=cmd.q_ref,
                       joint_force=sim.data.actuator_force[sim.act_ids], disturbance_offset=offset_total,
                       target=tgt_now, obstacles=obs, desired=nan3 if cmd.desired is None else cmd.desired)
            if on_tick is not None:
                on_tick(tick, cmd)
            if cmd.stop is not None:
                stop_reason = cmd.stop
                break
            x, y, z = q[0], q[1], q[2]
            if not (ws_lo[0] <= x <= ws_hi[0] and ws_lo[1] <= y <= ws_hi[1] and ws_lo[2] <= z <= ws_hi[2]):
                stop_reason = "workspace_exit"
                break
            if not (STYLET_RANGE_MM[0] - 0.05 <= jl[1] <= STYLET_RANGE_MM[1] + 0.05) or jl[0] > CANNULA_RANGE_MM[1]:
                stop_reason = "joint_limit"
                break
            if i == max_ticks:
                break
            io.write(cmd.q_ref, cmd.qd_ref, jl[0], q)
            if moving or i == 0:
                io.write_scene(obs, tgt_now)
            mjm.step(sim, n_sub)
            if out_dir is not None and t >= next_ckpt:
                write(False, t)
                next_ckpt += checkpoint_every_s
        complete = True
    finally:
        s = write(complete, t)
    log = rec.arrays()
    log["obstacle_radius"] = radius.copy()
    if extra_log is not None:
        log.update(extra_log())
    return RunResult(s, log, out_dir)
