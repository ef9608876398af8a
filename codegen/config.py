"""Robot description: parse, validate and freeze everything before any design work.

The built-in default is the paper's robot (Table 1): two axes, ``left`` (A = 159, B = 11) and
``right`` (A = 260, B = 13), Ts = 1 ms, 1200 encoder counts per wheel revolution, PWM command in
[-1, 1].  A ``robot.toml`` replaces it; CLI flags override the file.  Every value is checked here,
so later stages can trust the :class:`RobotSpec` they receive.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from fractions import Fraction
from pathlib import Path
from typing import Any, Mapping

from . import stm32_map
from .errors import ConfigError  # raised here; climbgen.codegen.config.ConfigError stays its name

#: Fastest allowed pole, as a fraction of the sample rate: ``|pole| * ts <= MAX_POLE_TS``.
#: With four poles at p and the controller pole at -(4p + B), |p|*Ts = 0.2 already puts the
#: controller pole near |c_a|*Ts = 0.8; beyond it the discrete design no longer resembles the
#: continuous one (Tustin warps the poles by tens of percent) and one encoder count moves the
#: command by several times full scale.
MAX_POLE_TS = 0.2
#: Slowest allowed pole (rad/s).  Slower poles give gains too small to represent in 16 bits.
MIN_POLE_ABS = 1.0
DISCRETIZATIONS = ("tustin", "exact")
#: Axis names: a lowercase letter, then up to 15 lowercase letters, digits or underscores.
AXIS_NAME_PATTERN = "[a-z][a-z0-9_]{0,15}"
AXIS_NAME_RE = re.compile(f"^{AXIS_NAME_PATTERN}$")


@dataclass(frozen=True)
class FaultSpec:
    """Fault-detection thresholds of one axis (see docs/faults.md); times in s, 0 = detector off.

    Attributes:
        stall_duty: |command| at or above this PWM fraction counts as saturated (stall).
        stall_counts: the wheel "does not move" while it stays within this many counts of where
            the saturation began.
        stall_time_s: saturated and not moving for this long trips STALL.
        runaway_duty: |command| at or above this PWM fraction counts as a large command.
        runaway_counts: moving this many counts against a large command ...
        runaway_time_s: ... for at least this long since the wheel last moved the commanded
            way trips RUNAWAY (lost or miswired encoder, wrong motor polarity).
        jump_counts: |position step| per tick above this many counts trips ENCODER_JUMP;
            None = the controller's speed clamp (max_speed_rad_s per tick, rounded up); 0 = off.
        encoder_errors: ISR mode: this many invalid quadrature transitions in the leaky bucket
            trip ENCODER_ERRORS (0 = off).
        encoder_leak_s: the bucket forgets one error per this many seconds.
        tracking_rad: |theta* - position| above this angle (rad) ...
        tracking_time_s: ... for this long trips TRACKING.
    """

    stall_duty: float = 0.95
    stall_counts: int = 3
    stall_time_s: float = 0.2
    runaway_duty: float = 0.5
    runaway_counts: int = 20
    runaway_time_s: float = 0.2
    jump_counts: int | None = None
    encoder_errors: int = 8
    encoder_leak_s: float = 0.1
    tracking_rad: float = 0.3
    tracking_time_s: float = 0.5


@dataclass(frozen=True)
class AxisSpec:
    """One wheel axis of the reduced model G(s) = A / (s (s + B)).

    Attributes:
        name: C identifier-friendly axis name (:data:`AXIS_NAME_PATTERN`).
        A: plant gain, rad/s^2 per unit PWM duty (Table 1 lists it as N/(V kg m)).
        B: plant pole, 1/s (viscous friction plus back-EMF over inertia).
        counts_per_rev: encoder counts per wheel revolution (4x decoding, after the gearbox).
        pole: the quadruple closed-loop pole p, rad/s (negative).
        max_speed_rad_s: largest wheel speed the controller accepts from the encoder, rad/s;
            faster readings are clamped (they can only come from a fault).  Default 2 A/B.
        faults: fault-detection thresholds (top-level ``fault_*`` keys, per-axis overrides).
        min_duty: the bridge's smallest nonzero duty, PWM fraction (deadband compensation of
            this wheel's static friction); None: the top-level ``min_duty``
            (:meth:`RobotSpec.axis_min_duty`).  ``climbgen identify --out`` writes the
            identified static friction here.
    """

    name: str
    A: float
    B: float
    counts_per_rev: int
    pole: float
    max_speed_rad_s: float
    invert_encoder: bool = False
    invert_motor: bool = False
    faults: FaultSpec = field(default_factory=FaultSpec)
    min_duty: float | None = None


#: Default relative reference steps of the closed-loop experiment, rad (docs/identify.md).
DEFAULT_STEPS_RAD: tuple[float, ...] = (1.0, -2.0, 1.5, -0.5, -1.0, 1.0, -0.8, 0.4)


@dataclass(frozen=True)
class ExperimentSpec:
    """The identification experiments of section 3.4 in the firmware (``experiment.c``).

    ``[experiment]`` in robot.toml; every axis uses the same settings.

    Attributes:
        kp: P gain of the closed-loop step experiment, PWM fraction per encoder count
            (``u = kp (ref - pos)``, saturated at +-1); pass the same ``--kp`` to identify.
        ramp_rate: slope of the open-loop PWM ramp, PWM fraction per second.
        ramp_max: largest |u| of the ramp, PWM fraction.
        ramp_stop_counts: the ramp of one direction ends as soon as the wheel has moved this
            many counts from where the ramp started (or at ``ramp_max``).
        rest_s: rest (u = 0, bridge braked) before and after each ramp and before the first
            step, s.
        step_hold_s: how long each reference step is held, s.
        steps_rad: the reference steps, relative to the previous reference, rad.
    """

    kp: float = 0.005
    ramp_rate: float = 0.02
    ramp_max: float = 0.2
    ramp_stop_counts: int = 100
    rest_s: float = 1.0
    step_hold_s: float = 1.0
    steps_rad: tuple[float, ...] = DEFAULT_STEPS_RAD


@dataclass(frozen=True)
class RobotSpec:
    """The whole robot: sample time, discretization method and the axes, in file order."""

    ts_s: float
    discretization: str
    axes: tuple[AxisSpec, ...]
    pwm_top: int = 799
    pwm_frequency_hz: float = 20000.0
    zero_command: str = "brake"
    min_duty: float = 0.0
    feedforward: bool = True
    trajectory_order: int = 10
    queue_length: int = 8
    experiment: ExperimentSpec = ExperimentSpec()
    #: ``[stm32]``: the Cortex-M port's timers and pins per STM32 family
    #: (:class:`climbgen.codegen.stm32_map.FamilyMap`); () = the defaults, filled in by from_mapping.
    stm32: tuple[Any, ...] = ()
    source: str = field(default="built-in paper robot", compare=False)

    def axis_min_duty(self, ax: AxisSpec) -> float:
        """The deadband compensation of one axis, PWM fraction: its own or the top-level."""
        return self.min_duty if ax.min_duty is None else ax.min_duty

    def axis(self, name: str) -> AxisSpec:
        """Return the axis called ``name``."""
        for ax in self.axes:
            if ax.name == name:
                return ax
        raise KeyError(name)


#: Fault-detection keys (docs/faults.md), allowed at the top level (every axis) and per axis
#: (overrides): key -> (unit, default, range).  Times become ticks of ts (rounded, ties up).
FAULT_KEYS: dict[str, tuple[str, str, str]] = {
    "fault_stall_duty": ("PWM fraction", "0.95", "0 < x <= 1: |command| >= x is saturated"),
    "fault_stall_counts": ("counts", "3", "0 <= x <= 10000: 'not moving' = within x counts"),
    "fault_stall_time_s": ("s", "0.2", "0 (off) or 1 tick ... 65535 ticks (65.5 s at 1 ms)"),
    "fault_runaway_duty": ("PWM fraction", "0.5", "0 < x <= 1: |command| >= x is large"),
    "fault_runaway_counts": ("counts", "20", "0 <= x <= 10000: wrong-way travel that trips"),
    "fault_runaway_time_s": ("s", "0.2", "0 (off) or 1 ... 65535 ticks; above braking time"),
    "fault_jump_counts": ("counts per tick", "max_speed_rad_s per tick, rounded up",
                          "0 (off) or 1 <= x <= 32767"),
    "fault_encoder_errors": ("invalid transitions", "8", "0 (off) <= x <= 65535 (ISR mode)"),
    "fault_encoder_leak_s": ("s per error", "0.1", "1 ... 65535 ticks"),
    "fault_tracking_rad": ("rad", "0.3", "0 < x <= 100 (|theta* - position|)"),
    "fault_tracking_time_s": ("s", "0.5", "0 (off) or 1 ... 65535 ticks"),
}
#: Longest fault timer, ticks (the C keeps them in uint16_t).
FAULT_MAX_TICKS = 65535

#: The documented keys: (key, unit, default, range) for the README and ``--help``.
TOP_KEYS: dict[str, tuple[str, str, str]] = {
    "ts": ("s", "0.001", "1e-5 <= ts <= 0.1"),
    "pole": ("rad/s", "-50", f"-{MAX_POLE_TS}/ts <= pole <= -{MIN_POLE_ABS}"),
    "discretization": ("-", "tustin", "tustin | exact"),
    "pwm_top": ("timer ticks", "799", "15 <= pwm_top <= 65535"),
    "pwm_frequency_hz": ("Hz", "20000", "100 <= pwm_frequency_hz <= 100000"),
    "zero_command": ("-", "brake", "brake | coast (what the L298N does at command 0)"),
    "min_duty": ("PWM fraction", "0 (off)", "0 <= min_duty <= 0.5 (deadband compensation)"),
    "feedforward": ("bool", "true", "flatness feedforward theta* + 2a theta*' + a^2 theta*''"),
    "trajectory_order": ("-", "10", "10 | 5 (Bezier polynomial order)"),
    "queue_length": ("moves", "8", "1 <= queue_length <= 64 (motion queue per axis)"),
    **FAULT_KEYS,
}
AXIS_KEYS: dict[str, tuple[str, str, str]] = {
    "A": ("rad/s^2 per PWM", "required", "0 < A <= 1e5"),
    "B": ("1/s", "required", "0 <= B <= 1e3"),
    "counts_per_rev": ("counts", "required", "16 <= counts_per_rev <= 1048576"),
    "pole": ("rad/s", "top-level pole", "as top-level pole"),
    "max_speed_rad_s": ("rad/s", "2*A/B (or 100 if B = 0)", "> 0, at most 1000 counts per tick"),
    "invert_encoder": ("bool", "false", "count the encoder backwards"),
    "invert_motor": ("bool", "false", "swap IN1/IN2 (motor wired backwards)"),
    "min_duty": ("PWM fraction", "top-level min_duty", "0 <= min_duty <= 0.5 (this wheel's "
                 "deadband compensation; identify writes its static friction)"),
    **{k: (unit, "top-level " + k, rng) for k, (unit, _d, rng) in FAULT_KEYS.items()},
}

#: ``[experiment]`` keys (the firmware's identification experiments, docs/identify.md).
EXPERIMENT_KEYS: dict[str, tuple[str, str, str]] = {
    "kp": ("PWM per count", "0.005", "0 < kp <= 1 (P gain of the step experiment)"),
    "ramp_rate": ("PWM/s", "0.02", "0.001 <= ramp_rate <= 0.05 (open-loop ramp slope)"),
    "ramp_max": ("PWM fraction", "0.2", "0.02 <= ramp_max <= 1 (end of the ramp)"),
    "ramp_stop_counts": ("counts", "100", "15 <= ramp_stop_counts <= 1000000 (ramp ends once "
                         "the wheel moved this far)"),
    "rest_s": ("s", "1", "0.1 <= rest_s <= 60 (u = 0 before/after each ramp, before the steps)"),
    "step_hold_s": ("s", "1", "0.1 <= step_hold_s <= 60 (hold of each reference step)"),
    "steps_rad": ("rad", "[1, -2, 1.5, -0.5, -1, 1, -0.8, 0.4]", "2..64 relative steps, "
                  "0 < |step| <= 100, both signs, each at least one count"),
}
#: Longest experiment (every phase at its full length), s; its t column must fit 32 bits in us.
MAX_EXPERIMENT_S = 3600.0

PAPER_AXES: tuple[tuple[str, float, float], ...] = (("left", 159.0, 11.0), ("right", 260.0, 13.0))
DEFAULT_TS_S = 0.001
DEFAULT_POLE = -50.0
DEFAULT_COUNTS_PER_REV = 1200


def _number(raw: Any, field_name: str, source: str) -> float:
    """Return ``raw`` as a finite float or raise a ConfigError naming the field."""
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise ConfigError(field_name, raw, "must be a number", source)
    value = float(raw)
    if not math.isfinite(value):
        raise ConfigError(field_name, raw, "must be finite", source)
    return value


def _integer(raw: Any, field_name: str, source: str) -> int:
    """Return ``raw`` as an int (integral floats allowed) or raise a ConfigError."""
    value = _number(raw, field_name, source)
    if value != int(value):
        raise ConfigError(field_name, raw, "must be an integer", source)
    return int(value)


def _check_range(value: float, field_name: str, lo: float | None, hi: float | None,
                 lo_open: bool, source: str, raw: Any) -> None:
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise ConfigError(field_name, raw, f"must be {'>' if lo_open else '>='} {lo:g}", source)
    if hi is not None and value > hi:
        raise ConfigError(field_name, raw, f"must be <= {hi:g}", source)


def check_ts(raw: Any, source: str = "", field_name: str = "ts") -> float:
    """Validate a sample time in seconds."""
    ts = _number(raw, field_name, source)
    _check_range(ts, field_name, 0.0, 0.1, True, source, raw)
    if ts < 1e-5:
        raise ConfigError(field_name, raw, "must be >= 1e-05 (10 us)", source)
    return ts


def check_pole(raw: Any, ts: float, field_name: str = "pole", source: str = "") -> float:
    """Validate a closed-loop pole (rad/s) against the sample time."""
    p = _number(raw, field_name, source)
    if p >= 0:
        raise ConfigError(field_name, raw, "must be < 0 (a stable pole in the left half-plane)",
                          source)
    if -p < MIN_POLE_ABS:
        raise ConfigError(field_name, raw, f"must be <= -{MIN_POLE_ABS:g} rad/s: slower poles "
                          "give gains too small for the 16-bit integer controller", source)
    limit = MAX_POLE_TS / ts
    if -p > limit:
        raise ConfigError(field_name, raw, f"too fast for ts = {ts:g} s: must be >= -{limit:g} "
                          f"rad/s (|pole|*ts <= {MAX_POLE_TS}; faster, the controller pole "
                          "-(4p+B) passes the sample rate and the discrete loop no longer "
                          "matches the design)", source)
    return p


def fault_ticks(seconds: float, ts: float) -> int:
    """A fault time in ticks of ts: round(seconds / ts), ties up, exact in decimal."""
    q = Fraction(repr(float(seconds))) / Fraction(repr(float(ts)))
    return math.floor(q + Fraction(1, 2))


def _fault_time(raw: Any, field_name: str, ts: float, source: str, allow_off: bool) -> float:
    value = _number(raw, field_name, source)
    if value < 0:
        raise ConfigError(field_name, raw, "must be >= 0" + (" (0 = off)" if allow_off else ""),
                          source)
    check_fault_time(value, field_name, ts, source, allow_off, raw)
    return value


def check_fault_time(value: float, field_name: str, ts: float, source: str, allow_off: bool,
                     raw: Any = None) -> None:
    """A fault time must be 0 (off, where allowed) or 1 ... FAULT_MAX_TICKS ticks of ts."""
    raw = value if raw is None else raw
    if value == 0 and allow_off:
        return
    ticks = fault_ticks(value, ts)
    if ticks < 1:
        raise ConfigError(field_name, raw, f"shorter than one tick (ts = {ts:g} s)"
                          + ("; 0 turns the detector off" if allow_off else ""), source)
    if ticks > FAULT_MAX_TICKS:
        raise ConfigError(field_name, raw, f"must be <= {FAULT_MAX_TICKS} ticks "
                          f"({FAULT_MAX_TICKS * ts:g} s at ts = {ts:g} s)", source)


def _fraction(raw: Any, field_name: str, source: str) -> float:
    value = _number(raw, field_name, source)
    _check_range(value, field_name, 0.0, 1.0, True, source, raw)
    return value


def _count(raw: Any, field_name: str, source: str, lo: int, hi: int) -> int:
    value = _integer(raw, field_name, source)
    _check_range(value, field_name, lo, hi, False, source, raw)
    return value


def parse_faults(table: Mapping[str, Any], base: FaultSpec, ts: float, prefix: str,
                 source: str) -> FaultSpec:
    """The ``fault_*`` keys of ``table`` on top of ``base`` (validated; times checked vs ts)."""
    def key(k: str) -> str:
        return f"{prefix}{k}"

    vals: dict[str, Any] = {}
    if "fault_stall_duty" in table:
        vals["stall_duty"] = _fraction(table["fault_stall_duty"], key("fault_stall_duty"), source)
    if "fault_runaway_duty" in table:
        vals["runaway_duty"] = _fraction(table["fault_runaway_duty"], key("fault_runaway_duty"),
                                         source)
    for k, attr in (("fault_stall_counts", "stall_counts"),
                    ("fault_runaway_counts", "runaway_counts")):
        if k in table:
            vals[attr] = _count(table[k], key(k), source, 0, 10000)
    if "fault_jump_counts" in table:
        vals["jump_counts"] = _count(table["fault_jump_counts"], key("fault_jump_counts"),
                                     source, 0, 32767)
    if "fault_encoder_errors" in table:
        vals["encoder_errors"] = _count(table["fault_encoder_errors"],
                                        key("fault_encoder_errors"), source, 0, 65535)
    for k, attr, off in (("fault_stall_time_s", "stall_time_s", True),
                         ("fault_runaway_time_s", "runaway_time_s", True),
                         ("fault_tracking_time_s", "tracking_time_s", True),
                         ("fault_encoder_leak_s", "encoder_leak_s", False)):
        if k in table:
            vals[attr] = _fault_time(table[k], key(k), ts, source, off)
    if "fault_tracking_rad" in table:
        v = _number(table["fault_tracking_rad"], key("fault_tracking_rad"), source)
        _check_range(v, key("fault_tracking_rad"), 0.0, 100.0, True, source,
                     table["fault_tracking_rad"])
        vals["tracking_rad"] = v
    spec = replace(base, **vals)
    check_faults(spec, ts, prefix, source)
    return spec


def check_faults(f: FaultSpec, ts: float, prefix: str = "", source: str = "") -> None:
    """Re-check the times of ``f`` against ``ts`` (a --ts override changes the tick counts)."""
    for k, attr, off in (("fault_stall_time_s", "stall_time_s", True),
                         ("fault_runaway_time_s", "runaway_time_s", True),
                         ("fault_tracking_time_s", "tracking_time_s", True),
                         ("fault_encoder_leak_s", "encoder_leak_s", False)):
        check_fault_time(getattr(f, attr), f"{prefix}{k}", ts, source, off)


def _axis(name: str, table: Mapping[str, Any], ts: float, default_pole: float,
          source: str, faults: FaultSpec | None = None) -> AxisSpec:
    prefix = f"axes.{name}"
    if not AXIS_NAME_RE.match(name):
        raise ConfigError(prefix, name, f"axis names must match {AXIS_NAME_PATTERN}", source)
    if not isinstance(table, Mapping):
        raise ConfigError(prefix, table, "must be a table", source)
    for key in table:
        if key not in AXIS_KEYS:
            raise ConfigError(f"{prefix}.{key}", table[key],
                              f"unknown key (known: {', '.join(AXIS_KEYS)})", source)
    for key in ("A", "B", "counts_per_rev"):
        if key not in table:
            raise ConfigError(f"{prefix}.{key}", None, "required key is missing", source)
    a = _number(table["A"], f"{prefix}.A", source)
    _check_range(a, f"{prefix}.A", 0.0, 1e5, True, source, table["A"])
    b = _number(table["B"], f"{prefix}.B", source)
    _check_range(b, f"{prefix}.B", 0.0, 1e3, False, source, table["B"])
    cpr = _integer(table["counts_per_rev"], f"{prefix}.counts_per_rev", source)
    _check_range(cpr, f"{prefix}.counts_per_rev", 16, 1 << 20, False, source,
                 table["counts_per_rev"])
    pole = check_pole(table.get("pole", default_pole), ts, f"{prefix}.pole", source)
    default_speed = 2.0 * a / b if b > 0 else 100.0
    speed = _number(table.get("max_speed_rad_s", default_speed), f"{prefix}.max_speed_rad_s",
                    source)
    _check_range(speed, f"{prefix}.max_speed_rad_s", 0.0, None, True, source,
                 table.get("max_speed_rad_s", default_speed))
    counts_per_tick = speed * ts * cpr / (2 * math.pi)
    if counts_per_tick > 1000:
        raise ConfigError(f"{prefix}.max_speed_rad_s", speed,
                          f"too fast: {counts_per_tick:.0f} counts per tick (limit 1000)", source)
    duty = None
    if "min_duty" in table:
        duty = _number(table["min_duty"], f"{prefix}.min_duty", source)
        _check_range(duty, f"{prefix}.min_duty", 0.0, 0.5, False, source, table["min_duty"])
    return AxisSpec(name=name, A=a, B=b, counts_per_rev=cpr, pole=pole, max_speed_rad_s=speed,
                    min_duty=duty,
                    invert_encoder=_boolean(table.get("invert_encoder", False),
                                            f"{prefix}.invert_encoder", source),
                    invert_motor=_boolean(table.get("invert_motor", False),
                                          f"{prefix}.invert_motor", source),
                    faults=parse_faults(table, faults or FaultSpec(), ts, f"{prefix}.", source))


def _boolean(raw: Any, field_name: str, source: str) -> bool:
    if not isinstance(raw, bool):
        raise ConfigError(field_name, raw, "must be true or false", source)
    return raw


def _choice(raw: Any, field_name: str, choices: tuple[Any, ...], source: str) -> Any:
    if isinstance(raw, bool) or raw not in choices:
        raise ConfigError(field_name, raw, "must be one of " + " | ".join(map(str, choices)),
                          source)
    return raw


def _bounded(table: Mapping[str, Any], key: str, default: float, lo: float, hi: float,
             lo_open: bool, source: str) -> float:
    raw = table.get(key, default)
    value = _number(raw, f"experiment.{key}", source)
    _check_range(value, f"experiment.{key}", lo, hi, lo_open, source, raw)
    return value


def _experiment(raw: Any, ts: float, axes: tuple[AxisSpec, ...], source: str) -> ExperimentSpec:
    """Validate the ``[experiment]`` table against the sample time and the axes."""
    if raw is None:
        raw = {}
    if not isinstance(raw, Mapping):
        raise ConfigError("experiment", raw, "must be a table", source)
    for key in raw:
        if key not in EXPERIMENT_KEYS:
            raise ConfigError(f"experiment.{key}", raw[key],
                              f"unknown key (known: {', '.join(EXPERIMENT_KEYS)})", source)
    d = ExperimentSpec()
    kp = _bounded(raw, "kp", d.kp, 0.0, 1.0, True, source)
    rate = _bounded(raw, "ramp_rate", d.ramp_rate, 0.001, 0.05, False, source)
    top = _bounded(raw, "ramp_max", d.ramp_max, 0.02, 1.0, False, source)
    stop_raw = raw.get("ramp_stop_counts", d.ramp_stop_counts)
    stop = _integer(stop_raw, "experiment.ramp_stop_counts", source)
    _check_range(stop, "experiment.ramp_stop_counts", 15, 1_000_000, False, source, stop_raw)
    rest = _bounded(raw, "rest_s", d.rest_s, 0.1, 60.0, False, source)
    hold = _bounded(raw, "step_hold_s", d.step_hold_s, 0.1, 60.0, False, source)
    steps_raw = raw.get("steps_rad", list(d.steps_rad))
    if not isinstance(steps_raw, list) or not 2 <= len(steps_raw) <= 64:
        raise ConfigError("experiment.steps_rad", steps_raw, "must be a list of 2 to 64 steps",
                          source)
    steps = tuple(_number(x, f"experiment.steps_rad[{i}]", source)
                  for i, x in enumerate(steps_raw))
    for i, x in enumerate(steps):
        if x == 0 or abs(x) > 100.0:
            raise ConfigError(f"experiment.steps_rad[{i}]", steps_raw[i],
                              "must be nonzero and at most 100 rad", source)
    if min(steps) > 0 or max(steps) < 0:
        raise ConfigError("experiment.steps_rad", steps_raw, "needs steps in both directions "
                          "(positive and negative)", source)
    for ax in axes:
        per_rad = ax.counts_per_rev / (2 * math.pi)
        ref = [math.floor(sum(steps[: i + 1]) * per_rad + 0.5) for i in range(len(steps))]
        for i, (a, b) in enumerate(zip([0, *ref], ref)):
            if a == b:
                raise ConfigError(f"experiment.steps_rad[{i}]", steps_raw[i], f"is less than "
                                  f"one count of axis {ax.name} ({1 / per_rad:.3g} rad)", source)
        if max(abs(r) for r in ref) > 1000.0 * per_rad:
            raise ConfigError("experiment.steps_rad", steps_raw, "the reference must stay "
                              "within 1000 rad of the start", source)
    longest = max(3 * rest + 2 * top / rate, rest + len(steps) * hold) + 10 * ts
    if longest > MAX_EXPERIMENT_S:
        raise ConfigError("experiment", f"{longest:.0f} s", f"an experiment may take at most "
                          f"{MAX_EXPERIMENT_S:g} s (shorter holds, fewer steps or a faster "
                          "ramp)", source)
    return ExperimentSpec(kp=kp, ramp_rate=rate, ramp_max=top, ramp_stop_counts=stop,
                          rest_s=rest, step_hold_s=hold, steps_rad=steps)


def from_mapping(data: Mapping[str, Any], source: str = "robot.toml") -> RobotSpec:
    """Build a validated RobotSpec from parsed TOML data."""
    for key in data:
        if key not in TOP_KEYS and key not in ("axes", "experiment", "stm32"):
            raise ConfigError(key, data[key], "unknown key (known: "
                              f"{', '.join([*TOP_KEYS, 'axes', 'experiment', 'stm32'])})",
                              source)
    ts = check_ts(data.get("ts", DEFAULT_TS_S), source)
    default_pole = check_pole(data.get("pole", DEFAULT_POLE), ts, "pole", source)
    disc = data.get("discretization", "tustin")
    if disc not in DISCRETIZATIONS:
        raise ConfigError("discretization", disc, "must be 'tustin' or 'exact'", source)
    pwm_top = _integer(data.get("pwm_top", 799), "pwm_top", source)
    _check_range(pwm_top, "pwm_top", 15, 65535, False, source, data.get("pwm_top"))
    freq = _number(data.get("pwm_frequency_hz", 20000.0), "pwm_frequency_hz", source)
    _check_range(freq, "pwm_frequency_hz", 100.0, 100000.0, False, source,
                 data.get("pwm_frequency_hz"))
    zero = _choice(data.get("zero_command", "brake"), "zero_command", ("brake", "coast"), source)
    min_duty = _number(data.get("min_duty", 0.0), "min_duty", source)
    _check_range(min_duty, "min_duty", 0.0, 0.5, False, source, data.get("min_duty"))
    feedforward = _boolean(data.get("feedforward", True), "feedforward", source)
    # an integer (10.0 would reach the firmware as a floating-point literal)
    order = _choice(_integer(data.get("trajectory_order", 10), "trajectory_order", source),
                    "trajectory_order", (10, 5), source)
    queue = _integer(data.get("queue_length", 8), "queue_length", source)
    _check_range(queue, "queue_length", 1, 64, False, source, data.get("queue_length"))
    axes_raw = data.get("axes")
    if not isinstance(axes_raw, Mapping) or not axes_raw:
        raise ConfigError("axes", axes_raw, "at least one [axes.<name>] table is required",
                          source)
    if len(axes_raw) > 8:
        raise ConfigError("axes", len(axes_raw), "at most 8 axes", source)
    faults = parse_faults(data, FaultSpec(), ts, "", source)
    axes = tuple(_axis(name, tbl, ts, default_pole, source, faults)
                 for name, tbl in axes_raw.items())
    return RobotSpec(ts_s=ts, discretization=disc, axes=axes, pwm_top=pwm_top,
                     pwm_frequency_hz=freq, zero_command=zero, min_duty=min_duty,
                     feedforward=feedforward, trajectory_order=order, queue_length=queue,
                     experiment=_experiment(data.get("experiment"), ts, axes, source),
                     stm32=stm32_map.parse(data.get("stm32"), tuple(a.name for a in axes),
                                           source),
                     source=source)



def paper_robot() -> RobotSpec:
    """The paper's robot (Table 1) with the default pole and sample time."""
    data = {"axes": {n: {"A": a, "B": b, "counts_per_rev": DEFAULT_COUNTS_PER_REV}
                     for n, a, b in PAPER_AXES}}
    spec = from_mapping(data, "built-in paper robot")
    return spec


def load(path: Path, option: str = "--config") -> RobotSpec:
    """Read and validate a robot.toml file; errors about the file itself name ``option``."""
    source = str(path)
    try:
        text = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(option, source, "file does not exist") from None
    except IsADirectoryError:
        raise ConfigError(option, source, "is a directory, not a TOML file") from None
    except OSError as exc:
        raise ConfigError(option, source, f"cannot be read ({exc.strerror})") from None
    return loads(text, source, option)


def loads(text: bytes | str, source: str, option: str = "--config") -> RobotSpec:
    """Validate robot.toml content (bytes or text; a UTF-8 byte-order mark is accepted)."""
    try:
        decoded = text.decode("utf-8") if isinstance(text, bytes) else text
    except UnicodeDecodeError:
        raise ConfigError(option, source, "is not UTF-8 text") from None
    try:
        data = tomllib.loads(decoded.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(option, source, f"malformed TOML: {exc}") from None
    return from_mapping(data, source)


def override(spec: RobotSpec, *, pole: float | None = None, ts: float | None = None,
             discretization: str | None = None) -> RobotSpec:
    """Apply CLI overrides; a CLI pole replaces every axis pole."""
    ts_s = spec.ts_s if ts is None else check_ts(ts, "command line", "--ts")
    axes = spec.axes
    if pole is not None:
        p = check_pole(pole, ts_s, "--pole", "command line")
        axes = tuple(replace(ax, pole=p) for ax in axes)
    else:
        axes = tuple(replace(ax, pole=check_pole(ax.pole, ts_s, f"axes.{ax.name}.pole",
                                                 spec.source)) for ax in axes)
    for ax in axes:
        check_faults(ax.faults, ts_s, f"axes.{ax.name}.", spec.source if ts is None
                     else "command line --ts")
    disc = spec.discretization if discretization is None else discretization
    if disc not in DISCRETIZATIONS:
        raise ConfigError("--discretization", disc, "must be 'tustin' or 'exact'", "command line")
    return replace(spec, ts_s=ts_s, axes=axes, discretization=disc)
