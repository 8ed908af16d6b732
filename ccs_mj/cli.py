"""The ``ccs-mj`` command line (also ``python -m ccs_mj``).

Subcommands: ``run``, ``plan``, ``experiment NAME``, ``render``, ``figure``, ``tune-pd``,
``sweep``, ``bench``, ``scenarios``. Each is implemented in the module that owns the concept; this
file only parses arguments and turns expected errors into one-paragraph messages.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import textwrap
from collections.abc import Callable, Sequence

from ccs_mj.errors import ScenarioError, UserError

# (module, function adding arguments, function running) — imported lazily so that a
# missing optional extra only affects its own subcommand.
_COMMANDS: dict[str, tuple[str, str, str, str]] = {
    "run": ("ccs_mj.runner", "add_run_arguments", "cmd_run",
            "co-simulate an insertion (open-loop program, Case I or Case II) and write a log"),
    "plan": ("ccs_mj.plan_command", "add_plan_arguments", "cmd_plan",
             "plan trajectories for a scenario and write plan.json"),
    "render": ("ccs_mj.render.commands", "add_render_arguments", "cmd_render",
               "render a video of an existing run directory"),
    "figure": ("ccs_mj.render.commands", "add_figure_arguments", "cmd_figure",
               "make the paper's figures (fig8, fig9, errors)"),
    "view": ("ccs_mj.render.viewer", "add_view_arguments", "cmd_view",
             "replay a run directory in MuJoCo's interactive viewer (needs a display)"),
    "tune-pd": ("ccs_mj.tuning.command", "add_tune_arguments", "cmd_tune",
                "test and tune the joint PD gains in the MuJoCo model"),
    "sweep": ("ccs_mj.sweep.cli", "add_sweep_arguments", "cmd_sweep",
              "run a sweep (scenario × cases × targets × seeds × overrides) on a process pool or Dask"),
    "bench": ("ccs_mj.bench", "add_bench_arguments", "cmd_bench",
              "measure the speed of every stage and print a table"),
    "suite": ("ccs_mj.suite", "add_suite_arguments", "cmd_suite", "generate a scenario suite (seeded random scenes)"),
}


def _experiments() -> dict[str, tuple[Callable, Callable]]:
    exps: dict[str, tuple[Callable, Callable]] = {}
    for mod in ("ccs_mj.plan_command", "ccs_mj.experiments", "ccs_mj.suite_experiment"):
        try:
            exps.update(getattr(importlib.import_module(mod), "EXPERIMENTS", {}))
        except ImportError:
            continue
    return exps


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ccs-mj", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (mod, add, _run, help_) in _COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        try:
            getattr(importlib.import_module(mod), add)(p)
        except ImportError as exc:
            p.set_defaults(_unavailable=f"'{name}' is unavailable: {exc}")
        p.set_defaults(_module=mod, _func=_run)
    exp = sub.add_parser("experiment", help="reproduce the paper's experiments")
    exp_sub = exp.add_subparsers(dest="experiment", metavar="NAME")
    for name, (add, run) in _experiments().items():
        p = exp_sub.add_parser(name, help=(run.__doc__ or "").strip().splitlines()[0] if run.__doc__ else None)
        add(p)
        p.set_defaults(_callable=run)
    sc = sub.add_parser("scenarios", help="list the built-in scenarios")
    sc.set_defaults(_callable=_cmd_scenarios)
    return parser


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from ccs_mj.scenario import builtin_scenarios

    for name in builtin_scenarios():
        print(name)
    return 0


def _fail(msg: str) -> int:
    print("ccs-mj: error: " + textwrap.fill(str(msg), width=100, subsequent_indent="  "), file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    # mujoco reads MUJOCO_GL once, at its first import: default to headless EGL, and turn a
    # setting that would make that import crash into a message that says the fix.
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        from ccs_mj.render.gl import check_backend_importable, requested_backend

        requested_backend()
        check_backend_importable()
    except UserError as exc:
        return _fail(str(exc))
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "_unavailable", None):
        return _fail(args._unavailable)
    func = getattr(args, "_callable", None)
    if func is None and getattr(args, "_module", None):
        func = getattr(importlib.import_module(args._module), args._func)
    if func is None:
        parser.print_help()
        return 2
    try:
        return int(func(args) or 0)
    except (ScenarioError, UserError, FileNotFoundError) as exc:
        return _fail(str(exc))
    except KeyboardInterrupt:
        return _fail("interrupted; outputs written so far are kept (a partial log says \"complete\": false)")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
