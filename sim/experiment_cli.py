"""``climbgen experiment``: the firmware's own identification experiment, co-simulated.

The design's firmware (robot.toml via --config, else the paper robot) is generated and built
with its host port; ``exp_tick()`` runs once per Ts against one wheel of the nonlinear plant on
the bench (wheel free: friction on, no gravity, no magnetic adhesion), whose A and B are the
design's or those of ``--plant``.  The CSV the firmware writes through ``hal_log_write()`` is
saved byte for byte: exactly what the robot sends on its log UART, ready for
``climbgen identify``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from climbgen.codegen import config, output
from climbgen.codegen.config import ConfigError
from climbgen.codegen.output import OutputError

from . import experiment, params
from .cosim import firmware_for
from .harness import HostFirmware
from .plant import Disturbances, Plant


def bench_plant(spec: config.RobotSpec, axis: config.AxisSpec) -> Plant:
    """One free wheel on the bench whose undisturbed reduced model is (A, B) of ``axis``."""
    p = params.for_reduced_model(axis.A, axis.B)
    p = replace(p, encoder_cpr_motor=axis.counts_per_rev / p.gear_ratio)
    return Plant({axis.name: p}, params.RobotParams(), ts=spec.ts_s,
                 disturbances=Disturbances(friction=True, gravity=False, adhesion=False))


def plant_axis(spec: config.RobotSpec, plant_spec: config.RobotSpec | None,
               name: str) -> config.AxisSpec:
    """The true wheel: ``name`` of --plant (same counts_per_rev as the design), else the
    design's own."""
    if plant_spec is None:
        return next(a for a in spec.axes if a.name == name)
    true = {a.name: a for a in plant_spec.axes}
    if name not in true:
        raise ConfigError("--plant", plant_spec.source,
                          f"has no axis {name!r} (has {', '.join(true)})")
    want = next(a for a in spec.axes if a.name == name).counts_per_rev
    if true[name].counts_per_rev != want:
        raise ConfigError("--plant", true[name].counts_per_rev,
                          f"counts_per_rev of axis {name} differs from the design's {want}")
    return true[name]


def run(spec: config.RobotSpec, kind: str, axis: str, out: Path,
        plant_spec: config.RobotSpec | None = None) -> tuple[int, float]:
    """Run experiment ``kind`` on ``axis``, write its log to ``out`` (atomically).

    Returns (data rows, duration in s).  Raises ConfigError (bad axis/plant) or OutputError.
    """
    names = [a.name for a in spec.axes]
    if axis not in names:
        raise ConfigError("--axis", axis, f"not an axis of the robot ({', '.join(names)})")
    if out.is_dir():
        raise OutputError(f"--out {out}: is a directory (give the CSV file to write)")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"--out {out}: directory {parent} does not exist")
    true = plant_axis(spec, plant_spec, axis)
    fw = HostFirmware(firmware_for(spec, spec.feedforward))     # built once, in the cache
    text = experiment.run(fw, bench_plant(spec, true), axis, names.index(axis), kind,
                          experiment.BenchNoise(phase=0.5))
    output.write_files({out: text}, "--out")          # staged beside it, then renamed
    rows = [r for r in text.splitlines()[1:] if r.strip()]
    return len(rows), len(rows) * spec.ts_s
