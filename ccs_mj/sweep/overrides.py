"""Overrides of scenario keys by dotted name, and their combination into parameter sets.

A dotted name addresses one value of a scenario's TOML document: ``needle.k``,
``controller.k2``, ``joints.stylet_rotation.kp``, ``obstacles[0].radius``,
``targets[1].motion.amplitude``. Parts are TOML keys; ``[i]`` indexes an array of tables
(0-based, as the scenario's own messages count). Missing tables on the way are created
(``controller.k2`` on a scenario without ``[controller]``); list indices must exist.

Combination: ``grid`` is the cartesian product of the value lists in file order (the last
name varies fastest); ``zip`` takes the i-th value of every list (all lists the same length).
"""

from __future__ import annotations

import copy
import difflib
import itertools
import re
from dataclasses import dataclass
from typing import Any

from ccs_mj.sweep.project import ScenarioError, UserError, planner_param_names, scenario_from_dict

_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_\-]*)((?:\[\d+\])*)$")
_INDEX = re.compile(r"\[(\d+)\]")
MODES = ("grid", "zip")

Step = str | int  # a table key or a list index


@dataclass(frozen=True)
class Override:
    """One swept scenario key: its dotted ``name`` and the ``values`` it takes (TOML values)."""

    name: str
    values: tuple[Any, ...]


def parse_path(name: str) -> tuple[Step, ...]:
    """``"obstacles[0].radius"`` → ``("obstacles", 0, "radius")``; ValueError on bad syntax."""
    steps: list[Step] = []
    for part in name.split("."):
        m = _PART.match(part)
        if not m:
            raise ValueError(f"'{name}' is not a dotted scenario key (write e.g. needle.k, obstacles[0].radius)")
        steps.append(m.group(1))
        steps.extend(int(i) for i in _INDEX.findall(m.group(2)))
    return tuple(steps)


def format_path(steps: tuple[Step, ...]) -> str:
    out = ""
    for s in steps:
        out += f"[{s}]" if isinstance(s, int) else (f".{s}" if out else s)
    return out


def apply(raw: dict, name: str, value: Any) -> dict:
    """A deep copy of scenario document ``raw`` with ``name`` set to ``value``; ValueError if unreachable."""
    out = copy.deepcopy(raw)
    set_in_place(out, name, value)
    return out


def set_in_place(doc: dict, name: str, value: Any) -> None:
    steps = parse_path(name)
    node: Any = doc
    for i, step in enumerate(steps):
        last = i == len(steps) - 1
        where = format_path(steps[:i]) or "the top level"
        if isinstance(step, int):
            if not isinstance(node, list):
                raise ValueError(f"'{where}' is not an array of tables, so '{name}' cannot index it")
            if step >= len(node):
                raise ValueError(f"'{where}' has {len(node)} entries (indices 0..{len(node) - 1}), "
                                 f"so '{name}' does not exist")
        elif not isinstance(node, dict):
            raise ValueError(f"'{where}' is a value ({node!r}), not a table, so '{name}' cannot be set")
        if last:
            node[step] = copy.deepcopy(value)
        else:
            nxt = node[step] if isinstance(step, int) else node.get(step)
            if nxt is None:
                nxt = [] if isinstance(steps[i + 1], int) else {}
                node[step] = nxt
            node = nxt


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

_WORDS = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_NOT_KEYS = {"known", "allowed", "expected", "one", "of", "or", "and", "got"}
_PROBE = "zz_sweep_probe"


def known_keys(raw: dict, parent: tuple[Step, ...]) -> set[str]:
    """Keys the scenario loader accepts in table ``parent`` of document ``raw``.

    Learnt by letting the loader refuse a probe key there (its message lists the allowed
    keys), plus the keys the document already has at that place.
    """
    words: set[str] = set()
    try:
        check_scenario(apply(raw, format_path((*parent, _PROBE)), 0), "<probe>", "probe")
    except ScenarioError as exc:
        groups = re.findall(r"\(([^()]*)\)", str(exc))
        if groups:
            words |= {w for w in _WORDS.findall(groups[-1]) if w.lower() not in _NOT_KEYS}
    except ValueError:
        pass
    node: Any = raw
    for s in parent:
        try:
            node = node[s]
        except (KeyError, IndexError, TypeError):
            node = None
            break
    if isinstance(node, dict):
        words |= {str(k) for k in node}
    if parent == ("planner",):
        words |= set(planner_param_names())
    return words - {_PROBE}


def first_unknown(name: str, raw: dict) -> tuple[str | None, set[str]] | None:
    """For the first part of ``name`` the scenario does not know: (suggested dotted name, valid keys there)."""
    steps = parse_path(name)
    for depth, step in enumerate(steps):
        if isinstance(step, int):
            continue
        vocab = known_keys(raw, steps[:depth])
        if not vocab or step in vocab:
            continue
        close = difflib.get_close_matches(step, sorted(vocab), n=1, cutoff=0.6)
        return (format_path((*steps[:depth], close[0], *steps[depth + 1:])) if close else None), vocab
    return None


def check_scenario(raw: dict, source: str, name: str) -> Any:
    """``from_dict`` with its ScenarioError passed through (the caller words the sweep error)."""
    return scenario_from_dict(raw, source, name)


def validate_override(sweep_source: str, table: str, base_raw: dict, base_source: str, base_name: str,
                      name: str, values: tuple[Any, ...]) -> None:
    """Raise a UserError naming the sweep file, ``[table]``, ``name`` and the fix, before any run.

    Each value is applied alone to the base scenario and validated by the scenario loader;
    an unknown key gets a "did you mean" from the keys valid for its section.
    """
    where = f"{sweep_source}: [{table}]"
    try:
        parse_path(name)
    except ValueError as exc:
        raise UserError(f"{where} {exc}") from None
    for value in values:
        try:
            check_scenario(apply(base_raw, name, value), base_source, base_name)
        except ScenarioError as exc:
            msg = str(exc)
            bad = first_unknown(name, base_raw) if "unknown" in msg else None
            if bad is not None:
                fix = f"did you mean '{bad[0]}'?" if bad[0] else f"the keys there are {', '.join(sorted(bad[1]))}"
                raise UserError(f"{where} unknown scenario key '{name}': {fix} "
                                f"(scenario '{base_name}' says: {msg})") from None
            raise UserError(f"{where} '{name}' = {value!r} is not a valid value for scenario '{base_name}': "
                            f"{msg}. Fix the value in the sweep file.") from None
        except ValueError as exc:  # from apply(): the path does not lead to a value
            raise UserError(f"{where} '{name}': {exc} in scenario '{base_name}'. Fix the key.") from None
