"""One-way floors: every module imports only from its own layer or below, and no module graph cycle.

The layers (README, *Architecture*), bottom up:

1. base: errors, units, atomic I/O (``runlog``)
2. pure math: ``ccs_mj.controllers`` (numpy/math only, nothing else from ccs_mj), kinematics, tissue,
   environment, the kinematic loop
3. planning (and the OMPL peer): never sees the scenario or the environment object
4. the robot (MuJoCo model, servo, loads), the co-simulation loop, commanders, the tracker, the
   world model given to the planner
5. scenario (TOML → typed sections from the layers below)
6. assembly and applications: run, experiments, tuning, bench, render, sweeps
7. the CLI

The package ``ccs_mj`` itself (``ccs_mj/__init__.py``) is a facade with two faces: what it defines
eagerly (``__version__``) is layer 1, so any module may read ``ccs_mj.__version__``; its lazy
re-exports of the entry points (``run``, ``load_scenario``, ``log_frame``, ``main``, imported inside
its module ``__getattr__`` on first access) sit at the top, so its own outgoing edges count as layer
``FACADE_LAYER`` (7). Edges *to* the bare package are not dependencies on those re-exports (see
``_edges_without_package_inits``), so they do not create cycles either.

The graph is read from the source with an AST walk, so function-local and ``TYPE_CHECKING`` imports
count; a ``importlib.import_module("ccs_mj...")`` string import is allowed only in the CLI, and an
import of a computed module name (``import_module(name)``, ``spec_from_file_location``) only in the
modules of ``DYNAMIC_IMPORTS_ALLOWED``, each with its reason: among them ``ccs_mj.plugins``, the one
resolver of the user's ``[planner] class`` / ``[controller] class``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# (module-name prefix, layer); the longest matching prefix wins.
LAYERS: tuple[tuple[str, int], ...] = (
    ("ccs_mj", 1),
    ("ccs_mj.errors", 1), ("ccs_mj.units", 1), ("ccs_mj.runlog", 1), ("ccs_mj.models", 1), ("ccs_mj.provenance", 1),
    ("ccs_mj.workers", 1), ("ccs_mj.names", 1), ("ccs_mj.run_folder", 1),
    ("ccs_mj.plotting", 1),
    ("ccs_mj.controllers", 2), ("ccs_mj.kinematics", 2), ("ccs_mj.tissue", 2), ("ccs_mj.environment", 2),
    ("ccs_mj.kinematic_loop", 2), ("ccs_mj.clearance", 2), ("ccs_mj.sensing", 2), ("ccs_mj.estimation", 2),
    ("ccs_mj.motion_estimation", 2), ("ccs_mj.contacts", 2), ("ccs_mj.procedure", 2), ("ccs_mj.deformable", 2),
    ("ccs_mj.planning", 3), ("ccs_mj.ompl_peer", 3),
    ("ccs_mj.robot", 4), ("ccs_mj.cosim", 4), ("ccs_mj.open_loop", 4), ("ccs_mj.tracker", 4),
    ("ccs_mj.world_model", 4), ("ccs_mj.supervisor", 4), ("ccs_mj.supervised", 4),
    ("ccs_mj.scenario", 5), ("ccs_mj.scenarios", 5), ("ccs_mj.overrides", 5),
    ("ccs_mj.assembly", 6), ("ccs_mj.runner", 6), ("ccs_mj.experiments", 6), ("ccs_mj.plan_command", 6),
    ("ccs_mj.planner_experiments", 6), ("ccs_mj.tuning", 6), ("ccs_mj.bench", 6), ("ccs_mj.render", 6),
    ("ccs_mj.sweep", 6), ("ccs_mj.suite", 6), ("ccs_mj.suite_experiment", 6), ("ccs_mj.sensing_experiment", 6),
    ("ccs_mj.gym", 6), ("ccs_mj.plugins", 6), ("ccs_mj.warmup", 6), ("ccs_mj.run_progress", 6),
    ("ccs_mj.gallery", 6),
    ("ccs_mj.cli", 7), ("ccs_mj.__main__", 7),
)
FACADE, FACADE_LAYER = "ccs_mj", 7  # the package __init__'s lazy exports import from the top (see docstring)
PURE = "ccs_mj.controllers"  # may import nothing from ccs_mj outside itself
STRING_IMPORTS_ALLOWED = {"ccs_mj.cli"}
# Imports of a module whose name is computed (not a literal): each is a way round the import graph above,
# so each needs a reason.
DYNAMIC_IMPORTS_ALLOWED = {
    "ccs_mj.cli": "imports each subcommand's module lazily, so a missing extra only disables its command",
    # the one resolver of user code: [planner] class / [controller] class name the user's modules by
    # import path or file (docs/plugins.md); nothing else in the package imports by a name given as data
    "ccs_mj.plugins": "resolves the scenario's [planner] class / [controller] class",
    "ccs_mj.bench": "patches its table of timed functions, and loads the benchmarks/ scripts by file",
    "ccs_mj.render.gl": "imports the OpenGL backend MUJOCO_GL names (mujoco.egl, mujoco.osmesa, mujoco.glfw)",
}
_DYNAMIC_CALLS = {"import_module", "spec_from_file_location", "__import__"}


def layer_of(module: str) -> int:
    best = max((p for p, _ in LAYERS if module == p or module.startswith(p + ".")), key=len, default=None)
    if best is None:
        raise KeyError(f"{module} has no layer: add it to LAYERS in tests/test_layers.py and README")
    return dict(LAYERS)[best]


def source_modules(root: Path = ROOT) -> dict[str, Path]:
    """Installed module name → source file (``controllers/`` and ``models/`` install under ccs_mj)."""
    out: dict[str, Path] = {}
    for base, prefix in ((root / "ccs_mj", "ccs_mj"), (root / "controllers", "ccs_mj.controllers")):
        for f in base.rglob("*.py"):
            parts = list(f.relative_to(base).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([prefix, *parts])] = f
    return out


def _resolve(name: str, known: set[str]) -> str | None:
    """The known module ``name`` refers to (a symbol's module for ``from pkg import symbol``)."""
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


def dynamic_imports(path: Path) -> list[int]:
    """Lines of ``importlib.import_module`` / ``spec_from_file_location`` / ``__import__`` calls whose
    module name is not a literal."""
    lines = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Call) and node.args and not isinstance(node.args[0], ast.Constant):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else None
            if name in _DYNAMIC_CALLS:
                lines.append(node.lineno)
    return lines


def imports_of(module: str, path: Path, known: set[str]) -> tuple[set[str], list[str]]:
    """(ccs_mj modules imported anywhere in the file, string imports via importlib)."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    pkg = module if is_pkg else module.rpartition(".")[0]
    found: set[str] = set()
    strings: list[str] = []
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            subs = [f"{base}.{a.name}" for a in node.names]
            # ``from pkg import submodule`` depends on the submodule; ``from pkg import name`` on pkg
            names = subs if all(n in known for n in subs) else [*subs, base]
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == "import_module" and node.args and isinstance(node.args[0], ast.Constant)
              and str(node.args[0].value).startswith("ccs_mj")):
            strings.append(str(node.args[0].value))
        for n in names:
            r = _resolve(n, known)
            if r is not None and r != module:
                found.add(r)
    return found, strings


def module_graph(root: Path = ROOT) -> tuple[dict[str, set[str]], dict[str, list[str]]]:
    mods = source_modules(root)
    known = set(mods)
    graph, strings = {}, {}
    for m, p in mods.items():
        graph[m], strings[m] = imports_of(m, p, known)
    return graph, strings


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """Every edge that goes up a layer, or out of the pure controllers package."""
    bad = []
    for m, deps in sorted(graph.items()):
        for d in sorted(deps):
            if m.startswith(PURE) and not (d == PURE or d.startswith(PURE + ".")) and d != "ccs_mj":
                bad.append(f"{m} (pure math) imports {d}")
            elif layer_of(d) > (FACADE_LAYER if m == FACADE else layer_of(m)):
                bad.append(f"{m} (layer {layer_of(m)}) imports {d} (layer {layer_of(d)})")
    return bad


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _edges_without_package_inits(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    # ``import ccs_mj.x`` runs ccs_mj/__init__.py first; that is not a dependency of x on ccs_mj.
    return {m: {d for d in deps if d != "ccs_mj"} for m, deps in graph.items()}


@pytest.fixture(scope="module")
def tree():
    return module_graph()


def test_every_module_has_a_layer(tree):
    graph, _ = tree
    for m in graph:
        layer_of(m)


def test_no_upward_import_in_the_tree(tree):
    graph, _ = tree
    assert upward_imports(graph) == []


def test_no_import_cycle_in_the_tree(tree):
    graph, _ = tree
    assert cycles(_edges_without_package_inits(graph)) == []


def test_no_string_imports_outside_the_cli(tree):
    _, strings = tree
    assert {m: s for m, s in strings.items() if s and m not in STRING_IMPORTS_ALLOWED} == {}


def test_imports_by_computed_name_only_where_allowed():
    found = {m: lines for m, p in source_modules().items() if (lines := dynamic_imports(p))}
    assert {m: v for m, v in found.items() if m not in DYNAMIC_IMPORTS_ALLOWED} == {}
    assert "ccs_mj.plugins" in found  # the resolver is seen (the check is not vacuous)


def test_the_checks_catch_a_deliberate_upward_import_and_a_cycle():
    """A synthetic graph: planning reaching the scenario, the pure controllers reaching kinematics,
    and a cycle between two layer-4 modules."""
    graph = {
        "ccs_mj.planning.rrtstar": {"ccs_mj.planning.params", "ccs_mj.scenario"},
        "ccs_mj.controllers.chained": {"ccs_mj.kinematics"},
        "ccs_mj.cosim": {"ccs_mj.tracker"},
        "ccs_mj.tracker": {"ccs_mj.cosim"},
        "ccs_mj.runner": {"ccs_mj.scenario", "ccs_mj.cosim"},
    }
    bad = upward_imports(graph)
    assert "ccs_mj.planning.rrtstar (layer 3) imports ccs_mj.scenario (layer 5)" in bad
    assert "ccs_mj.controllers.chained (pure math) imports ccs_mj.kinematics" in bad
    assert len(bad) == 2
    assert cycles(graph) == [["ccs_mj.cosim", "ccs_mj.tracker"]]


def test_the_ast_walk_sees_function_local_and_type_checking_imports(tmp_path):
    pkg = tmp_path / "ccs_mj"
    (pkg / "planning").mkdir(parents=True)
    (tmp_path / "controllers").mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "scenario.py").write_text("")
    (pkg / "planning" / "__init__.py").write_text("")
    (pkg / "planning" / "geometry.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ccs_mj.scenario import Scenario\n")
    (pkg / "planning" / "rrtstar.py").write_text(
        "def f():\n    from .. import scenario\n    import importlib\n    importlib.import_module('ccs_mj.scenario')\n")
    graph, strings = module_graph(tmp_path)
    assert graph["ccs_mj.planning.geometry"] == {"ccs_mj.scenario"}
    assert graph["ccs_mj.planning.rrtstar"] == {"ccs_mj.scenario"}
    assert strings["ccs_mj.planning.rrtstar"] == ["ccs_mj.scenario"]
    assert len(upward_imports(graph)) == 2
