"""The rest of ccs-mj as the sweep package sees it: every import of another ccs_mj module is here.

The sweep package uses only a small, stable part of the project (scenarios, the runner, the
static planner, atomic writes, the version). Imports are lazy (inside functions) so that a
module moved by a refactor is a one-line fix in this file, and so that importing
:mod:`ccs_mj.experiments.sweep` stays cheap (no MuJoCo until a job runs).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ccs_mj.core.errors import UserError, exception_line
from ccs_mj.core.provenance import CODE_VERSION_ENV, code_version, git_revision, package_version
from ccs_mj.core.units import unit_of
from ccs_mj.scenario import overrides as scenario_keys  # the dotted-key grammar and checks, shared with --set
from ccs_mj.scenario.schema import ScenarioError

__all__ = ["UserError", "ScenarioError", "scenario_keys", "exception_line", "scenario_from_dict", "load_scenario_file",
           "resolve_scenario", "builtin_scenarios", "run_case", "plan_case", "check_plugins", "require_plugin_consent",
           "plugins_allowed", "current_consent", "atomic_write_bytes",
           "atomic_write_json", "package_version", "git_revision", "code_version", "CODE_VERSION_ENV",
           "package_data_dir", "unit_of"]


# --- scenarios ------------------------------------------------------------------------------------


def scenario_from_dict(raw: dict, source: str, name: str) -> Any:
    """Validate a parsed scenario document (:func:`ccs_mj.scenario.schema.from_dict`); raises ScenarioError."""
    from ccs_mj.scenario.schema import from_dict

    return from_dict(raw, source=source, name=name)


def load_scenario_file(name_or_path: str | Path) -> Any:
    """A built-in scenario name or a path → a validated Scenario (with ``.raw``)."""
    from ccs_mj.scenario.schema import load

    return load(name_or_path)


def resolve_scenario(name_or_path: str | Path) -> Path:
    """A built-in scenario name or a path → the TOML file's path; raises ScenarioError."""
    from ccs_mj.scenario.schema import resolve

    return resolve(name_or_path)


def builtin_scenarios() -> list[str]:
    from ccs_mj.scenario.schema import builtin_scenarios as names

    return names()


def scenario_type() -> type:
    from ccs_mj.scenario.schema import Scenario

    return Scenario


# --- jobs -------------------------------------------------------------------------------------------


def run_case(sc: Any, target: int, seed: int, case: str, *, open_loop: str | None, length: float | None,
             static: bool, disturbances: bool, out_dir: Path | None) -> dict[str, Any]:
    """One co-simulation (:func:`ccs_mj.app.runner.run`); returns its ``summary.json`` content."""
    from ccs_mj.app.runner import run

    res = run(sc, target, seed, case, open_loop=open_loop, length=length, static=static,
              disturbances=disturbances, out_dir=out_dir)
    return dict(res.summary)


def check_plugins(sc: Any) -> None:
    """Import and check the scenario's ``[planner] class`` / ``[controller] class`` (ScenarioError if wrong,
    or if the user has not consented to the code they name)."""
    from ccs_mj.app.plugins import check_plugins as check

    check(sc)


def require_plugin_consent(sc: Any) -> None:
    """Refuse the scenario's plugin classes the user has not consented to, importing nothing (ScenarioError)."""
    from ccs_mj.app.plugins import require_consent

    require_consent(sc)


def plugins_allowed(allow: Any) -> Any:
    """A context in which the code scenario files name may run as ``allow`` says (:mod:`ccs_mj.app.plugins`)."""
    from ccs_mj.app.plugins import plugins_allowed as allowed

    return allowed(allow)


def current_consent(allow: Any = False) -> bool | tuple[str, ...]:
    """The consent in force plus ``allow``, as plain data a job carries to its worker."""
    from ccs_mj.app.plugins import current_consent as current
    from ccs_mj.app.plugins import plugins_allowed as allowed

    with allowed(allow):
        return current()


def _problem_from_scenario() -> Any:
    try:
        from ccs_mj.app.runner import problem_from_scenario
    except ImportError:  # the refactor moves it; the function is the same
        try:
            from ccs_mj.app.assembly import problem_from_scenario
        except ImportError:
            from ccs_mj.planning.problem import problem_from_scenario
    return problem_from_scenario


def plan_case(sc: Any, target: int, rng: Any, *, variant: str, trees: int) -> tuple[Any, float]:
    """One static plan (:func:`ccs_mj.planning.rrtstar.plan_static`) of ``trees`` trees.

    Uses the scenario's ``[planner]`` parameters (defaults when absent). Returns the
    PlanResult and the wall time of the call [s].
    """
    import time

    from ccs_mj.planning.params import PlannerParams
    from ccs_mj.planning.rrtstar import plan_static

    params = sc.planner if isinstance(sc.planner, PlannerParams) else PlannerParams()
    prob = _problem_from_scenario()(sc, target)
    plugin = getattr(getattr(sc, "plugins", None), "planner", None)
    t0 = time.perf_counter()
    if plugin is not None:  # [planner] class: its plan() (variant and trees are the built-in's)
        from ccs_mj.app.plugins import planner_from_scenario

        planner = planner_from_scenario(sc)
        t0 = time.perf_counter()
        res = planner.plan(prob, rng)
    else:
        res = plan_static(prob, params, rng, variant=variant, trees=trees)
    return res, time.perf_counter() - t0


def planner_param_names() -> list[str]:
    """The keys of a scenario's ``[planner]`` section (for "did you mean" suggestions)."""
    from dataclasses import fields

    from ccs_mj.planning.params import PlannerParams

    return [f.name for f in fields(PlannerParams)]


# --- outputs and versions -----------------------------------------------------------------------------


def atomic_write_bytes(path: Path, data: bytes) -> None:
    from ccs_mj.core.runlog import atomic_write_bytes as write

    write(path, data)


def atomic_write_json(path: Path, obj: Any) -> None:
    """Indented JSON, written atomically; NaN/inf become null."""
    from ccs_mj.core.runlog import atomic_write_json as write

    write(path, obj)


def package_data_dir(name: str) -> Path:
    """A data folder shipped inside the ``ccs_mj.experiments`` package (e.g. ``sweeps``)."""
    import importlib.resources

    return Path(str(importlib.resources.files("ccs_mj.experiments").joinpath(name)))


# package_version, git_revision, code_version, CODE_VERSION_ENV live in the base layer
# (ccs_mj.core.provenance, shared with every summary.json) and are re-exported here for the sweep's modules
