"""What every climbgen command shares: exit codes, output flags, the robot and scenario
inputs (loaded and checked before anything runs), progress bars.

Application layer (docs/architecture.md): it may import the generator and the simulator.  The
simulator's modules (numpy, scipy, ctypes builds) are imported inside the functions that need
them, for start-up speed only: ``climbgen --pole -50`` imports none of them.
"""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from typing import Any

import click

from climbgen.codegen import config
from climbgen.codegen.config import ConfigError

EXIT_BAD_INPUT = 2
EXIT_OUTPUT = 1


class ToolError(RuntimeError):
    """A build or run that a command drives failed (a compiler, an emulator, a check): exit 1."""


def complete_scenario(ctx: click.Context, param: click.Parameter,
                      incomplete: str) -> list[Any]:
    """Shell completion of --scenario: the built-in names and groups, then TOML files."""
    from click.shell_completion import CompletionItem

    from climbgen.sim import scenarios as scen

    names = ["all", "faults", *scen.BUILTIN, *scen.FAULT_BUILTIN]
    items: list[Any] = [CompletionItem(n) for n in names if n.startswith(incomplete)]
    return items or [CompletionItem(incomplete, type="file")]


def output_options(fn: Any) -> Any:
    """--json, -q/--quiet and -v/--verbose: on the group (generation) and on subcommands."""
    fn = click.option("--json", "as_json", is_flag=True,
                      help="Print the summary as one JSON object instead of text.")(fn)
    fn = click.option("-q", "--quiet", is_flag=True,
                      help="Print nothing but errors and warnings.")(fn)
    fn = click.option("-v", "--verbose", count=True,
                      help="Print more (repeatable): the files written.")(fn)
    return fn


def output_style(ctx: click.Context, as_json: bool, quiet: bool, verbose: int) -> dict[str, Any]:
    """The output style of this command, with the group's flags (given before it) merged."""
    o = ctx.find_root().obj or {}
    return {"json": as_json or o.get("json", False), "quiet": quiet or o.get("quiet", False),
            "verbose": max(verbose, o.get("verbose", 0))}


def bar_shown(items: list[Any], quiet: bool) -> bool:
    """Progress bars: on stderr, only when it is a terminal, not --quiet, two items or more."""
    return not quiet and len(items) >= 2 and sys.stderr.isatty()


def progress(items: list[Any], label: str, quiet: bool) -> Any:
    """A progress bar over ``items`` (see :func:`bar_shown`), else the plain items."""
    if not bar_shown(items, quiet):
        return contextlib.nullcontext(items)
    return click.progressbar(items, label=label, file=sys.stderr)



def load_spec(config_path: Path | None, pole: float | None, ts: float | None,
              discretization: str | None) -> config.RobotSpec:
    """The validated robot description with CLI overrides applied."""
    spec = config.paper_robot() if config_path is None else config.load(config_path)
    return config.override(spec, pole=pole, ts=ts, discretization=discretization)



def warn_margins(data: dict[str, Any]) -> None:
    """One stderr line per axis whose margins are poor (REPORT.md section 6 has the numbers)."""
    for name in data["axis_order"]:
        found = data["axes"][name]["warnings"]
        if found:
            click.echo("climbgen: warning: " + "; ".join(found)
                       + " (poor robustness: see REPORT.md section 6)", err=True)



def list_files(out: Path) -> None:
    """-v: every file a command wrote into ``out`` (below work/ excepted: the build cache)."""
    for p in sorted(out.rglob("*")):
        if p.is_file() and "work" not in p.relative_to(out).parts[:1]:
            click.echo(f"  {p}")


def one_config(ctx: click.Context, config_path: Path | None) -> Path | None:
    """The subcommand's --config, or the one given before it; ConfigError if both are given."""
    before = ctx.obj["config_path"]
    if config_path is not None and before is not None:
        raise ConfigError("--config", str(config_path), f"given both before `{ctx.info_name}` "
                          f"({before}) and after it; give it once")
    return config_path or before


def check_scenario(sc: Any, spec: config.RobotSpec,
                   plant_spec: config.RobotSpec | None = None) -> None:
    """A scenario's axes, limits and plant overrides against the robot, before anything runs."""
    from climbgen.sim import cosim, scenarios as scen

    robot_axes = ", ".join(a.name for a in spec.axes)
    for what, axes in (("moves.axis", {m.axis for m in sc.moves} - {None}),
                       ("faults.axis", {f.axis for f in sc.faults})):
        unknown = axes - {a.name for a in spec.axes}
        if unknown:
            raise ConfigError(what, sorted(unknown)[0],
                              f"not an axis of the robot ({robot_axes})", sc.description)
    unknown = {a for a, _, _ in sc.plant.axis_overrides} - {a.name for a in spec.axes}
    if unknown:
        raise ConfigError(f"plant.axes.{sorted(unknown)[0]}", sorted(unknown)[0],
                          f"not an axis of the robot ({robot_axes})", sc.description)
    scen.check_limits(sc, spec)
    # a plant override without a physical plant fails here, before anything runs
    cosim.make_plant(spec if plant_spec is None else plant_spec, sc)


def load_scenarios(names: tuple[str, ...], spec: config.RobotSpec,
                   plant_spec: config.RobotSpec | None = None) -> list:
    """The scenarios named (built-in names, the groups 'all' and 'faults', or TOML files), each
    checked against the robot before anything runs (``climbgen sim`` and ``climbgen emulate``)."""
    from climbgen.sim import scenarios as scen

    groups = {"all": list(scen.BUILTIN), "faults": list(scen.FAULT_BUILTIN)}
    expanded = [n for s in names for n in groups.get(s, [s])]
    loaded = [scen.load(n) for n in expanded]
    seen: dict[str, str] = {}
    for sc in loaded:
        if sc.name in seen:
            raise ConfigError("--scenario", sc.name, "given twice (a scenario's name names "
                              "its output files)")
        seen[sc.name] = sc.description
        check_scenario(sc, spec, plant_spec)
    return loaded
