"""Tests of one PD joint in the MuJoCo model: step, ramp, sine sweep and run-log replay.

Every test runs the shipped scene (``ccs_mj.robot.plant.build_model``) with the in-``mj_step``
PD servo.  The tested joint follows a reference; the other joints are held at their
references by their own PD loops.  The needle--tissue load (``ccs_mj.needle.tissue``) is set for
the current inserted length (the cannula position) before every control tick, so a test
"at depth 100 mm" starts with the cannula at 100 mm under the load of 100 mm inserted.

Units: needle units for positions (s, delta in mm; theta in rad), efforts in SI (N, N*m),
time in s.  Responses are sampled at every physics step.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ccs_mj.controllers import pd
from ccs_mj.controllers.response import (
    StepMetrics,
    SweepMetrics,
    TrackingMetrics,
    bandwidth_3db,
    sine_fit,
    step_metrics,
    tracking_metrics,
)
from ccs_mj.core.errors import UserError
from ccs_mj.needle.tissue import TissueParams
from ccs_mj.robot import plant as mjm
from ccs_mj.robot import servo

JOINT_NAMES = pd.JOINT_NAMES
DEFAULT_STEP: tuple[float, float, float] = (1.0, 1.0, math.radians(30.0))
"""Default step per joint [mm, mm, rad]."""
DEFAULT_RAMP: tuple[float, float, float] = (1.0, 0.5, math.radians(10.0))
"""Default ramp speed per joint [mm/s, mm/s, rad/s]: insertion speed v_d; typical stylet rates."""
JOINT_RANGE_MM: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 210.0), (0.0, 8.0))
"""Slide ranges [mm] of the shipped model (``models/ccs_robot.xml``)."""
FREEZE_ARMATURE = 1e9  # kg or kg*m^2: makes a joint immovable for the ideal tests


@dataclass(frozen=True)
class Conditions:
    """Where and how a joint is tested.

    depth_mm: initial cannula position = inserted length [mm].
    stylet_mm: stylet offset the stylet joint starts from / is held at [mm].
    theta_rad: initial stylet angle [rad].
    tissue: tissue load parameters; ``None`` for no tissue load.
    frictionless: zero the joints' own friction and damping (and no tissue load).
    freeze_others: make the other joints immovable (huge armature) instead of PD-held.
    physics_dt: MuJoCo timestep [s].
    control_dt: control tick [s] (reference update period of ramps and sweeps).
    """

    depth_mm: float = 100.0
    stylet_mm: float = 3.0
    theta_rad: float = 0.0
    tissue: TissueParams | None = TissueParams()
    frictionless: bool = False
    freeze_others: bool = False
    physics_dt: float = 0.001
    control_dt: float = 0.01

    def q0(self) -> np.ndarray:
        """Initial joint vector [mm, mm, rad]."""
        return np.array([self.depth_mm, self.stylet_mm, self.theta_rad])

    @property
    def loaded(self) -> bool:
        return self.tissue is not None and not self.frictionless


@dataclass(frozen=True, eq=False)
class Response:
    """Time series of one test (all three joints recorded).

    ``t`` (N,) [s]; ``ref``, ``q`` (N, 3) [mm, mm, rad]; ``effort`` (N, 3) [N, N, N*m];
    ``limit`` (3,) actuator force limits [N, N, N*m]; ``joint`` the tested joint index.
    """

    kind: str
    joint: int
    t: np.ndarray
    ref: np.ndarray
    q: np.ndarray
    effort: np.ndarray
    limit: np.ndarray

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``ref - q`` of the tested joint [mm or rad]."""
        return self.ref[:, self.joint] - self.q[:, self.joint]


class Rig:
    """A compiled scene prepared for joint tests; gains can be changed between tests."""

    def __init__(self, gains: pd.PDGains | None = None, conditions: Conditions | None = None) -> None:
        self.conditions = Conditions() if conditions is None else conditions
        c = self.conditions
        if not (JOINT_RANGE_MM[0][0] <= c.depth_mm <= JOINT_RANGE_MM[0][1]):
            raise UserError(f"--depth {c.depth_mm} mm is outside the cannula range {JOINT_RANGE_MM[0]} mm")
        sim = mjm.build_model([], (max(c.depth_mm, 1.0) + 20.0, 0.0, 0.0), 1.0, 0.432,
                              pd.PDGains() if gains is None else gains)
        sim.model.opt.timestep = c.physics_dt
        m = sim.model
        if c.frictionless:
            m.dof_frictionloss[sim.dof_ids] = 0.0
            m.dof_damping[sim.dof_ids] = 0.0
        self._armature = m.dof_armature[sim.dof_ids].copy()
        self.sim = sim

    @property
    def gains(self) -> pd.PDGains:
        return self.sim.gains

    def set_gains(self, gains: pd.PDGains) -> None:
        """Write new gains into the compiled model (``ccs_mj.robot.servo.apply_gains``)."""
        servo.apply_gains(self.sim.model, gains, self.sim.act_ids)
        self.sim = dataclasses.replace(self.sim, gains=gains)

    def effective_inertia(self) -> np.ndarray:
        """Diagonal of the joint-space inertia at the current state [kg, kg, kg*m^2]."""
        import mujoco

        m, d = self.sim.model, self.sim.data
        mujoco.mj_forward(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        return M[self.sim.dof_ids, self.sim.dof_ids].copy()

    def _prepare(self, joint: int, q0: np.ndarray) -> None:
        import mujoco

        sim, c = self.sim, self.conditions
        m, d = sim.model, sim.data
        arm = self._armature.copy()
        if c.freeze_others:
            arm[[i for i in range(3) if i != joint]] = FREEZE_ARMATURE
        m.dof_armature[sim.dof_ids] = arm
        mjm.reset(sim)
        d.qpos[sim.qpos_adr] = mjm.to_si(q0)
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)

    def run(self, kind: str, joint: int, q_ref: np.ndarray, qd_ref: np.ndarray, n_sub: Sequence[int] | int,
            q0: np.ndarray | None = None, inserted_mm: np.ndarray | None = None,
            abort_error: float = math.inf) -> Response:
        """Feed a reference tick by tick and record every physics step.

        ``q_ref``/``qd_ref`` (K, 3) [mm, mm, rad] / [mm/s, mm/s, rad/s]: reference at the start of
        tick k and its rate over the tick (the servo ramps it inside ``mj_step``); ``n_sub``
        physics steps per tick (scalar or (K,)).  ``q0`` start position (default ``q_ref[0]``).
        ``inserted_mm`` (K,) inserted length for the tissue load per tick (default: the
        measured cannula position).  Stops early (record truncated) once the tested joint's
        error exceeds ``abort_error`` [mm or rad] or becomes non-finite.
        """
        import mujoco

        sim, c = self.sim, self.conditions
        m, d = sim.model, sim.data
        q_ref = np.asarray(q_ref, dtype=float)
        qd_ref = np.asarray(qd_ref, dtype=float)
        K = q_ref.shape[0]
        subs = np.broadcast_to(np.asarray(n_sub, dtype=int), (K,))
        self._prepare(joint, q_ref[0] if q0 is None else np.asarray(q0, dtype=float))
        N = int(subs.sum())
        h = float(m.opt.timestep)
        ref, q, eff = np.empty((N + 1, 3)), np.empty((N + 1, 3)), np.empty((N + 1, 3))
        q[0] = mjm.read_joints(sim)[0]
        ref[0] = q_ref[0]
        eff[0] = 0.0
        qa, ai = sim.qpos_adr, sim.act_ids
        scale = np.array([1e3, 1e3, 1.0])
        n = 0
        for k in range(K):
            if c.loaded:
                s = float(d.qpos[qa[0]] * 1e3) if inserted_mm is None else float(inserted_mm[k])
                mjm.apply_tissue_load(sim, c.tissue, s)  # type: ignore[arg-type]
            # the rotation reference is fed unwrapped (the replay unwraps the log first)
            servo.set_reference(m, d, mjm.to_si(q_ref[k]), mjm.to_si(qd_ref[k]), sim.gains, ai, sim.act_adr)
            for j in range(int(subs[k])):
                mujoco.mj_step(m, d)
                n += 1
                q[n] = d.qpos[qa] * scale
                eff[n] = d.actuator_force[ai]
                ref[n] = q_ref[k] + qd_ref[k] * ((j + 1) * h)
            e = abs(ref[n, joint] - q[n, joint])
            if not math.isfinite(e) or e > abort_error:
                break
        t = np.arange(n + 1) * h
        return Response(kind, joint, t, ref[: n + 1], q[: n + 1], eff[: n + 1], sim.force_limit.copy())


def _check_joint(joint: int) -> int:
    if joint not in (0, 1, 2):
        raise UserError(f"joint index must be 0, 1 or 2 ({JOINT_NAMES}), got {joint!r}")
    return joint


def _check_range(joint: int, lo: float, hi: float, what: str) -> None:
    if joint < 2:
        r = JOINT_RANGE_MM[joint]
        if lo < r[0] - 1e-9 or hi > r[1] + 1e-9:
            raise UserError(f"{what} of {JOINT_NAMES[joint]} spans {lo:g}..{hi:g} mm, outside the joint range "
                            f"{r[0]:g}..{r[1]:g} mm: change --depth/--step/--ramp")


def _ticks(duration_s: float, dt: float, h: float) -> tuple[int, int]:
    n_sub = max(1, int(round(dt / h)))
    return max(1, int(math.ceil(duration_s / (n_sub * h)))), n_sub


def step_test(rig: Rig, joint: int, step: float | None = None, duration_s: float = 1.0) -> tuple[Response, StepMetrics]:
    """Position step of ``step`` [mm or rad] (default :data:`DEFAULT_STEP`) from the initial pose."""
    joint = _check_joint(joint)
    dq = DEFAULT_STEP[joint] if step is None else float(step)
    q0 = rig.conditions.q0()
    _check_range(joint, min(q0[joint], q0[joint] + dq), max(q0[joint], q0[joint] + dq), "the step")
    K, n_sub = _ticks(duration_s, rig.conditions.control_dt, rig.conditions.physics_dt)
    ref = np.tile(q0, (K, 1))
    ref[:, joint] += dq
    r = rig.run("step", joint, ref, np.zeros((K, 3)), n_sub, q0=q0, abort_error=20.0 * abs(dq))
    y = (r.q[:, joint] - q0[joint]) / dq
    if r.t.size < K * n_sub + 1:  # aborted: diverged
        y = np.concatenate([y, np.full(K * n_sub + 1 - y.size, np.nan)])
        t = np.arange(y.size) * rig.conditions.physics_dt
    else:
        t = r.t
    met = step_metrics(t, y, dq, r.effort[:, joint], float(r.limit[joint]))
    return r, met


def ramp_test(rig: Rig, joint: int, speed: float | None = None, duration_s: float = 2.0
              ) -> tuple[Response, TrackingMetrics]:
    """Ramp from rest at ``speed`` [mm/s or rad/s] (default :data:`DEFAULT_RAMP`) for ``duration_s``."""
    joint = _check_joint(joint)
    v = DEFAULT_RAMP[joint] if speed is None else float(speed)
    q0 = rig.conditions.q0()
    end = q0[joint] + v * duration_s
    _check_range(joint, min(q0[joint], end), max(q0[joint], end), "the ramp")
    K, n_sub = _ticks(duration_s, rig.conditions.control_dt, rig.conditions.physics_dt)
    tick = n_sub * rig.conditions.physics_dt
    ref = np.tile(q0, (K, 1))
    ref[:, joint] += v * tick * np.arange(K)
    qd = np.zeros((K, 3))
    qd[:, joint] = v
    scale = max(abs(v) * duration_s, 1e-3)
    r = rig.run("ramp", joint, ref, qd, n_sub, q0=q0, abort_error=50.0 * scale)
    met = tracking_metrics(r.t, r.ref[:, joint], r.q[:, joint], r.effort[:, joint], float(r.limit[joint]))
    if r.t.size < K * n_sub + 1:
        met = dataclasses.replace(met, stable=False, rms_error=math.inf, max_error=math.inf)
    return r, met


def sweep_test(rig: Rig, joint: int, amplitude: float | None = None, f_min_hz: float = 0.5,
               f_max_hz: float = 40.0, n_freq: int = 12, cycles: int = 3, min_duration_s: float = 0.5
               ) -> tuple[list[Response], SweepMetrics]:
    """Sine sweep: one run per log-spaced frequency, magnitude/phase by least squares.

    ``amplitude`` [mm or rad] defaults to half the default step.  The reference is updated
    every physics step (exact sine); the first cycle (or ``min_duration_s / 2``) is discarded
    as the transient.  Magnitude/phase are of ``q / q_ref`` (phase < 0 = lag).
    """
    joint = _check_joint(joint)
    A = 0.5 * DEFAULT_STEP[joint] if amplitude is None else float(amplitude)
    q0 = rig.conditions.q0()
    _check_range(joint, q0[joint] - A, q0[joint] + A, "the sine sweep")
    h = rig.conditions.physics_dt
    freqs = np.geomspace(f_min_hz, f_max_hz, int(n_freq))
    mags, phases, runs = [], [], []
    for f in freqs:
        w = 2.0 * math.pi * f
        T = max(cycles / f, min_duration_s)
        K = int(math.ceil(T / h))
        tk = np.arange(K) * h
        ref = np.tile(q0, (K, 1))
        ref[:, joint] += A * np.sin(w * tk)
        qd = np.zeros((K, 3))
        qd[:, joint] = A * w * np.cos(w * tk)
        r = rig.run("sine", joint, ref, qd, 1, q0=q0, abort_error=50.0 * A)
        runs.append(r)
        t_skip = max(1.0 / f, 0.5 * min_duration_s)
        n_meas_cycles = max(1, int((r.t[-1] - t_skip) * f))
        sel = r.t >= r.t[-1] - n_meas_cycles / f
        if r.t.size < K + 1 or sel.sum() < 8:
            mags.append(math.nan)
            phases.append(math.nan)
            continue
        a_out, p_out = sine_fit(r.t[sel], r.q[sel, joint] - q0[joint], f)
        mags.append(a_out / A)
        phases.append(math.degrees(p_out))
    ph = np.degrees(np.unwrap(np.radians(np.nan_to_num(phases))))
    return runs, SweepMetrics(tuple(map(float, freqs)), tuple(map(float, mags)), tuple(map(float, ph)),
                              bandwidth_3db(freqs, np.nan_to_num(np.array(mags), nan=0.0)), A)


@dataclass(frozen=True, eq=False)
class ReplayLog:
    """Joint references of a run log, resampled to control ticks.

    ``t`` (K,) [s]; ``joints_ref`` (K, 3) [mm, mm, rad] (theta unwrapped); ``joints`` (K, 3)
    measured in the original run (its ``[:, 0]`` is the inserted length used for the load).
    """

    t: np.ndarray
    joints_ref: np.ndarray
    joints: np.ndarray
    source: str

    @classmethod
    def load(cls, run_dir: str | Path, start_s: float = 0.0, window_s: float | None = None) -> ReplayLog:
        """Read ``RUN_DIR/log.npz`` (``t``, ``joints_ref``, ``joints``); keep ``[start, start+window]``."""
        from ccs_mj.core.runlog import load_log

        log, _ = load_log(Path(run_dir))
        missing = [k for k in ("t", "joints_ref", "joints") if k not in log]
        if missing:
            raise UserError(f"{run_dir}/log.npz has no {missing}: replay needs 't', 'joints_ref' and 'joints'")
        return cls.from_arrays(log["t"], log["joints_ref"], log["joints"], str(run_dir), start_s, window_s)

    @classmethod
    def from_arrays(cls, t: np.ndarray, joints_ref: np.ndarray, joints: np.ndarray, source: str = "<arrays>",
                    start_s: float = 0.0, window_s: float | None = None) -> ReplayLog:
        t = np.asarray(t, dtype=float).reshape(-1)
        ref = np.asarray(joints_ref, dtype=float).reshape(-1, 3)
        meas = np.asarray(joints, dtype=float).reshape(-1, 3)
        ok = np.isfinite(t) & np.all(np.isfinite(ref), axis=1) & np.all(np.isfinite(meas), axis=1)
        t, ref, meas = t[ok], ref[ok], meas[ok]
        end = math.inf if window_s is None else start_s + window_s
        sel = (t >= start_s - 1e-12) & (t <= end + 1e-12)
        if sel.sum() < 3 or np.any(np.diff(t[sel]) <= 0):
            raise UserError(f"replay {source}: need >= 3 samples with increasing 't' in "
                            f"[{start_s:g}, {end:g}] s, got {int(sel.sum())}")
        ref = ref[sel].copy()
        ref[:, 2] = np.unwrap(ref[:, 2])
        return cls(t[sel] - t[sel][0], ref, meas[sel], source)


def replay_test(rig: Rig, joint: int, log: ReplayLog) -> tuple[Response, TrackingMetrics]:
    """Replay all three recorded references at the log's rate (forward-difference rate as
    velocity reference, tissue load from the log's inserted length); metrics of ``joint``."""
    joint = _check_joint(joint)
    h = rig.conditions.physics_dt
    dts = np.diff(log.t)
    n_sub = np.maximum(1, np.round(dts / h).astype(int))
    ref = log.joints_ref[:-1]
    qd = np.diff(log.joints_ref, axis=0) / dts[:, None]
    q0 = log.joints[0].copy()
    q0[2] = pd.unwrap_near(float(q0[2]), float(log.joints_ref[0, 2]))
    r = rig.run("replay", joint, ref, qd, n_sub, q0=q0,
                inserted_mm=log.joints[:-1, 0] if rig.conditions.loaded else None, abort_error=50.0)
    met = tracking_metrics(r.t, r.ref[:, joint], r.q[:, joint], r.effort[:, joint], float(r.limit[joint]))
    if r.t.size < int(n_sub.sum()) + 1:
        met = dataclasses.replace(met, stable=False, rms_error=math.inf, max_error=math.inf)
    return r, met
