"""Overrides of scenario keys by dotted name in sweep files, and their combination into parameter sets.

The grammar of a dotted name (``needle.k``, ``obstacles[0].radius``, ``targets[1].motion.amplitude``)
and its check with "did you mean" suggestions are the scenario layer's (:mod:`ccs_mj.scenario.overrides`,
shared with ``ccs-mj run --set`` and ``Scenario.with_overrides``); this module adds the sweep's side:
the swept values and their combination.

Combination: ``grid`` is the cartesian product of the value lists in file order (the last
name varies fastest); ``zip`` takes the i-th value of every list (all lists the same length).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

from ccs_mj.experiments.sweep.project import UserError, scenario_from_dict, scenario_keys

MODES = ("grid", "zip")

Step = scenario_keys.Step
parse_path = scenario_keys.parse_path
format_path = scenario_keys.format_path
apply = scenario_keys.apply
set_in_place = scenario_keys.set_in_place


@dataclass(frozen=True)
class Override:
    """One swept scenario key: its dotted ``name`` and the ``values`` it takes (TOML values)."""

    name: str
    values: tuple[Any, ...]


def combine(overrides: tuple[Override, ...], mode: str) -> list[dict[str, Any]]:
    """Parameter sets ``{name: value}`` of ``overrides`` combined by ``mode`` (``grid``/``zip``).

    No overrides give one empty set. ``zip`` needs equally long value lists (checked by the loader).
    """
    if not overrides:
        return [{}]
    names = [o.name for o in overrides]
    if mode == "zip":
        rows = zip(*(o.values for o in overrides), strict=True)
    else:
        rows = itertools.product(*(o.values for o in overrides))
    return [dict(zip(names, r, strict=True)) for r in rows]


# --- validation with suggestions ------------------------------------------------------------------


def check_scenario(raw: dict, source: str, name: str) -> Any:
    """``from_dict`` with its ScenarioError passed through (the caller words the sweep error)."""
    return scenario_from_dict(raw, source, name)


def _builder(source: str, name: str) -> scenario_keys.Build:
    return lambda raw: check_scenario(raw, source, name)


def known_keys(raw: dict, parent: tuple[Step, ...]) -> set[str]:
    """Keys the scenario loader accepts in table ``parent`` of document ``raw``."""
    return scenario_keys.known_keys(raw, parent, _builder("<probe>", "probe"))


def first_unknown(name: str, raw: dict) -> tuple[str | None, set[str]] | None:
    """For the first part of ``name`` the scenario does not know: (suggested dotted name, valid keys there)."""
    return scenario_keys.first_unknown(name, raw, _builder("<probe>", "probe"))


_FIX = {"value": ". Fix the value in the sweep file.", "path": ". Fix the key."}


def validate_override(sweep_source: str, table: str, base_raw: dict, base_source: str, base_name: str,
                      name: str, values: tuple[Any, ...]) -> None:
    """Raise a UserError naming the sweep file, ``[table]``, ``name`` and the fix, before any run.

    Each value is applied alone to the base scenario and validated by the scenario loader;
    an unknown key gets a "did you mean" from the keys valid for its section.
    """
    where = f"{sweep_source}: [{table}]"
    for value in values:
        bad = scenario_keys.problem(base_raw, name, value, _builder(base_source, base_name), base_name)
        if bad is not None:
            raise UserError(f"{where} {bad[1]}{_FIX.get(bad[0], '')}")
