"""``climbgen emulate``: run scenarios on the emulated board and write what ``climbgen sim``
writes (metrics.json, the paper-layout PNG, the CSV trace) plus the real-time evidence and the
UART output (<name>.uart)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

from climbgen.codegen import config, output
from climbgen.codegen.output import OutputError

from .. import report
from ..scenarios import Scenario
from . import build, flash, run

#: the real-time evidence printed after each scenario's metrics table
SHOWN = ("ticks", "tick_overruns", "tick_cycles_max", "tick_cycles_mean", "encoder_edges_lost",
         "emulate_mhz", "wall_s")


def emulate(scenarios: list[Scenario], spec: config.RobotSpec, out: Path,
            no_feedforward: bool = False, bootloader: bool = False) -> Iterator[str]:
    """Emulate each scenario into ``out``; yields the lines to print.  ``bootloader``: program
    each image through the Uno's bootloader first (sim/emulate/flash.py); OutputError unless
    the flash then equals the image and the application started."""
    missing = build.missing_tools() + (flash.missing_tools() if bootloader else [])
    if missing:
        raise OutputError("emulate: missing tools: " + ", ".join(missing)
                          + " (make toolchains installs them)")
    for sc in scenarios:
        run.check(sc, spec)
    output.check_dir(out)
    report.read_metrics(out / "metrics.json")     # refuse a metrics.json that is not ours
    rpc = {a.name: 2 * math.pi / a.counts_per_rev for a in spec.axes}
    boot = flash.optiboot(out / "work" / "optiboot") if bootloader else None
    for sc in scenarios:
        ff = sc.feedforward and not no_feedforward
        res = run.run(sc, spec, out / "work", feedforward=ff, bootloader=boot)
        ev = res.evidence
        if boot is not None and not (ev["flash_matches_elf"] and ev["app_started"]
                                     and ev["avrdude_verified"]):
            raise OutputError(f"emulate --bootloader: {sc.name}: after make flash-avr "
                              f"avrdude_verified = {ev['avrdude_verified']}, flash_matches_elf = "
                              f"{ev['flash_matches_elf']}, app_started = {ev['app_started']}: "
                              "all must be true")
        meta = {"feedforward": ff, "ts": spec.ts_s, "duration_s": sc.duration_s,
                "target": "atmega328p@16MHz (simavr), climbgen.elf of make avr", **res.evidence}
        output.write_files({out / f"{sc.name}.uart": res.uart})
        report.write(out, sc, res.trace, res.metrics, meta, title_suffix=" (emulated ATmega328P)")
        yield report.table(sc.name + " (emulated)" + ("" if ff else " (no feedforward)"),
                           res.metrics, rpc)
        yield "  " + "  ".join(f"{k} {res.evidence[k]}" for k in SHOWN)
        if boot is not None:
            yield (f"  programmed through optiboot ({boot.name}) by make flash-avr on a "
                   "pseudo-terminal: avrdude verified the flash, the flash equals the ELF, the "
                   "application started")
        if not res.evidence["complete"]:
            yield (f"  the firmware ran {res.evidence['ticks_run']} ticks of the "
                   f"{int(round(sc.duration_s / spec.ts_s))} + preroll asked for in the time "
                   "allowed: the trace is short")
    yield f"wrote {out}/metrics.json and the plots and traces of {len(scenarios)} scenario(s)"
