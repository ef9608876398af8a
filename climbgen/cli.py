"""The ``climbgen`` command: ``climbgen --pole -50 --out firmware/`` generates; subcommands do
the rest (sim, experiment, emulate, robust, tune, identify: climbgen.sim_commands and
climbgen.identify; pil, cost, sizes, table-variant, bench, longrun, arduino-build, build-check,
fuzz: climbgen.tools).

The application layer (docs/architecture.md): the one place that knows the generator
(codegen), the simulator and the targets (sim).  Every bad input ends in one line on stderr,
``climbgen: error: <field> = <value>: <limit>``, a non-zero exit status and no output written.
The simulator's modules are imported inside the functions that use them, for start-up speed
only: generation imports none of them (``make bench BENCH=generate``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from climbgen.codegen import (__version__, arduino_library, config, config_keys, cost_model,
                              output, render)
from climbgen.codegen.config import ConfigError
from climbgen.codegen.fixedpoint import FixedPointError
from climbgen.codegen.identify import IdentifyError
from climbgen.codegen.output import OutputError
from climbgen.codegen.progress import Progress

from . import sim_commands, tools
from .common import (EXIT_BAD_INPUT, EXIT_OUTPUT, ToolError, load_spec, output_options,
                     warn_margins)
from .identify import identify

__all__ = ["EXIT_BAD_INPUT", "EXIT_OUTPUT", "cli", "generate", "main", "measure",
           "warn_margins"]


def _keys_help() -> str:
    lines = config_keys.help_lines
    rows = ["\b", "robot.toml keys (unit; default; range):", *lines(config.TOP_KEYS, 2)]
    rows.append("  [axes.<name>]          one table per axis (1 to 8), names "
                f"{config.AXIS_NAME_PATTERN}")
    rows += lines(config.AXIS_KEYS, 4)
    rows.append("  [experiment]           the firmware's identification experiments "
                "(docs/identify.md)")
    rows += lines(config.EXPERIMENT_KEYS, 4)
    rows.append("  [stm32.<family>]       the Cortex-M port's timers and pins, family G0 | F1 | F4 "
                "(ports/cortex-m/README.md)")
    rows += lines(config_keys.STM32_KEYS, 4)
    rows.append("  [stm32.<family>.axes.<name>]")
    rows += lines(config_keys.STM32_AXIS_KEYS, 4)
    rows.append("Without --config: the paper's robot, axes left (A=159, B=11) and right "
                "(A=260, B=13), 1200 counts/rev.")
    return "\n".join(rows)



def _demote(markdown: str) -> str:
    """Push every heading of a measured report one level down, below REPORT.md's sections."""
    return "\n".join("##" + line if line.startswith("#") else line
                     for line in markdown.splitlines()) + "\n"


def measure(files: dict[str, str], quiet: bool = True) -> dict[str, str]:
    """Build the rendered tree with the cross toolchains and measure it (sizes, cycles).

    Returns markdown sections for REPORT.md: flash and RAM per module and per port
    (climbgen.sim.bench_sizes) and exact cycles / executed instructions per call
    (climbgen.sim.pil.cost).
    """
    import tempfile

    from climbgen.sim import bench_sizes
    from climbgen.sim.pil import cost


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
    from climbgen.sim.pil import cost, targets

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
    write the Arduino library (climbgen.codegen.arduino_library) as a directory / a zip; ``out``
    None: only those.  Everything is checked and rendered before the first file is written
    (climbgen.codegen.output).
    """
    from climbgen.codegen import pipeline  # numpy: lazy, for start-up speed

    data = pipeline.build(spec)
    check_required_ports(data, required_ports)
    check_arduino_paths(data, out, arduino, arduino_zip)
    for left_out in data["firmware"]["left_out"]:
        click.echo(f"climbgen: warning: {left_out['message']}", err=True)
    if plots:
        from climbgen.codegen import loop_plots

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



for _command in (*sim_commands.COMMANDS, identify, *tools.COMMANDS):
    cli.add_command(_command)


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
    except (OutputError, ToolError) as exc:
        click.echo(f"climbgen: error: {exc}", err=True)
        return EXIT_OUTPUT
    except OSError as exc:  # an output the checks could not foresee (a disk that fills up)
        where = f"{exc.filename}: " if exc.filename else ""
        click.echo(f"climbgen: error: {where}{exc.strerror or exc}", err=True)
        return EXIT_OUTPUT
    return 0


if __name__ == "__main__":
    sys.exit(main())
