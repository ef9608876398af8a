"""The simulator's commands: ``climbgen sim``, ``experiment``, ``emulate``, ``robust``, ``tune``.

Each loads and checks its inputs (climbgen.common) and then calls the simulator (sim/); the
simulator's modules are imported inside each command for start-up speed only (generation
imports none of them).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

from climbgen.codegen import config, config_keys, output
from climbgen.codegen.progress import Progress
from climbgen.codegen.config import ConfigError

from .common import (bar_shown, check_scenario, complete_scenario, list_files, load_scenarios,
                     load_spec, one_config, output_options, output_style, progress)


def _scenario_keys_help() -> str:
    """The scenario file's keys, from the key table (codegen/config_keys.py)."""
    texts, lines = config_keys.SCENARIO_KEYS, config_keys.help_lines
    return "\n".join(["\b", "scenario file keys (unit; default; range; README \"Co-simulation\"):",
                      *lines(texts["scenario"], 2), "  [plant]", *lines(texts["plant"], 4),
                      "  [plant.axes.<name>]", *lines(texts["plant_axis"], 4),
                      "  [[moves]]              in order", *lines(texts["move"], 4),
                      "  [[faults]]             own keys per kind: " + "; ".join(
                          f"{kind} {', '.join(own) or '-'}"
                          for kind, own in config_keys.FAULT_KIND_KEYS.items()),
                      *lines(texts["fault"], 4)])


@click.command("sim", epilog=_scenario_keys_help())
@click.option("--scenario", "scenarios", multiple=True, required=True,
              shell_complete=complete_scenario,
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

    from climbgen.sim import cosim, report

    o = ctx.obj
    spec = load_spec(one_config(ctx, config_path), o["pole"], o["ts"], o["discretization"])
    plant_spec = None
    if plant_path is not None:
        plant_spec = config.load(plant_path, option="--plant")
        cosim.check_plant(spec, plant_spec)
    loaded = load_scenarios(scenarios, spec, plant_spec)
    output.check_dir(out)
    report.read_metrics(out / "metrics.json")     # refuse a metrics.json that is not ours
    from climbgen.sim import buildcache

    work = buildcache.default_dir()           # each distinct design is built once
    rpc = {a.name: 2 * math.pi / a.counts_per_rev for a in spec.axes}
    style = output_style(ctx, as_json, quiet, verbose)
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
    from climbgen.sim import cosim, report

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


@click.command("experiment")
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
    from climbgen.sim import experiment_cli

    o = ctx.obj
    spec = load_spec(one_config(ctx, config_path), o["pole"], o["ts"], o["discretization"])
    plant_spec = config.load(plant_path, option="--plant") if plant_path is not None else None
    name = axis if axis is not None else spec.axes[0].name
    rows, seconds = experiment_cli.run(spec, kind, name, out, plant_spec)
    style = output_style(ctx, as_json, quiet, verbose)
    if style["json"]:
        click.echo(json.dumps({"out": str(out), "kind": kind, "axis": name, "rows": rows,
                               "duration_s": seconds}, sort_keys=True))
    elif not style["quiet"]:
        click.echo(f"wrote {out}: {kind} experiment on axis {name}, {rows} rows ({seconds:g} s)")




@click.command("emulate")
@click.option("--scenario", "scenarios", multiple=True, required=True,
              shell_complete=complete_scenario,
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
    from climbgen.sim.emulate import main as emulate_main

    o = ctx.obj
    spec = load_spec(one_config(ctx, config_path), o["pole"], o["ts"], o["discretization"])
    loaded = load_scenarios(scenarios, spec)
    style = output_style(ctx, as_json, quiet, verbose)
    for line in emulate_main.emulate(loaded, spec, out, no_feedforward, bootloader):
        if not (style["json"] or style["quiet"]):
            click.echo(line)
    if style["json"]:
        from climbgen.sim import report

        metrics = (report.read_metrics(out / "metrics.json") or {}).get("scenarios", {})
        click.echo(json.dumps({"out": str(out), "scenarios": {
            sc.name: metrics[sc.name] for sc in loaded if sc.name in metrics}}, sort_keys=True))


@click.command("robust")
@click.option("--scenario", "scenario_name", required=True, shell_complete=complete_scenario,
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

    from climbgen.sim import robust, robust_report, scenarios as scen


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
        from climbgen.sim import cosim
        library = str(cosim.firmware_for(spec, sc.feedforward))
    tasks = robust.chunks(samples, chunk, spread=sp, spec=spec, plant_spec=None, scenario=sc,
                          seed=seed, feedforward=sc.feedforward, library=library)
    style = output_style(ctx, as_json, quiet, verbose)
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
        list_files(out)


@click.command("tune")
@click.option("--scenario", "scenario_name", required=True, shell_complete=complete_scenario,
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

    from climbgen.sim import scenarios as scen, tune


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
    style = output_style(ctx, as_json, quiet, verbose)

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
        list_files(out)


#: Added to the ``climbgen`` group by climbgen.cli, in this order.
COMMANDS = (sim_cmd, experiment_cmd, emulate_cmd, robust_cmd, tune_cmd)
