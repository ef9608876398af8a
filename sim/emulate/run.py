"""Run one scenario on the emulated board and turn the runner's output into the co-simulation's
trace, metrics and plots, plus the real-time evidence.

Nothing here is in the loop: Python writes the scenario table and the plant constants, the C
runner emulates the whole run, Python reads its trace afterwards.  The timeline is the
co-simulation's: the firmware holds still for ``cosim.PREROLL_S`` (its integrators take up
gravity), the positions after that are the origin, sample k is the firmware state after tick
k and the wheel angle at the end of that tick's period (the next tick interrupt).
"""

from __future__ import annotations

import math
import resource
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from climbgen.codegen import config

from .. import cosim
from ..metrics import metrics as tracking_metrics
from ..scenarios import Scenario
from ..trace import AxisTrace, Trace
from . import build, flash

#: the wheel model is integrated at least this many steps per ms (and per PWM period >= 1)
MIN_STEPS_PER_MS = 20
#: emulated cycles allowed per scheduled tick before the run is cut short (a tick that overruns
#: stretches the firmware's timeline; a hung image must not run forever)
SLACK = 4


@dataclass
class Burst:
    """Extra encoder edges for the lost-edge test: ``n`` counts up on axis ``axis`` (index),
    ``spacing_cycles`` apart, from ``at_s`` s after reset."""

    axis: int
    at_s: float
    n: int
    spacing_cycles: int


@dataclass
class Result:
    """One emulated scenario."""

    trace: Trace
    metrics: dict[str, dict]
    evidence: dict[str, float | int | bool | str]
    uart: bytes = b""
    files: dict[str, Path] = field(default_factory=dict)


def _avr(data: dict) -> tuple[int, int, int]:
    """(F_CPU Hz, PWM period cycles, tick period cycles) of the design's AVR port."""
    p = data["firmware"]["ports"]["avr"]
    top = int(data["pwm_top"])
    return (int(p["f_cpu_hz"]), int(p["pwm"]["prescaler"]) * (top + 1),
            int(p["tick"]["prescaler"]) * (int(p["tick"]["ocr"]) + 1))


def params_text(spec: config.RobotSpec, scenario: Scenario, data: dict, rows: int,
                max_cycles: int) -> str:
    """The runner's PARAMS file: clock, periods, pins and each axis' plant constants."""
    hz, pwm, tick = _avr(data)
    plant = cosim.make_plant(spec, scenario)
    substeps = max(1, math.ceil(MIN_STEPS_PER_MS * pwm / (hz * 1e-3)))
    lines = [f"hz {hz}", f"max_cycles {max_cycles}", f"rows {rows}", f"pwm_cycles {pwm}",
             f"tick_cycles {tick}", f"substeps {substeps}",
             f"stick_velocity {plant.stick_velocity!r}"]
    for i, pin in enumerate(data["firmware"]["ports"]["avr"]["pins"]):
        lines.append(f"pins {i} {pin['enc_a_bit']} {pin['enc_b_bit']} {pin['in1_bit']} "
                     f"{pin['in2_bit']} {pin['oc']}")
    for ax in spec.axes:
        c = plant.integrator_constants(ax.name)
        lines.append("axis " + " ".join(repr(float(c[k])) for k in
                                        ("cu", "g", "kin", "dS", "stat", "ivs", "cut", "b_on",
                                         "b_off", "cnt_k")) + f" {int(c['cnt_off'])}")
    return "\n".join(lines) + "\n"


def _report(path: Path) -> dict[str, float]:
    out: dict[str, float] = {}
    for line in path.read_text().splitlines():
        k, v = line.split()
        out[k] = float(v)
    return out


def check(scenario: Scenario, spec: config.RobotSpec) -> None:
    """ConfigError for what the emulated board cannot run."""
    if len(spec.axes) > 2:
        raise config.ConfigError("axes", len(spec.axes), "the AVR port drives at most 2 axes")
    if scenario.faults:
        raise config.ConfigError("faults", scenario.faults[0].kind, "fault injection is not "
                                 "emulated (docs/emulate.md): use climbgen sim",
                                 scenario.description)
    build.moves_table(scenario, spec)


def run(scenario: Scenario, spec: config.RobotSpec, workdir: Path,
        feedforward: bool | None = None, burst: Burst | None = None,
        duration_s: float | None = None, preroll_s: float = cosim.PREROLL_S,
        bootloader: Path | None = None) -> Result:
    """Emulate ``scenario`` (its first ``duration_s`` s if given) on the design ``spec``.

    ``preroll_s``: the hold before t = 0 (default the co-simulation's; only a test of the
    real-time evidence alone shortens it).  ``bootloader``: start the board from this
    bootloader (Intel HEX) with an erased application area and USART0 on a pseudo-terminal,
    program the image with the generated Makefile's ``make flash-avr AVR_PORT=<pty>`` (avrdude
    -c arduino), then run what was flashed (sim/emulate/flash.py)."""
    from climbgen.codegen import pipeline

    check(scenario, spec)
    ff = scenario.feedforward if feedforward is None else feedforward
    data = pipeline.build(replace(spec, feedforward=ff))
    tree, key = build.tree_for(data, workdir)
    ts = spec.ts_s
    preroll = max(1, int(round(preroll_s / ts)))
    n_ticks = int(round((scenario.duration_s if duration_s is None else duration_s) / ts))
    run_dir = workdir / f"emulate-{key}-{scenario.name}"
    run_dir.mkdir(parents=True, exist_ok=True)
    header = run_dir / "climbgen_scenario.h"
    text = build.scenario_header(scenario, spec, preroll)
    elf = run_dir / "build" / "avr" / "climbgen.elf"
    if not (elf.is_file() and header.is_file() and header.read_text() == text):
        header.write_text(text)
        elf = build.build_image(tree, run_dir, run_dir / "build")
    exe = build.build_runner(tree, workdir / f"build-{key}" / "climbgen_emulate")
    hz, _, tick = _avr(data)
    rows = preroll + n_ticks
    params = run_dir / "params.txt"
    params.write_text(params_text(spec, scenario, data, rows,
                                  SLACK * (rows + 10) * tick))
    trace_path, uart, report = run_dir / "trace.txt", run_dir / "uart.bin", run_dir / "report.txt"
    cmd = [str(exe), "-p", str(params), "-o", str(trace_path), "-u", str(uart), "-r",
           str(report)]
    if burst is not None:
        cmd += ["-b", f"{burst.axis}:{int(burst.at_s * hz)}:{burst.n}:{burst.spacing_cycles}"]
    flashed = ""
    if bootloader is not None:
        pty_file = run_dir / "pty.txt"
        pty_file.unlink(missing_ok=True)
        cmd += ["-B", str(bootloader), "-P", str(pty_file)]
    t0, cpu0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime
    log = run_dir / "runner.log"
    with open(log, "w", encoding="utf-8") as fh, \
            build.subprocess.Popen([*cmd, str(elf)], stdout=fh, stderr=fh) as proc:
        if bootloader is not None:
            flashed = flash.program(tree, run_dir, pty_file, proc)
        proc.wait()
    err = log.read_text(errors="replace")[-3000:]
    wall = time.perf_counter() - t0
    cpu = resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime - cpu0
    if proc.returncode != 0:
        raise build.EmulateError(f"the emulation of {scenario.name} failed "
                                 f"(status {proc.returncode}):\n{err}")
    ev = _report(report)
    trace = _trace(scenario, spec, trace_path, preroll, n_ticks)
    rpc = {a.name: 2 * math.pi / a.counts_per_rev for a in spec.axes}
    m = tracking_metrics(trace, rpc)
    evidence = _evidence(ev, spec, hz, wall, cpu, len(trace.t_s) == n_ticks)
    if bootloader is not None:
        evidence.update(flashed_by="make flash-avr (avrdude -c arduino) through the bootloader",
                        flash_matches_elf=bool(ev["flash_matches_elf"]),
                        app_started=bool(ev["app_started"]),
                        avrdude_verified="bytes of flash verified" in flashed)
    return Result(trace, m, evidence, uart.read_bytes() if uart.is_file() else b"",
                  {"elf": elf, "hex": elf.with_suffix(".hex"), "trace": trace_path})


def _evidence(ev: dict[str, float], spec: config.RobotSpec, hz: int, wall: float, cpu: float,
              complete: bool) -> dict[str, float | int | bool | str]:
    """The issue's real-time keys (ticks, overruns, tick cycles, lost edges) and details."""
    n = len(spec.axes)
    out: dict[str, float | int | bool | str] = {
        "ticks": int(ev["ticks"]),
        "tick_overruns": int(ev["ticks_late"] + ev["ticks_lost"]),
        "ticks_late": int(ev["ticks_late"]),
        "ticks_lost": int(ev["ticks_lost"]),
        "ticks_run": int(ev["ticks_run"]),
        "tick_cycles_max": int(ev["tick_cycles_max"]),
        "tick_cycles_mean": round(ev["tick_cycles_mean"], 1),
        "tick_latency_cycles_max": int(ev["tick_latency_max"]),
        "encoder_edges": int(sum(ev[f"edges{i}"] for i in range(n))),
        "encoder_edges_lost": int(sum(ev[f"edges_lost{i}"] for i in range(n))),
        "emulated_cycles": int(ev["cycles"]),
        "emulated_s": round(ev["cycles"] / hz, 6),
        "wall_s": round(wall, 3),
        "emulate_mhz": round(ev["cycles"] / wall / 1e6, 2) if wall > 0 else 0.0,
        "runner_cpu_s": round(cpu, 3),
        "complete": complete,
    }
    if "firmware_overruns" in ev:
        out["firmware_overruns"] = int(ev["firmware_overruns"])
    return out


def _trace(scenario: Scenario, spec: config.RobotSpec, trace_path: Path, preroll: int,
           n_ticks: int) -> Trace:
    """The runner's rows from the first scenario tick on, in the co-simulation's Trace."""
    rows = np.loadtxt(trace_path, skiprows=1, ndmin=2)
    theta = np.loadtxt(str(trace_path) + ".theta", ndmin=2)
    names = [a.name for a in spec.axes]
    ts = spec.ts_s
    trace = Trace(axes={n: AxisTrace() for n in names})
    if rows.shape[0] <= preroll:
        return trace
    origin_row = rows[preroll - 1]            # after tick P-1: the origin
    first = rows[preroll]                     # tick P: t = 0
    isr0 = int(first[1])                      # tick ISR entries before tick P started
    start_angle = {n: theta[isr0 - 1, i] for i, n in enumerate(names)}
    timeline = {n: cosim._targets(scenario.moves_for(n), ts) for n in names}
    for row in rows[preroll:preroll + n_ticks]:
        isr = int(row[1])
        if isr >= theta.shape[0]:
            break                              # the period of the last tick did not end
        k = isr - isr0
        trace.t_s.append(k * ts)
        for i, n in enumerate(names):
            ax = spec.axes[i]
            kc = ax.counts_per_rev / (2 * math.pi)
            pos, ref, des, cmd, fault, encerr, u = row[3 + 7 * i:10 + 7 * i]
            origin = int(origin_row[3 + 7 * i])
            a = trace.axes[n]
            a.desired_rad.append((des / 16.0 + 0.5) / kc - start_angle[n])
            a.reference_rad.append((ref / 16.0 + 0.5) / kc - start_angle[n])
            a.angle_rad.append(float(theta[isr, i]) - start_angle[n])
            a.counts.append(int(pos) - origin)
            a.u.append(float(u))
            a.targets_rad.append(timeline[n](k))
            a.desired_q4.append(int(des) - 16 * origin)
            a.cmd_q14.append(int(cmd))
            a.fault.append(int(fault))
            a.enc_errors.append(int(encerr))
    return trace
