"""Command line: ``climbgen --pole -50 --out firmware/`` generates; subcommands do the rest.

Only this module touches the filesystem.  Every bad input ends in one line on stderr,
``climbgen: error: <field> = <value>: <limit>``, a non-zero exit status and no output written.
"""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path
from typing import Any

import click

from . import __version__, config, cost_model, stm32_map
from .config import ConfigError
from .fixedpoint import FixedPointError
from .identify import IdentifyError
from .identify.command import identify
from .output import OutputError

EXIT_BAD_INPUT = 2
EXIT_OUTPUT = 1


def _complete_scenario(ctx: click.Context, param: click.Parameter,
                       incomplete: str) -> list[Any]:
    """Shell completion of --scenario: the built-in names and groups, then TOML files."""
    from click.shell_completion import CompletionItem

    from sim import scenarios as scen

    names = ["all", "faults", "checks", *scen.BUILTIN, *scen.FAULT_BUILTIN, *scen.CHECK_BUILTIN]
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


def _style(ctx: click.Context, as_json: bool, quiet: bool, verbose: int) -> dict[str, Any]:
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


def _keys_help() -> str:
    rows = ["\b", "robot.toml keys (unit; default; range):"]
    for key, (unit, default, rng) in config.TOP_KEYS.items():
        rows.append(f"  {key:<22} {unit}; default {default}; {rng}")
    rows.append("  [axes.<name>]          one table per axis (1 to 8), names "
                f"{config.AXIS_NAME_PATTERN}")
    for key, (unit, default, rng) in config.AXIS_KEYS.items():
        rows.append(f"    {key:<20} {unit}; default {default}; {rng}")
    rows.append("  [experiment]           the firmware's identification experiments "
                "(docs/identify.md)")
    for key, (unit, default, rng) in config.EXPERIMENT_KEYS.items():
        rows.append(f"    {key:<20} {unit}; default {default}; {rng}")
    rows.append("  [stm32.<family>]       the Cortex-M port's timers and pins, family G0 | F1 | F4 "
                "(ports/cortex-m/README.md)")
    for key, (unit, default, rng) in stm32_map.FAMILY_KEYS.items():
        rows.append(f"    {key:<20} {unit}; default {default}; {rng}")
    rows.append("  [stm32.<family>.axes.<name>]")
    for key, (unit, default, rng) in stm32_map.AXIS_KEYS.items():
        rows.append(f"    {key:<20} {unit}; default {default}; {rng}")
    rows.append("Without --config: the paper's robot, axes left (A=159, B=11) and right "
                "(A=260, B=13), 1200 counts/rev.")
    return "\n".join(rows)


def load_spec(config_path: Path | None, pole: float | None, ts: float | None,
              discretization: str | None) -> config.RobotSpec:
    """The validated robot description with CLI overrides applied."""
    spec = config.paper_robot() if config_path is None else config.load(config_path)
    return config.override(spec, pole=pole, ts=ts, discretization=discretization)


def _demote(markdown: str) -> str:
    """Push every heading of a measured report one level down, below REPORT.md's sections."""
    return "\n".join("##" + line if line.startswith("#") else line
                     for line in markdown.splitlines()) + "\n"


def measure(files: dict[str, str], quiet: bool = True) -> dict[str, str]:
    """Build the rendered tree with the cross toolchains and measure it (sizes, cycles).

    Returns markdown sections for REPORT.md: flash and RAM per module and per port
    (sim.bench_sizes) and exact cycles / executed instructions per call (sim.pil.cost).
    """
    import tempfile

    from sim import bench_sizes
    from sim.pil import cost

    from . import output
    from .progress import Progress

    bar = Progress(2, "--measure", "steps (about 30 s)", quiet=quiet)
    with tempfile.TemporaryDirectory(prefix="climbgen-measure-") as tmp:
        tree = Path(tmp) / "firmware"
        output.write_tree(tree, files)
        try:
            bar.note("building every module and port (flash, RAM) ...")
            sizes = bench_sizes.markdown(bench_sizes.measure(tree), standalone=False)
            bar(1)
            bar.note("cycles per call on simavr and QEMU ...")
            cycles = cost.collect(tree, Path(tmp) / "work").markdown()
            bar(2)
        except Exception as exc:  # noqa: BLE001 - any tool failure is one clear line
            bar.close()
            raise OutputError(f"--measure: building or running the firmware failed "
                              f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                              "); it needs avr-gcc, arm-none-eabi-gcc, qemu-system-arm and "
                              "libsimavr") from None
    return {"sizes_markdown": _demote(sizes), "cost_markdown": _demote(cycles)}


MEASURE_MODES = ("all", "auto")


def measure_missing() -> list[str]:
    """The tools --measure needs that are not installed (empty: it can measure everything)."""
    from sim.pil import cost, targets

    return sorted({tool for name in cost.COST_TARGETS
                   for tool in targets.TARGETS[name].missing()})


def check_required_ports(data: dict[str, Any], required: tuple[str, ...]) -> None:
    """--port: every named port (or STM32 board) must be able to drive the robot."""
    fw = data["firmware"]
    left = {o["port"]: o for o in fw["left_out"]}
    for port in required:
        if port == "cortex-m" and not fw["ports"]["cortex_m"]["targets"]:
            most = max(o["max_axes"] for o in fw["left_out"] if o["port"] != "avr")
            raise ConfigError("--port", port, f"no STM32 board drives more than {most} axes, "
                              f"the robot has {len(data['axis_order'])}")
        if port in left:
            raise ConfigError("--port", port, f"drives at most {left[port]['max_axes']} axes, "
                              f"the robot has {left[port]['axes']}")


def check_arduino_paths(data: dict[str, Any], out: Path | None, arduino: Path | None,
                        arduino_zip: Path | None) -> None:
    """--arduino / --arduino-zip: the robot has an AVR port, and the library's directory is
    neither --out nor inside it (nor --out inside it): each directory holds one tree."""
    if arduino is None and arduino_zip is None:
        return
    option, value = ("--arduino", arduino) if arduino is not None else ("--arduino-zip",
                                                                        arduino_zip)
    left = {o["port"]: o for o in data["firmware"]["left_out"]}
    if "avr" in left:
        raise ConfigError(option, str(value), "the Arduino library is the ATmega328P port, "
                          f"which drives at most {left['avr']['max_axes']} axes; the robot has "
                          f"{left['avr']['axes']}")
    if arduino is None or out is None:
        return
    a, o = arduino.resolve(), out.resolve()
    if a == o or o in a.parents or a in o.parents:
        raise ConfigError("--arduino", str(arduino), f"overlaps --out {out}: give a directory "
                          "outside it (each output directory holds one tree)")


def generate(spec: config.RobotSpec, out: Path | None, force: bool,
             measured: bool | str = False, plots: bool = False, quiet: bool = True,
             required_ports: tuple[str, ...] = (), arduino: Path | None = None,
             arduino_zip: Path | None = None) -> dict[str, Any]:
    """Design, render (and optionally measure and plot) and write; returns the design data.

    ``measured``: False, "all" (True): every toolchain must be installed, or "auto": measure on
    what is installed (REPORT.md names what was skipped).  ``arduino`` / ``arduino_zip``: also
    write the Arduino library (codegen.arduino_library) as a directory / a zip; ``out`` None:
    only those.  Everything is checked and rendered before the first file is written
    (codegen.output).
    """
    from . import arduino_library, output, pipeline, render

    data = pipeline.build(spec)
    check_required_ports(data, required_ports)
    check_arduino_paths(data, out, arduino, arduino_zip)
    for left_out in data["firmware"]["left_out"]:
        click.echo(f"climbgen: warning: {left_out['message']}", err=True)
    if plots:
        from . import loop_plots

        data["plots"] = loop_plots.plot_files()
    files: dict[str, str | bytes] = dict(render.render(data))
    if measured:
        output.check(out, files, force)
        missing = measure_missing() if measured in (True, "all") else []
        if missing:
            raise ConfigError("--measure", "all", f"needs the cross toolchains; missing: "
                              f"{', '.join(missing)} (install them: make toolchains) or give "
                              "--measure=auto to measure only on what is installed")
        data["measured"] = measure(files, quiet)
        files = dict(render.render(data))
    if plots:
        output.check(out, {**files, **dict.fromkeys(loop_plots.plot_files(), b"")}, force)
        files.update(loop_plots.render(data))
    library = arduino_library.layout(files) if arduino or arduino_zip else {}
    if out is not None:
        output.check(out, files, force)
    zipped = arduino_library.check_outputs(library, arduino, arduino_zip, force,
                                           data["climbgen_version"])
    if out is not None:
        output.write_tree(out, files, force=force)
    arduino_library.write(library, arduino, arduino_zip, force, zipped)
    return data


def summary_json(data: dict[str, Any], out: Path | None, files: list[str]) -> dict[str, Any]:
    """The generation summary as JSON-ready data (gains, quantized poles, ports)."""
    fw = data["firmware"]
    return {
        "climbgen_version": data["climbgen_version"], "out": None if out is None else str(out),
        "files": files,
        "ts": data["ts"], "discretization": data["discretization"],
        "axes": {name: {"A": data["axes"][name]["A"], "B": data["axes"][name]["B"],
                        "pole": data["axes"][name]["pole"],
                        "gains": data["axes"][name]["gains"],
                        "closed_loop_poles_s": data["axes"][name]["closed_loop_poles_s"]}
                 for name in data["axis_order"]},
        "ports": {"host": True, "avr": bool(fw["ports"]["avr"]["fits"]),
                  "cortex_m": [t["name"] for t in fw["ports"]["cortex_m"]["targets"]]},
        "left_out": [o["message"] for o in fw["left_out"]],
    }


def _summary(data: dict[str, Any], out: Path, nfiles: int) -> None:
    click.echo(f"climbgen {data['climbgen_version']}: wrote {nfiles} files to {out}/ "
               f"(ts = {data['ts']:g} s, {data['discretization']})")
    for name in data["axis_order"]:
        ax = data["axes"][name]
        g = ax["gains"]
        poles = ", ".join(f"{p[0]:.2f}{p[1]:+.2f}j" for p in ax["closed_loop_poles_s"])
        click.echo(f"  {name}: A={ax['A']:g} B={ax['B']:g} pole={ax['pole']:g}  "
                   f"a0={g['a0']:.6g} a1={g['a1']:.6g} a2={g['a2']:.6g} b1={g['b1']:.6g} "
                   f"b2={g['b2']:.6g} ca={g['ca']:.6g}  quantized poles [rad/s]: {poles}")
    if data["discretization"] == "tustin":
        click.echo("  (tustin: the continuous design with four poles at p, discretized by "
                   "Tustin, in a loop with the ZOH plant; the two maps warp the quadruple pole "
                   "into the two pairs above, not exp(p*Ts): REPORT.md section 6; "
                   "--discretization exact places them at exp(p*Ts))")
    warn_margins(data)


def warn_margins(data: dict[str, Any]) -> None:
    """One stderr line per axis whose margins are poor (REPORT.md section 6 has the numbers)."""
    for name in data["axis_order"]:
        found = data["axes"][name]["warnings"]
        if found:
            click.echo("climbgen: warning: " + "; ".join(found)
                       + " (poor robustness: see REPORT.md section 6)", err=True)


@click.group(invoke_without_command=True, epilog=_keys_help(),
             context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--pole", type=float, default=None,
              help="Quadruple closed-loop pole p for every axis, rad/s (negative; default -50, "
                   "or the per-axis pole of --config).")
@click.option("--ts", type=float, default=None,
              help="Sample time, s (default 0.001; 1e-5 <= ts <= 0.1).")
@click.option("--discretization", type=click.Choice(config.DISCRETIZATIONS), default=None,
              help="tustin: emulate the paper's continuous controller (default); exact: pole "
                   "placement in z for the ZOH plant, poles exactly at exp(p*Ts).")
@click.option("--config", "config_path", type=click.Path(path_type=Path, dir_okay=True),
              default=None, help="Robot description (TOML); replaces the built-in paper robot.")
@click.option("--out", type=click.Path(path_type=Path, file_okay=True), default=None,
              help="Output directory for the generated firmware: created if missing, else "
                   "kept (a symlink is written through); each generated file is replaced "
                   "atomically, stale generated files are removed, your own files are never "
                   "touched.")
@click.option("--arduino", type=click.Path(path_type=Path, file_okay=True), default=None,
              help="Also write the Arduino library (AVR port) into this directory, e.g. "
                   "~/Arduino/libraries/climbgen: library.properties, library.json "
                   "(PlatformIO), README.md, src/ (every generated source and the AVR port's, "
                   "copied from the tree) and examples/.  Same contract as --out; without "
                   "--out only the library is written.")
@click.option("--arduino-zip", type=click.Path(path_type=Path, dir_okay=False), default=None,
              help="Also write the Arduino library as a zip (top folder climbgen/) for the "
                   "IDE's Sketch > Include Library > Add .ZIP Library; the same bytes for the "
                   "same design.  A file there that climbgen did not write is kept unless "
                   "--force.")
@click.option("--force", is_flag=True, help="Overwrite generated files that were edited by hand.")
@click.option("--measure", type=click.Choice(MEASURE_MODES), is_flag=False, flag_value="all",
              default=None, metavar="[=auto]",
              help="Also build the firmware with the cross compilers and run it on simavr and "
                   "QEMU; REPORT.md then shows flash/RAM per module and port and the cycles "
                   "per tick with the CPU load (about 30 s).  Needs avr-gcc, "
                   "arm-none-eabi-gcc, qemu-system-arm and libsimavr-dev, else an error; "
                   "--measure=auto measures only on the installed ones.")
@click.option("--plots", is_flag=True,
              help="Also write plots/*.png (REPORT.md links them): Bode of the loop gain with "
                   "the margins, Nyquist, closed-loop poles in z, step and ramp responses "
                   "(about 3 s; byte-identical for the same design and matplotlib).")
@click.option("--port", "ports", multiple=True,
              type=click.Choice(["avr", "cortex-m", "stm32g071", "stm32f103", "stm32f411"]),
              help="A port (or STM32 board) the robot needs: generation fails, writing nothing, "
                   "if it cannot drive the robot's axes (default: such ports are left out with "
                   "a warning).  Repeatable.")
@output_options
@click.version_option(__version__, prog_name="climbgen")
@click.pass_context
def cli(ctx: click.Context, pole: float | None, ts: float | None, discretization: str | None,
        config_path: Path | None, out: Path | None, arduino: Path | None,
        arduino_zip: Path | None, force: bool, measure: str | None,
        plots: bool, ports: tuple[str, ...], as_json: bool, quiet: bool, verbose: int) -> None:
    """Generate integer C99 GPI position controllers for DC-motor wheels.

    climbgen --pole -50 --out firmware/ derives the gains symbolically (the paper's Table 2,
    corrected), discretizes them at Ts, plans the fixed-point arithmetic with proven bounds, and
    writes the C sources, headers, design.json and REPORT.md into the output directory;
    --arduino DIR (with --out or without) writes the same design as an Arduino library.
    """
    ctx.ensure_object(dict)
    ctx.obj.update(pole=pole, ts=ts, discretization=discretization, config_path=config_path,
                   json=as_json, quiet=quiet, verbose=verbose)
    if ctx.invoked_subcommand is not None:
        return
    if out is None:
        if pole is None and ts is None and discretization is None and config_path is None \
                and arduino is None and arduino_zip is None:
            click.echo(ctx.get_help())
            return
        if arduino is None and arduino_zip is None:
            raise ConfigError("--out", None, "required: the directory to write the firmware "
                              "into (or --arduino DIR / --arduino-zip FILE for the library)")
        for flag, given in (("--measure", measure), ("--plots", plots)):
            if given:
                raise ConfigError(flag, None, "needs --out (it adds to REPORT.md and plots/ "
                                  "of the firmware tree, which the library does not hold)")
    spec = load_spec(config_path, pole, ts, discretization)
    data = generate(spec, out, force, measured=measure or False, plots=plots,
                    quiet=quiet or as_json, required_ports=ports, arduino=arduino,
                    arduino_zip=arduino_zip)
    from . import output

    def written(directory: Path | None) -> list[str]:
        if directory is None:
            return []
        return sorted(p.relative_to(directory).as_posix() for p in directory.rglob("*")
                      if p.is_file() and output.is_generated(p))

    files, library = written(out), written(arduino)
    if as_json:
        summary = summary_json(data, out, files)
        summary.update({"arduino": None if arduino is None else str(arduino),
                        "arduino_files": library,
                        "arduino_zip": None if arduino_zip is None else str(arduino_zip)})
        click.echo(json.dumps(summary, sort_keys=True))
        warn_margins(data)
    elif quiet:
        warn_margins(data)
    else:
        if out is not None:
            _summary(data, out, len(files))
        for where, what in ((arduino, f"{len(library)} files"), (arduino_zip, "zip")):
            if where is not None:
                click.echo(f"climbgen {data['climbgen_version']}: wrote the Arduino library "
                           f"({what}) to {where}")
        if verbose:
            for base, names in ((out, files), (arduino, library)):
                for f in names:
                    click.echo(f"  {base / f}")
    warning = cost_model.warning(data)
    if warning:
        click.echo(warning, err=True)       # non-fatal: the firmware was written


def _list_files(out: Path) -> None:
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
    from sim import cosim, scenarios as scen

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
    """The scenarios named (built-in names, the groups 'all', 'faults' and 'checks', or TOML
    files), each checked against the robot before anything runs (``climbgen sim`` and
    ``climbgen emulate``)."""
    from sim import scenarios as scen

    groups = {"all": list(scen.BUILTIN), "faults": list(scen.FAULT_BUILTIN),
              "checks": list(scen.CHECK_BUILTIN)}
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


@cli.command("sim")
@click.option("--scenario", "scenarios", multiple=True, required=True,
              shell_complete=_complete_scenario,
              help="Built-in scenario (case1-bezier, case1-step, case2, case3, or 'all'; the "
                   "fault injections fault-stall, fault-encoder-lost, fault-encoder-jump, "
                   "fault-encoder-reversed, fault-encoder-shorted, fault-tracking, or 'faults'; "
                   "the power-up check's check-encoder-reversed, check-motor-reversed, or "
                   "'checks', for a robot with fault_check = true) or a scenario TOML file; "
                   "repeatable.")
@click.option("--out", type=click.Path(path_type=Path, file_okay=True), required=True,
              help="Directory for metrics.json, the PNG plots and the CSV traces, and work/ "
                   "(the generated firmware and its host build per design, reused by later "
                   "runs).  A re-run merges its scenarios into an existing metrics.json.")
@click.option("--no-feedforward", is_flag=True,
              help="Feed the controller theta* itself instead of the flatness-shaped reference.")
@click.option("--config", "config_path", type=click.Path(path_type=Path), default=None,
              help="Robot description (TOML), as for generation.")
@click.option("--encoder", type=click.Choice(["counter", "isr"]), default=None,
              help="How the encoder reaches the firmware: a 16-bit hardware counter, or every "
                   "A/B edge through the ISR decoder (default: the scenario's, else counter).")
@click.option("--plant", "plant_path", type=click.Path(path_type=Path), default=None,
              help="Robot description (TOML) whose A and B the simulated plant has (default: "
                   "the design's).  Design from identified values (--config) against the "
                   "true ones here: the identification round trip.")
@output_options
@click.pass_context
def sim_cmd(ctx: click.Context, scenarios: tuple[str, ...], out: Path, no_feedforward: bool,
            config_path: Path | None, encoder: str | None, plant_path: Path | None,
            as_json: bool, quiet: bool, verbose: int) -> None:
    """Generate, build and co-simulate the firmware against the nonlinear plant.

    The very C that will be flashed is built with its host port into a shared library and run
    tick by tick against a physical model of the climbing robot (sim/plant.py).  Writes
    <scenario>.png (the paper's figure layout), <scenario>.csv and then metrics.json into --out
    after each scenario (an interrupted run's metrics.json lists only what was written; a
    re-run adds its scenarios to an existing metrics.json).  The host library is built once
    per design into the build cache ($CLIMBGEN_CACHE_DIR, else ~/.cache/climbgen; README
    "Caches").  Give --config either before or after `sim`, not both.
    """
    import math

    from sim import cosim, report, scenarios as scen

    from . import output

    o = ctx.obj
    spec = load_spec(one_config(ctx, config_path), o["pole"], o["ts"], o["discretization"])
    plant_spec = None
    if plant_path is not None:
        plant_spec = config.load(plant_path, option="--plant")
        cosim.check_plant(spec, plant_spec)
    loaded = load_scenarios(scenarios, spec, plant_spec)
    output.check_dir(out)
    report.read_metrics(out / "metrics.json")     # refuse a metrics.json that is not ours
    from sim import buildcache

    work = buildcache.default_dir()           # each distinct design is built once
    rpc = {a.name: 2 * math.pi / a.counts_per_rev for a in spec.axes}
    style = _style(ctx, as_json, quiet, verbose)
    tables: list[str] = []
    results: dict[str, Any] = {}
    silent = style["quiet"] or style["json"]
    live = not silent and not bar_shown(loaded, silent)   # tables as they come, without a bar
    with progress(loaded, "co-simulating", silent) as bar:
        for sc in bar:
            tables.append(_sim_one(sc, spec, work, out, no_feedforward, encoder, plant_spec,
                                   rpc, results))
            if live:
                click.echo(tables[-1])
    if style["json"]:
        click.echo(json.dumps({"out": str(out), "scenarios": results}, sort_keys=True))
        return
    if style["quiet"]:
        return
    for table in ([] if live else tables):
        click.echo(table)
    click.echo(f"wrote {out}/metrics.json and the plots and traces of {len(loaded)} scenario(s)")


def _sim_one(sc: Any, spec: config.RobotSpec, work: Path, out: Path, no_feedforward: bool,
             encoder: str | None, plant_spec: config.RobotSpec | None,
             rpc: dict[str, float], results: dict[str, Any]) -> str:
    """Co-simulate one scenario, write its outputs; returns its text table."""
    from sim import cosim, report

    ff = sc.feedforward and not no_feedforward
    trace, metrics = cosim.run(sc, spec, work, feedforward=ff, encoder=encoder,
                               plant_spec=plant_spec,
                               before_build=report.preload_plots)  # matplotlib while gcc runs
    meta = {"feedforward": ff, "ts": spec.ts_s, "duration_s": sc.duration_s,
            "encoder": encoder or sc.encoder, "faults": [f.describe() for f in sc.faults]}
    if plant_spec is not None:
        meta["plant"] = {a.name: {"A": a.A, "B": a.B} for a in plant_spec.axes}
    report.write(out, sc, trace, metrics, meta)
    results[sc.name] = {"metrics": metrics, **meta}
    return report.table(sc.name + ("" if ff else " (no feedforward)"), metrics, rpc)


@cli.command("experiment")
@click.option("--kind", type=click.Choice(["ramp", "steps"]), required=True,
              help="ramp: open-loop PWM ramp in both directions (static friction); steps: "
                   "reference steps under the P controller (A and B).")
@click.option("--axis", default=None,
              help="Axis to run it on (default: the robot's first axis).")
@click.option("--out", type=click.Path(path_type=Path, dir_okay=False), required=True,
              help="CSV log to write (t,ref,pos,u), byte for byte as the log UART sends it.")
@click.option("--config", "config_path", type=click.Path(path_type=Path), default=None,
              help="Robot description (TOML) of the firmware, as for generation.")
@click.option("--plant", "plant_path", type=click.Path(path_type=Path), default=None,
              help="Robot description (TOML) whose A and B the simulated wheel really has "
                   "(default: the design's); the axis needs the design's counts_per_rev.")
@output_options
@click.pass_context
def experiment_cmd(ctx: click.Context, kind: str, axis: str | None, out: Path,
                   config_path: Path | None, plant_path: Path | None, as_json: bool,
                   quiet: bool, verbose: int) -> None:
    """Run the firmware's identification experiment in co-simulation; write its log.

    The generated firmware (host port) runs its own experiment.c on one wheel of the
    nonlinear plant, free on the bench (friction, no gravity, no adhesion).  The log is what a
    robot would stream on its log UART: feed it to climbgen identify (docs/identify.md).
    """
    from sim import experiment_cli

    o = ctx.obj
    spec = load_spec(one_config(ctx, config_path), o["pole"], o["ts"], o["discretization"])
    plant_spec = config.load(plant_path, option="--plant") if plant_path is not None else None
    name = axis if axis is not None else spec.axes[0].name
    rows, seconds = experiment_cli.run(spec, kind, name, out, plant_spec)
    style = _style(ctx, as_json, quiet, verbose)
    if style["json"]:
        click.echo(json.dumps({"out": str(out), "kind": kind, "axis": name, "rows": rows,
                               "duration_s": seconds}, sort_keys=True))
    elif not style["quiet"]:
        click.echo(f"wrote {out}: {kind} experiment on axis {name}, {rows} rows ({seconds:g} s)")




@cli.command("emulate")
@click.option("--scenario", "scenarios", multiple=True, required=True,
              shell_complete=_complete_scenario,
              help="Scenario as for climbgen sim (case2, case3, 'all', or a scenario TOML file; "
                   "no fault injection); repeatable.")
@click.option("--out", type=click.Path(path_type=Path, file_okay=True), required=True,
              help="Directory for metrics.json, the PNG plots, the CSV traces and the UART "
                   "output.")
@click.option("--no-feedforward", is_flag=True,
              help="Feed the controller theta* itself instead of the flatness-shaped reference.")
@click.option("--config", "config_path", type=click.Path(path_type=Path), default=None,
              help="Robot description (TOML), as for generation.")
@click.option("--bootloader", is_flag=True,
              help="Start the board from the Uno's optiboot bootloader with its UART on a "
                   "pseudo-terminal and program the image with `make flash-avr AVR_PORT=<pty>` "
                   "(avrdude -c arduino) before it runs; needs avrdude and arduino-core-avr.")
@output_options
@click.pass_context
def emulate_cmd(ctx: click.Context, scenarios: tuple[str, ...], out: Path, no_feedforward: bool,
                config_path: Path | None, bootloader: bool, as_json: bool, quiet: bool,
                verbose: int) -> None:
    """Run the AVR image that is flashed on an emulated ATmega328P against the plant.

    The ELF that `make avr` builds (with the scenario's moves compiled in) runs on libsimavr at
    16 MHz with its real timers, interrupts and pins against the co-simulation's wheel model
    (docs/emulate.md).  Writes metrics.json (the co-simulation's metrics plus the real-time
    evidence: ticks, tick_overruns, tick_cycles_max/mean, encoder_edges_lost), <scenario>.png,
    <scenario>.csv and <scenario>.uart into --out.  With --bootloader the board is programmed
    the way a user programs an Uno first.
    """
    from sim.emulate import main as emulate_main

    o = ctx.obj
    spec = load_spec(one_config(ctx, config_path), o["pole"], o["ts"], o["discretization"])
    loaded = load_scenarios(scenarios, spec)
    style = _style(ctx, as_json, quiet, verbose)
    for line in emulate_main.emulate(loaded, spec, out, no_feedforward, bootloader):
        if not (style["json"] or style["quiet"]):
            click.echo(line)
    if style["json"]:
        from sim import report

        metrics = (report.read_metrics(out / "metrics.json") or {}).get("scenarios", {})
        click.echo(json.dumps({"out": str(out), "scenarios": {
            sc.name: metrics[sc.name] for sc in loaded if sc.name in metrics}}, sort_keys=True))


@cli.command("robust")
@click.option("--scenario", "scenario_name", required=True, shell_complete=_complete_scenario,
              help="Built-in scenario (e.g. case3) or a scenario TOML file: the moves every "
                   "robot runs and its nominal plant.")
@click.option("--config", "config_path", type=click.Path(path_type=Path), default=None,
              help="Robot description (TOML) of the design, as for generation.")
@click.option("--samples", type=click.IntRange(1, 1_000_000), required=True,
              help="Number of robots drawn.")
@click.option("--spread", default=None,
              help="Parameter spread, comma-separated: A=P%, B=P%, friction=P% (uniform in "
                   "nominal x [1-P/100, 1+P/100], per axis), payload=LO..HIkg, "
                   "inclination=LO..HI (degrees, uniform).  Default: "
                   "A=20%,B=30%,friction=50%,payload=0..1kg.")
@click.option("--faults", "faults_path", type=click.Path(path_type=Path), default=None,
              help="TOML file of [[faults]] tables (as in scenario files) injected into every "
                   "robot.")
@click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=0, show_default=True,
              help="Campaign seed: robot i draws from numpy default_rng([seed, i]).")
@click.option("--out", type=click.Path(path_type=Path, file_okay=True), required=True,
              help="Directory for robust.json, robots.csv, hist_*.png and worst/*.toml.")
@click.option("--scheduler", default=None,
              help="Address of a running dask.distributed scheduler (e.g. tcp://host:8786): "
                   "run the chunks there instead of on the local cores.")
@click.option("--workers", type=click.IntRange(1, 1024), default=None,
              help="Local processes (default: the number of CPUs).")
@click.option("--chunk", type=click.IntRange(1, 100_000), default=250, show_default=True,
              help="Robots per task (one batch co-simulation each).")
@output_options
@click.pass_context
def robust_cmd(ctx: click.Context, scenario_name: str, config_path: Path | None, samples: int,
               spread: str | None, faults_path: Path | None, seed: int, out: Path,
               scheduler: str | None, workers: int | None, chunk: int, as_json: bool,
               quiet: bool, verbose: int) -> None:
    """Monte Carlo campaign: the fixed design against SAMPLES drawn robots (batch co-simulation).

    Every robot runs the generated C against its own nonlinear plant with parameters drawn
    from --spread; robust.json gets per axis the p50/p95/p99/max of max_abs_error_rad,
    |final_error_rad|, max_abs_u and saturated_fraction, the fault trips and the worst robots,
    each replayable with climbgen sim --scenario OUT/worst/<robot>.toml.  Same seed, same
    results, locally or on a Dask cluster.
    """
    import os
    import shlex
    import time

    from sim import robust, robust_report, scenarios as scen

    from . import output

    o = ctx.obj
    cfg = one_config(ctx, config_path)
    spec = load_spec(cfg, o["pole"], o["ts"], o["discretization"])
    sp = robust.parse_spread(robust.DEFAULT_SPREAD if spread is None else spread)
    sc = scen.load(scenario_name)
    if faults_path is not None:
        sc = robust.load_faults(faults_path, sc)
    elif sc.encoder == "isr":
        raise ConfigError("--scenario", scenario_name, "needs ISR decoding, which the batch "
                          "co-simulation does not feed; use climbgen sim")
    names = [a.name for a in spec.axes]
    check_scenario(sc, spec)
    robust.check_spread(sp, spec, sc)
    output.check_dir(out)
    library = None
    if scheduler is None:                    # build once here for every local worker
        from sim import cosim
        library = str(cosim.firmware_for(spec, sc.feedforward))
    tasks = robust.chunks(samples, chunk, spread=sp, spec=spec, plant_spec=None, scenario=sc,
                          seed=seed, feedforward=sc.feedforward, library=library)
    style = _style(ctx, as_json, quiet, verbose)
    t0 = time.perf_counter()
    m = robust.execute(tasks, workers or os.cpu_count() or 1, scheduler,
                       robust.Progress(samples, quiet=style["quiet"] or style["json"]))
    wall = time.perf_counter() - t0
    stats = robust.statistics(m, names)
    worst_ids = sorted({i for ax in stats.values() for i in ax["worst"]})
    worst = {i: robust.draw(sp, spec, sc, seed, i) for i in worst_ids}
    cfg_flag = f" --config {shlex.quote(str(cfg))}" if cfg is not None else ""

    def replay(file: str) -> str:
        return (f"climbgen{cfg_flag} sim --scenario {shlex.quote(str(out / file))} "
                f"--out {shlex.quote(str(out / 'replay'))}")
    meta = {"scenario": sc.name, "samples": samples, "seed": seed, "spread": sp.describe(),
            "faults": [f.describe() for f in sc.faults], "feedforward": sc.feedforward,
            "design": {"source": spec.source,
                       "axes": {a.name: {"A": a.A, "B": a.B, "pole": a.pole}
                                for a in spec.axes}},
            "nominal_plant": robust.nominal(spec, sc),
            "final_error_rad": "statistics of its magnitude |final error|"}
    doc = robust_report.document(meta, stats, m, worst, names, replay)
    params = [robust.draw(sp, spec, sc, seed, i).params for i in range(samples)]
    robust_report.write(out, doc, m, params, worst, names,
                        f"{sc.name}: {samples} robots, " + ", ".join(
                            f"{k} {v}" for k, v in sp.describe().items()))
    ticks = samples * int(round((sc.duration_s + 1.0) / spec.ts_s))
    if style["json"]:
        click.echo(json.dumps({"out": str(out), "wall_s": wall, **doc}, sort_keys=True))
        return
    if style["quiet"]:
        return
    click.echo(robust_report.table(doc))
    click.echo(f"wrote {out}/robust.json, robots.csv, hist_*.png and worst/ "
               f"({samples} robots in {wall:.1f} s, {ticks / wall:.3g} robot-ticks/s)")
    if style["verbose"]:
        _list_files(out)


@cli.command("tune")
@click.option("--scenario", "scenario_name", required=True, shell_complete=_complete_scenario,
              help="Built-in scenario (e.g. case3) or a scenario TOML file, as for sim.")
@click.option("--config", "config_path", type=click.Path(path_type=Path), default=None,
              help="Robot description (TOML); default the paper's robot.")
@click.option("--max-u", type=float, default=0.9, show_default=True,
              help="Largest |u| (PWM fraction) an admissible pole may use on the scenario.")
@click.option("--max-noise", type=float, default=0.1, show_default=True,
              help="Largest u_noise_rms (PWM fraction) an admissible pole may cause.")
@click.option("--out", type=click.Path(path_type=Path, file_okay=True), required=True,
              help="Directory for tune.md, tune.json, robot-poles.toml and pareto.png.")
@output_options
@click.pass_context
def tune_cmd(ctx: click.Context, scenario_name: str, config_path: Path | None, max_u: float,
             max_noise: float, out: Path, as_json: bool, quiet: bool, verbose: int) -> None:
    """Find the fastest pole per axis that keeps the command and its noise within limits.

    Sweeps the pole (-20 ... -110 rad/s on all axes, then two refining rounds per axis, then
    the chosen poles together), co-simulating the generated firmware on the scenario; admissible: max |u| <= --max-u, u_noise_rms <= --max-noise and
    margins above the warning limits (phase margin 30 deg, modulus margin 0.4, stable for
    A x [0.7, 1.5]).  Writes a table, a Pareto plot and a robot.toml snippet.
    """
    import math

    from sim import scenarios as scen, tune

    from . import output

    o = ctx.obj
    spec = load_spec(one_config(ctx, config_path), None, o["ts"], o["discretization"])
    for name, value in (("--max-u", max_u), ("--max-noise", max_noise)):
        if not (math.isfinite(value) and 0.0 < value <= (1.0 if name == "--max-u" else 10.0)):
            raise ConfigError(name, value, "must be > 0 and <= "
                              + ("1 (the command's range)" if name == "--max-u" else "10"),
                              "command line")
    sc = scen.load(scenario_name)
    check_scenario(sc, spec)
    output.check_dir(out)
    lim = tune.Limits(max_u=max_u, max_noise=max_noise)
    style = _style(ctx, as_json, quiet, verbose)
    from .progress import Progress

    bar = Progress(tune.max_runs(spec.ts_s), "tune", "runs (at most)",
                   quiet=style["quiet"] or style["json"])
    res = tune.tune(spec, sc, lim, out / "work", progress=bar)
    bar.close()
    tune.write(out, spec, sc, lim, res)
    if style["json"]:
        click.echo(json.dumps({"out": str(out), **tune.result_json(spec, sc, lim, res)},
                              sort_keys=True))
        return
    if style["quiet"]:
        return
    click.echo(tune.table(res, lim), nl=False)
    click.echo(f"chosen poles (rad/s): {tune.fmt_chosen(res)}; {res.runs} runs; wrote "
               f"{out}/tune.md, tune.json, robot-poles.toml, pareto.png")
    if style["verbose"]:
        _list_files(out)

cli.add_command(identify)


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI and turn every expected failure into one line and an exit code."""
    try:
        cli.main(args=argv, prog_name="climbgen", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return int(exc.exit_code or 0)
    except (click.Abort, KeyboardInterrupt):  # Ctrl-C: every file written so far is complete
        click.echo("climbgen: interrupted", err=True)
        return 130
    except click.UsageError as exc:
        click.echo(f"climbgen: error: {exc.format_message()}", err=True)
        return EXIT_BAD_INPUT
    except (ConfigError, FixedPointError, IdentifyError) as exc:
        click.echo(f"climbgen: error: {exc}", err=True)
        return EXIT_BAD_INPUT
    except OutputError as exc:
        click.echo(f"climbgen: error: {exc}", err=True)
        return EXIT_OUTPUT
    except OSError as exc:  # an output the checks could not foresee (a disk that fills up)
        where = f"{exc.filename}: " if exc.filename else ""
        click.echo(f"climbgen: error: {where}{exc.strerror or exc}", err=True)
        return EXIT_OUTPUT
    return 0


if __name__ == "__main__":
    sys.exit(main())
