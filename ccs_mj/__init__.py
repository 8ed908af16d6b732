"""ccs-mj: co-simulation of a CCS steerable bevel-tip needle robot in MuJoCo.

The main entry points are exported lazily (PEP 562 module ``__getattr__``), so that ``import ccs_mj``
stays light and does not import mujoco: the CLI checks the GL backend (``MUJOCO_GL``) before mujoco's
first import. ``ccs_mj.run``, ``ccs_mj.load_scenario`` … are imported on first access.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

# name → (module, attribute) of the lazily exported entry points
_EXPORTS: dict[str, tuple[str, str]] = {
    "run": ("ccs_mj.runner", "run"),
    "load_scenario": ("ccs_mj.scenario", "load"),
    "Scenario": ("ccs_mj.scenario", "Scenario"),
    "ScenarioError": ("ccs_mj.errors", "ScenarioError"),
    "UserError": ("ccs_mj.errors", "UserError"),
    "log_frame": ("ccs_mj.runlog", "log_frame"),
    "main": ("ccs_mj.cli", "main"),
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    # Explicit imports (no importlib string imports outside the CLI: tests/test_layers.py).
    if name == "run":
        from ccs_mj.runner import run

        return run
    if name in ("load_scenario", "Scenario"):
        from ccs_mj import scenario

        return scenario.load if name == "load_scenario" else scenario.Scenario
    if name in ("ScenarioError", "UserError"):
        from ccs_mj import errors

        return getattr(errors, name)
    if name == "log_frame":
        from ccs_mj.runlog import log_frame

        return log_frame
    if name == "main":
        from ccs_mj.cli import main

        return main
    raise AttributeError(f"module 'ccs_mj' has no attribute {name!r}")


def __dir__() -> list[str]:
    # the public API only: not the imported helpers (Any, annotations) nor submodules imported so far
    return sorted(__all__)
