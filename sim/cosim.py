"""Co-simulation: the generated firmware (host port) against the nonlinear plant, tick by tick.

``run(scenario, spec, workdir)`` generates the firmware for ``spec`` (feedforward as the
scenario asks), builds it with its own Makefile (once per design: ``workdir`` is the build
cache, default the user's, :mod:`climbgen.sim.buildcache`), loads it and runs it against
:class:`climbgen.sim.plant.Plant`, injecting the scenario's faults (a blocked wheel, a lost,
jumping, reversed or shorted encoder, a heavy load; see :class:`EncoderFeed` and docs/faults.md).
Before t = 0 the robot holds its position for ``PREROLL_S`` so that the integrator has taken
up gravity, as on a robot that was standing on the wall; only t >= 0 is recorded.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Callable

from climbgen.codegen import config, pipeline, render

from . import buildcache
from . import params as plant_params
from .harness import HostFirmware
from .metrics import metrics
from .plant import GRAY, BridgeInput, Disturbances, Plant
from .scenarios import Fault, Scenario
from .trace import AxisTrace, Trace

PREROLL_S = 1.0


def firmware_for(spec: config.RobotSpec, feedforward: bool, cache_dir: Path | None = None,
                 data: dict | None = None,
                 before_build: Callable[[], None] | None = None) -> Path:
    """Generate and build the firmware (feedforward as given); returns the .so.

    Built once per distinct generated host library, in the build cache ``cache_dir`` (default:
    the user's, see :mod:`climbgen.sim.buildcache`); a design built before is not even derived
    again. ``data``: ``pipeline.build(replace(spec, feedforward=feedforward))`` if the caller has it
    already (climbgen tune reads the margins from it), else computed here.  ``before_build``:
    called just before the compiler starts, if it does (:func:`buildcache.host_library`)."""
    spec = replace(spec, feedforward=feedforward)
    if data is not None:          # the caller's data: not recorded as the design's
        return buildcache.host_library(render.render(data, only=buildcache.is_host_file),
                                       cache_dir, before_build=before_build)
    lib = buildcache.design_library(spec, cache_dir)       # built before: nothing derived
    if lib is None:
        lib = buildcache.host_library(render.render(pipeline.build(spec),
                                                    only=buildcache.is_host_file),
                                      cache_dir, design=spec, before_build=before_build)
    return lib


def make_plant(spec: config.RobotSpec, scenario: Scenario,
               initial_counts: dict[str, int] | None = None) -> Plant:
    """The nonlinear plant whose undisturbed reduced model is each axis' (A, B); its encoders
    start at ``initial_counts`` (default 0)."""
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
    return Plant(axes, robot, ts=spec.ts_s, disturbances=dist, initial_counts=initial_counts)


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


class EncoderFeed:
    """What one axis' encoder presents to the firmware, with the injected encoder faults.

    Counter input (``host_set_counter``, the STM32 timer): the plant's count, or frozen, offset
    (jump) or mirrored at the injection (reversed).  ISR input (``host_feed_ab``, the AVR
    decoder): the plant's A/B edges, none (frozen), swapped (reversed) or both lines carrying
    one signal (shorted: every event is an invalid transition).  Wiring: the plant's quadrature
    state of count c is GRAY[c % 4] = (a, b) with A leading B when counting up, the convention of
    the firmware's decoder, so plant line a is wired to firmware A and b to B.
    """

    def __init__(self, plant: Plant, axis: str, isr: bool) -> None:
        self.plant, self.axis, self.isr = plant, axis, isr
        self.mode = ""                   # active encoder fault: freeze|jump|reversed|shorted
        self.at = 0                      # plant count at the injection
        self.jump = 0
        self.last_fed: tuple[int, int] | None = None
        self.invalid = 0                 # invalid transitions fed (shorted), for the tests

    def inject(self, mode: str, jump: int = 0) -> None:
        self.mode, self.at, self.jump = mode, self.plant.counts(self.axis), jump

    def remove(self) -> None:
        self.mode = ""

    def counter(self) -> int | None:
        """The 16-bit counter to present this tick (None in ISR mode)."""
        if self.isr:
            return None
        c = self.plant.counts(self.axis)
        if self.mode == "freeze":
            c = self.at
        elif self.mode == "jump":
            c += self.jump
        elif self.mode == "reversed":
            c = 2 * self.at - c
        return c & 0xFFFF

    def levels(self) -> tuple[int, int]:
        """Firmware (A, B) for the plant's current count (ISR start)."""
        a, b = GRAY[self.plant.counts(self.axis) & 3]
        self.last_fed = (a, b)
        return a, b

    def edges(self) -> list[tuple[int, int]]:
        """The firmware (A, B) events for the plant's last step."""
        out = []
        for a, b in self.plant.edges(self.axis):
            if self.mode == "freeze":
                continue
            if self.mode == "reversed":
                ev = (b, a)                  # A and B swapped: counts backwards
            elif self.mode == "shorted":
                ev = (a, a)
            else:
                ev = (a, b)
            if self.mode == "shorted":
                if ev == self.last_fed:
                    continue             # the tied lines did not change: no interrupt
                last = self.last_fed
                if last is not None and ev[0] != last[0] and ev[1] != last[1]:
                    self.invalid += 1        # both lines changed: the decoder counts an error
            self.last_fed = ev
            out.append(ev)
        return out


def _events(scenario: Scenario, ts: float) -> dict[int, list[tuple[str, Fault]]]:
    """Tick -> [(action, fault)] with action inject | remove | clear (ticks after t = 0)."""
    ev: dict[int, list[tuple[str, Fault]]] = {}
    for f in scenario.faults:
        for action, t in (("inject", f.at_s), ("remove", f.until_s), ("clear", f.clear_s)):
            if t is not None:
                ev.setdefault(int(round(t / ts)), []).append((action, f))
    return ev


def _apply(action: str, f: Fault, plant: Plant, feeds: dict[str, EncoderFeed],
           fw: HostFirmware, index: int) -> None:
    if action == "clear":
        fw.fault_clear(index)
    elif f.kind == "stall":
        plant.set_locked(f.axis, action == "inject")
    elif f.kind == "tracking":
        plant.set_external_torque(f.axis, f.torque_nm if action == "inject" else 0.0)
    elif action == "inject":
        feeds[f.axis].inject(f.mode, f.jump_counts)
    else:
        feeds[f.axis].remove()


ENCODER_MODES = ("counter", "isr")


def check_fault_axes(spec: config.RobotSpec, scenario: Scenario) -> None:
    """ConfigError when a [[faults]] entry of ``scenario`` names an axis the robot lacks."""
    names = [ax.name for ax in spec.axes]
    unknown = {f.axis for f in scenario.faults} - set(names)
    if unknown:
        raise config.ConfigError("faults.axis", sorted(unknown)[0],
                                 f"not an axis of the robot ({', '.join(names)})",
                                 scenario.description)


def run(scenario: Scenario, spec: config.RobotSpec, workdir: Path | None = None,
        feedforward: bool | None = None, encoder: str | None = None,
        plant_spec: config.RobotSpec | None = None, data: dict | None = None,
        before_build: Callable[[], None] | None = None) -> tuple[Trace, dict]:
    """Run one scenario (with its injected faults); returns the trace and the metrics.

    ``encoder`` (default: the scenario's) is ``"counter"`` (the plant's 16-bit hardware counter,
    timer encoder mode) or ``"isr"`` (every A/B edge through the firmware's ISR decoder, as the
    pin-change interrupt of the AVR port does).  ``plant_spec`` (default ``spec``): the robot
    whose A and B the plant has, e.g. the true parameters while ``spec`` holds identified ones;
    same axes and counts_per_rev as ``spec``.  ``data``, ``before_build``: as for
    :func:`firmware_for`.
    """
    if encoder is not None:
        if encoder not in ENCODER_MODES:
            raise ValueError(f"encoder must be one of {ENCODER_MODES}")
        scenario = replace(scenario, encoder=encoder)
    ff = scenario.feedforward if feedforward is None else feedforward
    fw = HostFirmware(firmware_for(spec, ff, workdir, data, before_build))
    if plant_spec is not None:
        check_plant(spec, plant_spec)
    plant = make_plant(spec if plant_spec is None else plant_spec, scenario)
    names = [ax.name for ax in spec.axes]
    check_fault_axes(spec, scenario)
    kc = {ax.name: ax.counts_per_rev / (2 * math.pi) for ax in spec.axes}
    ts = spec.ts_s
    isr = scenario.encoder == "isr"
    feeds = {n: EncoderFeed(plant, n, isr) for n in names}
    fw.start([plant.counter16(n) for n in names],
             [feeds[n].levels() for n in names] if isr else None)

    outs: list = []

    def step() -> list[BridgeInput]:
        if isr:
            for i, n in enumerate(names):
                fw.feed_edges(i, feeds[n].edges())
        outs[:] = fw.tick([feeds[n].counter() for n in names])
        drive = {n: bridge(o, fw.pwm_top, False) for n, o in zip(names, outs)}
        plant.step(drive)
        return [drive[n] for n in names]

    for _ in range(int(round(PREROLL_S / ts))):
        step()
    start_angle = {n: plant.angle(n) for n in names}
    origin = {i: fw.internals(i)[0] for i in range(len(names))}
    pending = {i: list(scenario.moves_for(n)) for i, n in enumerate(names)}
    timeline = {n: _targets(scenario.moves_for(n), ts) for n in names}
    events = _events(scenario, ts)
    trace = Trace(axes={n: AxisTrace() for n in names})
    n_ticks = int(round(scenario.duration_s / ts))
    for k in range(n_ticks):
        for action, f in events.get(k, []):
            _apply(action, f, plant, feeds, fw, names.index(f.axis))
        for i in range(len(names)):
            while pending[i]:
                m = pending[i][0]
                if m.start_s is not None and k < int(round(m.start_s / ts)):
                    break
                target = origin[i] + int(round(m.target_rad * kc[names[i]]))
                if not fw.move(i, target, max(1, int(round(m.duration_s / ts))),
                               int(round(m.dwell_s / ts))):
                    # nothing queued and no fault: rejected as invalid, not "queue full"
                    if fw.lib.host_idle(i) and not fw.lib.host_fault(i):
                        raise config.ConfigError(
                            "moves.target_rad", m.target_rad,
                            f"the firmware rejects this move of axis {names[i]} (at most "
                            "1048576 counts from the previous target)", scenario.description)
                    break
                pending[i].pop(0)
        drive = step()
        trace.t_s.append(k * ts)
        for i, n in enumerate(names):
            pos, ref_q4, des_q4, cmd = fw.internals(i)
            a = trace.axes[n]
            # count c means an angle in [c, c+1): theta* is the middle of its count interval
            a.desired_rad.append((des_q4 / 16.0 + 0.5) / kc[n] - start_angle[n])
            a.reference_rad.append((ref_q4 / 16.0 + 0.5) / kc[n] - start_angle[n])
            a.angle_rad.append(plant.angle(n) - start_angle[n])
            a.counts.append(pos - origin[i])
            a.u.append(applied_u(drive[i]))
            a.targets_rad.append(timeline[n](k))
            a.desired_q4.append(des_q4 - 16 * origin[i])
            a.cmd_q14.append(cmd)
            a.fault.append(fw.fault(i))
            o = outs[i]
            a.bridge.append((o.compare, o.in1, o.in2, o.enable))
            a.enc_errors.append(fw.encoder_errors(i))
    m = metrics(trace, {n: 1.0 / kc[n] for n in names})
    for n in names:
        injected = [f.at_s for f in scenario.faults_for(n)]
        if injected:
            m[n]["fault_injected_s"] = min(injected)
            det = m[n]["fault_detected_s"]
            m[n]["fault_latency_s"] = None if det is None else round(det - min(injected), 9)
    return trace, m


def _targets(moves, ts: float):
    """Function tick -> target (rad) of the move in progress (for overshoot per move)."""
    edges: list[tuple[int, float]] = []
    t = 0
    for m in moves:
        if m.start_s is not None:
            t = max(t, int(round(m.start_s / ts)))
        edges.append((t, m.target_rad))
        t += max(1, int(round(m.duration_s / ts))) + int(round(m.dwell_s / ts))

    def at(k: int) -> float:
        value = 0.0
        for start, target in edges:
            if k >= start:
                value = target
        return value
    return at
