"""Scenarios: TOML files describing the needle, the tissue scene and the run.

A scenario is loaded by name (``paper`` → ``ccs_mj/scenarios/paper.toml``) or by path.
Every value is validated on load; a bad file raises :class:`ScenarioError` whose message
names the file, the key and the fix. Units: mm, s, degrees where the key says ``_deg``.

Sections (all optional; omitted ones take the defaults of ``paper.toml``'s dataclasses):
``[needle] [entry] [workspace] [[targets]] [[obstacles]] [disturbance] [planner]
[controller] [joints] [tissue] [sim] [sensing] [procedure]`` (``[procedure]``: dwell at the target and
retraction, :mod:`ccs_mj.procedure`). ``[planner] class`` and ``[controller] class`` (with their
``options``) name a user's planner or controller by import path (``docs/plugins.md``).
"""

from __future__ import annotations

import copy
import importlib.resources
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from dataclasses import replace as _dc_replace
from pathlib import Path
from typing import Any

import numpy as np

from ccs_mj.controllers.pd import JOINT_NAMES, PDGains
from ccs_mj.environment import Disturbance, Motion
from ccs_mj.errors import ScenarioError
from ccs_mj.open_loop import ProgramStep
from ccs_mj.planning.params import PlannerParams
from ccs_mj.procedure import ProcedureParams
from ccs_mj.sensing import SensingParams
from ccs_mj.tissue import TissueParams
from ccs_mj.tracker import TrackerParams

__all__ = ["Disturbance", "Entry", "Motion", "Needle", "Obstacle", "PluginSpec", "Plugins", "ProgramStep", "Scenario",
           "ScenarioError", "Sim", "Target", "Workspace", "builtin_scenarios", "from_dict", "load", "replace",
           "resolve"]


# --- value objects ----------------------------------------------------------------------


@dataclass(frozen=True)
class Needle:
    k: float = 3.0e-3  # steering coefficient [mm^-2], Table 1
    delta_min: float = 0.5  # minimal stylet offset used by the planner [mm] (rho_min = k*delta_min)
    delta_max: float = 6.67  # maximal stylet offset used by the planner [mm] (rho_max = k*delta_max)
    diameter: float = 0.432  # needle diameter [mm] (paper §5.3)
    speed: float = 1.0  # desired insertion velocity v_d [mm/s], Table 1

    @property
    def rho_min(self) -> float:
        return self.k * self.delta_min

    @property
    def rho_max(self) -> float:
        return self.k * self.delta_max


@dataclass(frozen=True)
class Entry:
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [mm]
    angles_deg: tuple[float, float] = (0.0, 0.0)  # (beta0, gamma0) [deg]

    @property
    def beta(self) -> float:
        return math.radians(self.angles_deg[0])

    @property
    def gamma(self) -> float:
        return math.radians(self.angles_deg[1])


@dataclass(frozen=True)
class Workspace:
    min: tuple[float, float, float] = (0.0, -100.0, -100.0)  # [mm]
    max: tuple[float, float, float] = (200.0, 100.0, 100.0)  # [mm]

    def contains(self, p: np.ndarray, margin: float = 0.0) -> bool:
        p = np.asarray(p, float)
        return bool(np.all(p >= np.add(self.min, margin)) and np.all(p <= np.subtract(self.max, margin)))


@dataclass(frozen=True)
class Target:
    position: tuple[float, float, float]  # initial position [mm]
    tolerance: float = 1.0  # goal tolerance [mm]
    motion: Motion = Motion()


@dataclass(frozen=True)
class Obstacle:
    center: tuple[float, float, float]  # initial centre [mm]
    radius: float  # [mm]
    motion: Motion = Motion()


@dataclass(frozen=True)
class Sim:
    physics_dt: float = 0.001  # [s]
    control_dt: float = 0.01  # [s], a whole number of physics steps
    max_time: float = 400.0  # [s], hard stop
    program: tuple[ProgramStep, ...] = ()  # optional piecewise-constant open-loop program

    @property
    def steps_per_tick(self) -> int:
        return int(round(self.control_dt / self.physics_dt))


@dataclass(frozen=True)
class PluginSpec:
    """A user's planner or controller named by import path: ``[planner] class = "mypkg.mod:MyPlanner"``.

    ``path`` is ``"module.path:Attr"`` (importable on ``sys.path``) or ``"file.py:Attr"`` (a file,
    relative to ``base_dir``, the scenario file's folder, then to the working directory); ``key`` is
    the scenario key that named it (``planner.class``); ``options`` are keyword arguments of the
    constructor (``[planner.options]``). Resolved and checked by :mod:`ccs_mj.plugins`.
    """

    key: str
    path: str
    options: dict = field(default_factory=dict)
    base_dir: str | None = None


@dataclass(frozen=True)
class Plugins:
    """The scenario's ``[planner] class`` and ``[controller] class`` (None: the built-ins)."""

    planner: PluginSpec | None = None
    controller: PluginSpec | None = None


@dataclass(frozen=True)
class Scenario:
    name: str
    source: str  # file the scenario came from
    needle: Needle = Needle()
    entry: Entry = Entry()
    workspace: Workspace = Workspace()
    targets: tuple[Target, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()
    disturbance: Disturbance = Disturbance()
    sim: Sim = Sim()
    planner: PlannerParams = field(default_factory=PlannerParams)
    controller: TrackerParams = field(default_factory=TrackerParams)
    joints: PDGains = field(default_factory=PDGains)
    tissue: TissueParams = field(default_factory=TissueParams)
    sensing: SensingParams = field(default_factory=SensingParams)
    plugins: Plugins = Plugins()
    procedure: ProcedureParams = field(default_factory=ProcedureParams)
    raw: dict = field(default_factory=dict, compare=False, repr=False)
    base_dir: str | None = field(default=None, compare=False, repr=False)  # where plugin files are looked up

    def target(self, index: int) -> Target:
        """Target by 1-based index (the CLI's ``--target I``)."""
        if not 1 <= index <= len(self.targets):
            raise ScenarioError(
                f"{self.source}: --target {index} does not exist; this scenario has "
                f"{len(self.targets)} target(s): use 1..{len(self.targets)}"
            )
        return self.targets[index - 1]

    def with_sim(self, **kw: Any) -> Scenario:
        return _dc_replace(self, sim=_dc_replace(self.sim, **kw))

    def with_overrides(self, overrides: dict[str, Any]) -> Scenario:
        """A copy with dotted keys of the TOML document set (``{"needle.k": 2e-3, "sim.max_time": 60}``),
        validated exactly as a file would be (:func:`from_dict` on the edited raw document): the way to
        edit a scenario in code. ``dataclasses.replace`` on the value objects is not validated."""
        raw = copy.deepcopy(self.raw)
        for dotted, value in overrides.items():
            *path, last = str(dotted).split(".")
            node = raw
            for part in path:
                if "[" in part and part.endswith("]"):
                    arr, idx = part[:-1].split("[")
                    seq = node.get(arr)
                    if not isinstance(seq, list) or not idx.isdigit() or int(idx) >= len(seq):
                        raise ScenarioError(f"{self.source}: override '{dotted}': no element {part} to set")
                    node = seq[int(idx)]
                else:
                    node = node.setdefault(part, {})
                if not isinstance(node, dict):
                    raise ScenarioError(f"{self.source}: override '{dotted}': '{part}' is not a table")
            node[last] = value
        return from_dict(raw, source=f"{self.source} (edited in code)", name=self.name, base_dir=self.base_dir)


def replace(sc: Scenario, **overrides: Any) -> Scenario:
    """``replace(sc, **{"needle.k": 2e-3})``: :meth:`Scenario.with_overrides` as a function (validated,
    unlike :func:`dataclasses.replace`)."""
    return sc.with_overrides(overrides)


# --- parsing helpers ----------------------------------------------------------------


class _Ctx:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, msg: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: [{key}] {msg}")


# Sane ranges of the scenario's own keys (README "Scenario keys"); values outside are typos or unit
# mistakes that would overflow later (a tick count from max_time = 1e308, a sample count, ...).
COORD_MAX = 1e5  # |any coordinate| [mm]
RANGES: dict[str, tuple[float, float]] = {
    "needle.k": (0.0, 1.0), "needle.delta_min": (0.0, 100.0), "needle.delta_max": (0.0, 100.0),
    "needle.diameter": (0.0, 20.0), "needle.speed": (0.0, 100.0),
    "target.tolerance": (0.0, 100.0), "motion.amplitude": (0.0, 1e3), "motion.period": (0.0, 1e6),
    "obstacle.radius": (0.0, 1e4), "disturbance.depths": (0.0, COORD_MAX), "disturbance.magnitude": (0.0, 1e3),
    "sim.physics_dt": (1e-6, 0.1), "sim.control_dt": (1e-6, 10.0), "sim.max_time": (0.0, 1e6),
    "program.until_mm": (0.0, COORD_MAX), "program.delta": (0.0, 100.0), "program.theta_deg": (-1e5, 1e5),
}


def _num(ctx: _Ctx, key: str, v: Any, *, lo: float | None = None, lo_open: bool = False,
         hi: float | None = COORD_MAX) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ctx.fail(key, f"must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ctx.fail(key, f"must be finite, got {v!r}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ctx.fail(key, f"must be {'>' if lo_open else '>='} {lo}, got {v!r}")
    if hi is not None and abs(v) > hi:
        raise ctx.fail(key, f"must be <= {hi:g} in magnitude (its sane range), got {v!r}")
    return v


def _rng(ctx: _Ctx, key: str, v: Any, range_key: str, *, lo_open: bool = False) -> float:
    lo, hi = RANGES[range_key]
    return _num(ctx, key, v, lo=lo, lo_open=lo_open, hi=hi)


def _vec(ctx: _Ctx, key: str, v: Any, n: int) -> tuple[float, ...]:
    if not isinstance(v, list | tuple) or len(v) != n:
        raise ctx.fail(key, f"must be a list of {n} numbers, got {v!r}")
    return tuple(_num(ctx, key, x) for x in v)


def _table(ctx: _Ctx, key: str, d: Any, allowed: set[str]) -> dict:
    if not isinstance(d, dict):
        raise ctx.fail(key, f"must be a table, got {type(d).__name__}")
    unknown = set(d) - allowed
    if unknown:
        bad = sorted(unknown)[0]
        hint = _closest(bad, allowed)
        raise ctx.fail(f"{key}.{bad}", "unknown key" + (f"; did you mean '{hint}'?" if hint else "")
                       + f" (allowed: {', '.join(sorted(allowed))})")
    return d


def _closest(word: str, options: set[str]) -> str | None:
    import difflib

    m = difflib.get_close_matches(word, sorted(options), n=1, cutoff=0.6)
    return m[0] if m else None


def _motion(ctx: _Ctx, key: str, d: Any) -> Motion:
    d = _table(ctx, key, d, {"amplitude", "period"})
    amp = _rng(ctx, f"{key}.amplitude", d.get("amplitude", 0.0), "motion.amplitude")
    per = _rng(ctx, f"{key}.period", d.get("period", 1.0), "motion.period", lo_open=True)
    return Motion(amp, per)


def _delegated(ctx: _Ctx, key: str, d: Any, builder: Callable[[dict], Any],
               keys: set[str] | None = None) -> Any:
    if not isinstance(d, dict):
        raise ctx.fail(key, f"must be a table, got {type(d).__name__}")
    if keys is not None:
        _table(ctx, key, d, keys)
    try:
        return builder(d)
    except (ValueError, TypeError) as exc:
        raise ctx.fail(key, str(exc)) from None


# --- the loader ---------------------------------------------------------------------

_SECTIONS = {"name", "description", "needle", "entry", "workspace", "targets", "obstacles", "disturbance",
             "planner", "controller", "joints", "tissue", "sim", "sensing", "procedure"}


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package."""
    root = importlib.resources.files("ccs_mj.scenarios")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def resolve(name_or_path: str | Path) -> Path:
    """A built-in scenario name or a path to a TOML file → the file's path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ScenarioError(f"scenario file '{p}' does not exist")
        return p
    root = importlib.resources.files("ccs_mj.scenarios")
    cand = root / f"{name_or_path}.toml"
    if not cand.is_file():
        raise ScenarioError(
            f"unknown scenario '{name_or_path}': give a path to a .toml file or one of "
            f"{', '.join(builtin_scenarios())}"
        )
    return Path(str(cand))


def load(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario (built-in name or path)."""
    path = resolve(name_or_path)
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not a UTF-8 text file (byte {exc.start}: {exc.reason}); a scenario is a "
                            "TOML file: save it as UTF-8") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot be read ({exc.strerror}): check the path and its permissions") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return from_dict(raw, source=str(path), name=path.stem)


def _base_dir(source: str) -> str | None:
    p = Path(source)
    return str(p.resolve().parent) if p.is_file() else None


PLUGIN_KEYS = {"class", "options"}


def _plugin(ctx: _Ctx, section: str, d: dict, base_dir: str | None) -> PluginSpec | None:
    """``[section] class`` / ``options`` (syntax only: :mod:`ccs_mj.plugins` imports and checks it)."""
    if "class" not in d:
        if "options" in d:
            raise ctx.fail(f"{section}.options", f"is given without {section}.class: name the class they are for "
                           f"(class = \"mypkg.mod:MyClass\") or remove them")
        return None
    path = d["class"]
    if not isinstance(path, str) or path.count(":") != 1 or not all(path.split(":")):
        raise ctx.fail(f"{section}.class", f"must be \"module.path:Attribute\" or \"file.py:Attribute\" "
                       f"(e.g. \"mypkg.planners:MyPlanner\"), got {path!r}")
    opts = d.get("options", {})
    if not isinstance(opts, dict):
        raise ctx.fail(f"{section}.options", f"must be a table of keyword arguments for {path}, got {opts!r}")
    return PluginSpec(f"{section}.class", path, copy.deepcopy(opts), base_dir)


def from_dict(raw: dict, source: str = "<dict>", name: str = "scenario",
              base_dir: str | Path | None = None) -> Scenario:
    """Validate a parsed TOML document into a :class:`Scenario`.

    ``base_dir``: where a plugin's ``"file.py:Attr"`` path is looked up first (default: the folder of
    ``source`` when it is a file)."""
    ctx = _Ctx(source)
    base = _base_dir(source) if base_dir is None else str(base_dir)
    _table(ctx, "top level", raw, _SECTIONS)
    name = raw.get("name", name)
    if not isinstance(name, str) or not name:
        raise ctx.fail("name", f"must be a non-empty string, got {name!r}: write name = \"...\"")
    desc = raw.get("description", "")
    if not isinstance(desc, str):
        raise ctx.fail("description", f"must be a string, got {desc!r}")

    needle = _parse_needle(ctx, raw)
    entry = _parse_entry(ctx, raw)
    ws = _parse_workspace(ctx, raw, entry)
    targets = _parse_targets(ctx, raw, entry, ws)
    obstacles = _parse_obstacles(ctx, raw, needle, entry, targets)
    dist = _parse_disturbance(ctx, raw)
    sim = _parse_sim(ctx, raw)
    pl = _table(ctx, "planner", raw.get("planner", {}), {f.name for f in fields(PlannerParams)} | PLUGIN_KEYS)
    ct = _table(ctx, "controller", raw.get("controller", {}), TrackerParams.keys() | PLUGIN_KEYS)
    plugins = Plugins(_plugin(ctx, "planner", pl, base), _plugin(ctx, "controller", ct, base))
    planner = _delegated(ctx, "planner", {k: v for k, v in pl.items() if k not in PLUGIN_KEYS},
                         PlannerParams.from_dict)
    controller = _delegated(ctx, "controller", {k: v for k, v in ct.items() if k not in PLUGIN_KEYS},
                            TrackerParams.from_dict)
    jt = raw.get("joints", {})
    if isinstance(jt, dict):
        _table(ctx, "joints", jt, set(JOINT_NAMES))
        for jn, jd in jt.items():
            if isinstance(jd, dict):
                _table(ctx, f"joints.{jn}", jd, {"kp", "kd"})
    joints = _delegated(ctx, "joints", jt, PDGains.from_dict)
    tissue = _delegated(ctx, "tissue", raw.get("tissue", {}), TissueParams.from_dict,
                        {f.name for f in fields(TissueParams)})
    sensing = _delegated(ctx, "sensing", raw.get("sensing", {}), SensingParams.from_dict)
    procedure = _delegated(ctx, "procedure", raw.get("procedure", {}), ProcedureParams.from_dict)

    return Scenario(name=name, source=source, needle=needle, entry=entry, workspace=ws,
                    targets=targets, obstacles=obstacles, disturbance=dist, sim=sim,
                    planner=planner, controller=controller, joints=joints, tissue=tissue, sensing=sensing,
                    plugins=plugins, procedure=procedure, raw=raw, base_dir=base)


def _parse_needle(ctx: _Ctx, raw: dict) -> Needle:
    d = _table(ctx, "needle", raw.get("needle", {}), {"k", "delta_min", "delta_max", "diameter", "speed"})
    base = Needle()
    needle = Needle(
        k=_rng(ctx, "needle.k", d.get("k", base.k), "needle.k", lo_open=True),
        delta_min=_rng(ctx, "needle.delta_min", d.get("delta_min", base.delta_min), "needle.delta_min", lo_open=True),
        delta_max=_rng(ctx, "needle.delta_max", d.get("delta_max", base.delta_max), "needle.delta_max", lo_open=True),
        diameter=_rng(ctx, "needle.diameter", d.get("diameter", base.diameter), "needle.diameter", lo_open=True),
        speed=_rng(ctx, "needle.speed", d.get("speed", base.speed), "needle.speed", lo_open=True),
    )
    if needle.delta_min >= needle.delta_max:
        raise ctx.fail("needle.delta_min", f"must be < delta_max ({needle.delta_max}), got {needle.delta_min}")
    return needle


def _parse_entry(ctx: _Ctx, raw: dict) -> Entry:
    d = _table(ctx, "entry", raw.get("entry", {}), {"position", "angles_deg"})
    entry = Entry(
        position=_vec(ctx, "entry.position", d.get("position", [0, 0, 0]), 3),
        angles_deg=_vec(ctx, "entry.angles_deg", d.get("angles_deg", [0, 0]), 2),
    )
    if any(abs(a) >= 90 for a in entry.angles_deg):
        raise ctx.fail("entry.angles_deg", f"|beta|, |gamma| must be < 90 deg, got {list(entry.angles_deg)}")
    return entry


def _parse_workspace(ctx: _Ctx, raw: dict, entry: Entry) -> Workspace:
    d = _table(ctx, "workspace", raw.get("workspace", {}), {"min", "max"})
    ws = Workspace(_vec(ctx, "workspace.min", d.get("min", list(Workspace.min)), 3),
                   _vec(ctx, "workspace.max", d.get("max", list(Workspace.max)), 3))
    if any(a >= b for a, b in zip(ws.min, ws.max, strict=True)):
        raise ctx.fail("workspace", f"min {list(ws.min)} must be below max {list(ws.max)} on every axis")
    if not ws.contains(np.array(entry.position)):
        raise ctx.fail("entry.position", f"{list(entry.position)} is outside the workspace "
                       f"{list(ws.min)}..{list(ws.max)}")
    return ws


def _parse_targets(ctx: _Ctx, raw: dict, entry: Entry, ws: Workspace) -> tuple[Target, ...]:
    tl = raw.get("targets", [])
    if not isinstance(tl, list) or not tl:
        raise ctx.fail("targets", "needs at least one [[targets]] entry with a position")
    targets = []
    for i, t in enumerate(tl):
        key = f"targets[{i}]"
        t = _table(ctx, key, t, {"position", "tolerance", "motion"})
        if "position" not in t:
            raise ctx.fail(key, "missing 'position' = [x, y, z] in mm")
        tgt = Target(
            position=_vec(ctx, f"{key}.position", t["position"], 3),
            tolerance=_rng(ctx, f"{key}.tolerance", t.get("tolerance", 1.0), "target.tolerance", lo_open=True),
            motion=_motion(ctx, f"{key}.motion", t.get("motion", {})),
        )
        if not ws.contains(np.array(tgt.position), margin=tgt.motion.amplitude_mm):
            raise ctx.fail(f"{key}.position", f"{list(tgt.position)} (± motion {tgt.motion.amplitude_mm} mm) "
                           f"is outside the workspace {list(ws.min)}..{list(ws.max)}: move it inside")
        if tgt.position[0] <= entry.position[0]:
            raise ctx.fail(f"{key}.position", f"must lie deeper (larger x) than the entry point "
                           f"{list(entry.position)}: the needle only moves forward")
        targets.append(tgt)
    return tuple(targets)


def _parse_obstacles(ctx: _Ctx, raw: dict, needle: Needle, entry: Entry,
                     targets: tuple[Target, ...]) -> tuple[Obstacle, ...]:
    ol = raw.get("obstacles", [])
    if not isinstance(ol, list):
        raise ctx.fail("obstacles", "must be an array of tables [[obstacles]]")
    obstacles = []
    for i, o in enumerate(ol):
        key = f"obstacles[{i}]"
        o = _table(ctx, key, o, {"center", "radius", "motion"})
        for req in ("center", "radius"):
            if req not in o:
                raise ctx.fail(key, f"missing '{req}'")
        ob = Obstacle(
            center=_vec(ctx, f"{key}.center", o["center"], 3),
            radius=_rng(ctx, f"{key}.radius", o["radius"], "obstacle.radius", lo_open=True),
            motion=_motion(ctx, f"{key}.motion", o.get("motion", {})),
        )
        reach = ob.radius + ob.motion.amplitude_mm + needle.diameter / 2
        if np.linalg.norm(np.subtract(ob.center, entry.position)) <= reach:
            raise ctx.fail(f"{key}.center", f"obstacle (radius {ob.radius} mm, motion ± "
                           f"{ob.motion.amplitude_mm} mm) covers the entry point {list(entry.position)}: "
                           "move it away or shrink it")
        for j, tgt in enumerate(targets):
            # checked like the entry: the obstacle's and the target's motions can bring them together
            dist = np.linalg.norm(np.subtract(ob.center, tgt.position))
            if dist <= ob.radius + ob.motion.amplitude_mm + tgt.motion.amplitude_mm + tgt.tolerance:
                raise ctx.fail(f"{key}.center", f"target {j + 1} at {list(tgt.position)} lies inside this "
                               f"obstacle or its motion (distance {dist:.2f} mm <= radius {ob.radius} mm + motion ± "
                               f"{ob.motion.amplitude_mm} mm + target motion ± {tgt.motion.amplitude_mm} mm + "
                               f"tolerance {tgt.tolerance} mm): move it away or shrink it")
        obstacles.append(ob)
    return tuple(obstacles)


def _parse_disturbance(ctx: _Ctx, raw: dict) -> Disturbance:
    d = _table(ctx, "disturbance", raw.get("disturbance", {}), {"depths", "magnitude"})
    depths = d.get("depths", [])
    if not isinstance(depths, list):
        raise ctx.fail("disturbance.depths", f"must be a list of depths in mm, got {depths!r}")
    dist = Disturbance(tuple(_rng(ctx, "disturbance.depths", x, "disturbance.depths") for x in depths),
                       _rng(ctx, "disturbance.magnitude", d.get("magnitude", 0.0), "disturbance.magnitude"))
    return dist


def _parse_sim(ctx: _Ctx, raw: dict) -> Sim:
    d = _table(ctx, "sim", raw.get("sim", {}), {"physics_dt", "control_dt", "max_time", "program"})
    program = []
    prog = d.get("program", [])
    if not isinstance(prog, list) or not all(isinstance(st, dict) for st in prog):
        raise ctx.fail("sim.program", f"must be an array of tables [[sim.program]] with until_mm, delta and "
                       f"theta_deg, got {prog!r}")
    for i, st in enumerate(prog):
        key = f"sim.program[{i}]"
        st = _table(ctx, key, st, {"until_mm", "delta", "theta_deg"})
        for req in ("until_mm", "delta", "theta_deg"):
            if req not in st:
                raise ctx.fail(key, f"missing '{req}'")
        program.append(ProgramStep(_rng(ctx, f"{key}.until_mm", st["until_mm"], "program.until_mm"),
                                   _rng(ctx, f"{key}.delta", st["delta"], "program.delta"),
                                   _rng(ctx, f"{key}.theta_deg", st["theta_deg"], "program.theta_deg")))
    sim = Sim(
        physics_dt=_rng(ctx, "sim.physics_dt", d.get("physics_dt", Sim.physics_dt), "sim.physics_dt"),
        control_dt=_rng(ctx, "sim.control_dt", d.get("control_dt", Sim.control_dt), "sim.control_dt"),
        max_time=_rng(ctx, "sim.max_time", d.get("max_time", Sim.max_time), "sim.max_time", lo_open=True),
        program=tuple(program),
    )
    ratio = sim.control_dt / sim.physics_dt
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        raise ctx.fail("sim.control_dt", f"{sim.control_dt} s must be a whole number of physics steps "
                       f"({sim.physics_dt} s); e.g. control_dt = {max(1, round(ratio)) * sim.physics_dt:g}")
    return sim
