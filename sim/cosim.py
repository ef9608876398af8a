"""Co-simulation: the generated firmware (host port) against the nonlinear plant, tick by tick.

``run(scenario, spec, workdir)`` generates the firmware for ``spec`` (feedforward as the
scenario asks), builds it with its own Makefile, loads it and runs it against
:class:`sim.plant.Plant`.  Before t = 0 the robot holds its position for ``PREROLL_S`` so that
the integrator has taken up gravity, as on a robot that was standing on the wall; only t >= 0
is recorded.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import replace
from pathlib import Path

from codegen import config, output, pipeline, render

from . import params as plant_params
from .harness import HostFirmware, build_host
from .metrics import metrics
from .plant import BridgeInput, Disturbances, Plant
from .scenarios import Scenario
from .trace import AxisTrace, Trace

PREROLL_S = 1.0


def firmware_for(spec: config.RobotSpec, feedforward: bool, workdir: Path) -> Path:
    """Generate and build the firmware; cached by the design data's hash. Returns the .so."""
    spec = replace(spec, feedforward=feedforward)
    data = pipeline.build(spec)
    key = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:12]
    fw = workdir / f"firmware-{key}"
    lib = workdir / f"build-{key}" / "host" / "libclimbgen.so"
    if not lib.exists():
        output.write_tree(fw, render.render(data), force=True)
        build_host(fw, workdir / f"build-{key}")
    return lib


def make_plant(spec: config.RobotSpec, scenario: Scenario) -> Plant:
    """The nonlinear plant whose undisturbed reduced model is each axis' (A, B)."""
    base = plant_params.RobotParams()
    axes = {ax.name: replace(plant_params.for_reduced_model(ax.A, ax.B, base),
                             encoder_cpr_motor=ax.counts_per_rev / 18.75)
            for ax in spec.axes}
    setup = scenario.plant
    robot = replace(base, inclination=math.radians(setup.inclination_deg),
                    heading=math.radians(setup.heading_deg), mass=base.mass + setup.payload_kg)
    dist = Disturbances() if setup.disturbances else False
    return Plant(axes, robot, ts=spec.ts_s, disturbances=dist)


def check_plant(spec: config.RobotSpec, plant_spec: config.RobotSpec) -> None:
    """The plant robot must have the design's axes, in order, with the same encoders."""
    want = [(a.name, a.counts_per_rev) for a in spec.axes]
    have = [(a.name, a.counts_per_rev) for a in plant_spec.axes]
    if want != have:
        raise config.ConfigError("--plant", plant_spec.source, f"axes and counts_per_rev "
                                 f"{have} differ from the design's {want}")


def bridge(out, pwm_top: int, invert: bool) -> BridgeInput:
    """The plant's view of the pins."""
    return BridgeInput(duty=out.compare / pwm_top, in1=bool(out.in1), in2=bool(out.in2),
                       enable=bool(out.enable))


def applied_u(b: BridgeInput) -> float:
    """Signed average duty the bridge applies (0 for brake or coast)."""
    if not b.enable or b.in1 == b.in2:
        return 0.0
    return b.duty if b.in1 else -b.duty


def run(scenario: Scenario, spec: config.RobotSpec, workdir: Path,
        feedforward: bool | None = None,
        plant_spec: config.RobotSpec | None = None) -> tuple[Trace, dict]:
    """Run one scenario; returns the trace and the metrics.

    ``plant_spec`` (default ``spec``): the robot whose A and B the plant has, e.g. the true
    parameters while ``spec`` holds identified ones; same axes and counts_per_rev as ``spec``.
    """
    ff = scenario.feedforward if feedforward is None else feedforward
    fw = HostFirmware(firmware_for(spec, ff, workdir))
    if plant_spec is not None:
        check_plant(spec, plant_spec)
    plant = make_plant(spec if plant_spec is None else plant_spec, scenario)
    names = [ax.name for ax in spec.axes]
    kc = {ax.name: ax.counts_per_rev / (2 * math.pi) for ax in spec.axes}
    ts = spec.ts_s
    fw.start([plant.counter16(n) for n in names])

    def step() -> list[BridgeInput]:
        outs = fw.tick([plant.counter16(n) for n in names])
        drive = {n: bridge(o, fw.pwm_top, False) for n, o in zip(names, outs)}
        plant.step(drive)
        return [drive[n] for n in names]

    for _ in range(int(round(PREROLL_S / ts))):
        step()
    start_angle = {n: plant.angle(n) for n in names}
    origin = {i: fw.internals(i)[0] for i in range(len(names))}
    pending = {i: list(scenario.moves_for(n)) for i, n in enumerate(names)}
    timeline = {n: _targets(scenario.moves_for(n), ts) for n in names}
    trace = Trace(axes={n: AxisTrace() for n in names})
    n_ticks = int(round(scenario.duration_s / ts))
    for k in range(n_ticks):
        for i in range(len(names)):
            while pending[i]:
                m = pending[i][0]
                target = origin[i] + int(round(m.target_rad * kc[names[i]]))
                if not fw.move(i, target, max(1, int(round(m.duration_s / ts))),
                               int(round(m.dwell_s / ts))):
                    break
                pending[i].pop(0)
        drive = step()
        trace.t_s.append(k * ts)
        for i, n in enumerate(names):
            pos, ref_q4, des_q4, _cmd = fw.internals(i)
            a = trace.axes[n]
            # count c means an angle in [c, c+1): theta* is the middle of its count interval
            a.desired_rad.append((des_q4 / 16.0 + 0.5) / kc[n] - start_angle[n])
            a.reference_rad.append((ref_q4 / 16.0 + 0.5) / kc[n] - start_angle[n])
            a.angle_rad.append(plant.angle(n) - start_angle[n])
            a.counts.append(pos - origin[i])
            a.u.append(applied_u(drive[i]))
            a.targets_rad.append(timeline[n](k))
    return trace, metrics(trace, {n: 1.0 / kc[n] for n in names})


def _targets(moves, ts: float):
    """Function tick -> target (rad) of the move in progress (for overshoot per move)."""
    edges: list[tuple[int, float]] = []
    t = 0
    for m in moves:
        edges.append((t, m.target_rad))
        t += max(1, int(round(m.duration_s / ts))) + int(round(m.dwell_s / ts))

    def at(k: int) -> float:
        value = 0.0
        for start, target in edges:
            if k >= start:
                value = target
        return value
    return at
