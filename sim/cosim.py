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
from .plant import GRAY, BridgeInput, Disturbances, Plant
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
    """The nonlinear plant whose undisturbed reduced model is each axis' (A, B).

    The scenario may override the plant's truth per axis (A, B, static and Coulomb friction in
    PWM units), so that a design can be tried against a plant it was not designed for.
    """
    base = plant_params.RobotParams()
    axes = {}
    for ax in spec.axes:
        o = scenario.plant.overrides_for(ax.name)
        friction = {k: o[k] for k in ("static_duty", "coulomb_duty") if k in o}
        try:
            p = plant_params.for_reduced_model(o.get("A", ax.A), o.get("B", ax.B), base,
                                               **friction)
        except ValueError as exc:
            raise config.ConfigError(f"plant.axes.{ax.name}", o or "(design A, B)",
                                     f"no physical plant: {exc}", scenario.description) from None
        axes[ax.name] = replace(p, encoder_cpr_motor=ax.counts_per_rev / p.gear_ratio)
    setup = scenario.plant
    robot = replace(base, inclination=math.radians(setup.inclination_deg),
                    heading=math.radians(setup.heading_deg), mass=base.mass + setup.payload_kg)
    dist = Disturbances() if setup.disturbances else False
    return Plant(axes, robot, ts=spec.ts_s, disturbances=dist)


def bridge(out, pwm_top: int, invert: bool) -> BridgeInput:
    """The plant's view of the pins."""
    return BridgeInput(duty=out.compare / pwm_top, in1=bool(out.in1), in2=bool(out.in2),
                       enable=bool(out.enable))


def applied_u(b: BridgeInput) -> float:
    """Signed average duty the bridge applies (0 for brake or coast)."""
    if not b.enable or b.in1 == b.in2:
        return 0.0
    return b.duty if b.in1 else -b.duty


ENCODER_MODES = ("counter", "edges")


def run(scenario: Scenario, spec: config.RobotSpec, workdir: Path,
        feedforward: bool | None = None, encoder: str = "counter") -> tuple[Trace, dict]:
    """Run one scenario; returns the trace and the metrics.

    ``encoder = "counter"`` presents the plant's 16-bit hardware counter to the firmware (timer
    encoder mode); ``"edges"`` feeds every A/B transition to the firmware's ISR decoder, as the
    pin-change interrupt of the AVR port does.
    """
    if encoder not in ENCODER_MODES:
        raise ValueError(f"encoder must be one of {ENCODER_MODES}")
    ff = scenario.feedforward if feedforward is None else feedforward
    fw = HostFirmware(firmware_for(spec, ff, workdir))
    plant = make_plant(spec, scenario)
    names = [ax.name for ax in spec.axes]
    kc = {ax.name: ax.counts_per_rev / (2 * math.pi) for ax in spec.axes}
    ts = spec.ts_s
    if encoder == "edges":
        fw.start_edges([GRAY[plant.counts(n) % 4] for n in names])
    else:
        fw.start([plant.counter16(n) for n in names])

    def step() -> list[BridgeInput]:
        if encoder == "edges":
            outs = fw.tick_edges([plant.edges(n) for n in names])
        else:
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
                    if fw.lib.host_idle(i):      # nothing queued: rejected, not "queue full"
                        raise config.ConfigError(
                            "moves.target_rad", m.target_rad,
                            f"the firmware rejects this move of axis {names[i]} (at most "
                            "1048576 counts from the previous target)", scenario.description)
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
