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
from .config_keys import (AXIS_KEYS, DEFAULT_HOLD_TIME_S, DEFAULT_MODEL_BANDWIDTH_RAD_S,
                          DEFAULT_MODEL_TIME_S, MODEL_BANDWIDTH_TS,  # noqa: F401
                          DEFAULT_REACTIONS, EXPERIMENT_KEYS, FAULT_KEYS, FAULT_MAX_TICKS, MAX_COUNTS_PER_TICK,
                          MAX_POLE_TS, MIN_POLE_ABS, MODEL_DEFAULT_TICKS, MODEL_MAX_TICKS,
                          REACTIONS, TOP_KEYS,
                          TS_MIN_S, Key, key, keys)
from .errors import ConfigError  # raised here; climbgen.codegen.config.ConfigError stays its name

DISCRETIZATIONS: tuple[str, ...] = key("top", "discretization").choices
#: Axis names: a lowercase letter, then up to 15 lowercase letters, digits or underscores.
AXIS_NAME_PATTERN = "[a-z][a-z0-9_]{0,15}"
AXIS_NAME_RE = re.compile(f"^{AXIS_NAME_PATTERN}$")


def _d(name: str, scope: str = "top") -> Any:
    """The default of a key in the key table (the spec dataclasses below repeat the plain ones
    as literals, for the reader; tests/test_config_keys.py checks that they agree)."""
    return key(scope, name).default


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
        reactions: per fault bit name (STALL, ..., PLAUSIBILITY) the reaction: ``hold``,
            ``hold_open_loop``, ``brake`` or ``coast`` (:data:`REACTIONS`).
        hold_duty: PWM fraction: command limit of a holding reaction (closed and open loop).
        hold_time_s: a holding reaction ends after this long and the axis brakes (HOLD_TIMEOUT);
            0 = no limit; None = DEFAULT_HOLD_TIME_S, at most FAULT_MAX_TICKS ticks.
        hold_escape_rad: encoder travel (rad) from the position of detection that ends an
            open-loop hold (the encoder counts, so the wheel moves: hold closed loop); 0 = never.
        model_time_s: length of the plausibility window (s); 0 turns PLAUSIBILITY off; None =
            DEFAULT_MODEL_TIME_S within MODEL_DEFAULT_TICKS ticks of ts (:meth:`model_window_s`).
        model_mismatch: relative uncertainty of A and B the plausibility check tolerates.
        model_load_duty: change of the load (gravity, friction) within one window, PWM
            fraction, that the check tolerates.
        model_counts: fixed tolerance (quantization, observer error), counts.
        model_bandwidth_rad_s: bandwidth of the model observer and of the open-loop hold, rad/s;
            None = DEFAULT_MODEL_BANDWIDTH_RAD_S within 0.2/ts (:meth:`model_bandwidth`).
        check: run the power-up wiring check (docs/faults.md) before the axis' first move.
        check_duty: PWM fraction the check applies, first forward, then backward; it must
            exceed the break-away friction, and the load (gravity) plus the friction for the
            check to decide on a wall.
        check_counts: travel, counts, that decides each half of the check (N).
        check_time_s: longest half of the check, s (the timeout of each direction).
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
    reactions: tuple[tuple[str, str], ...] = ()
    hold_duty: float = 0.9
    hold_time_s: float | None = None
    hold_escape_rad: float = 0.05
    model_time_s: float | None = None
    model_mismatch: float = 0.35
    model_load_duty: float = 0.5
    model_counts: float = 1.5
    model_bandwidth_rad_s: float | None = None
    check: bool = False
    check_duty: float = 0.5
    check_counts: int = 4
    check_time_s: float = 0.05

    def reaction(self, bit_name: str) -> str:
        """The reaction to the fault bit ``bit_name`` (configured, else the default)."""
        return dict(self.reactions).get(bit_name, DEFAULT_REACTIONS[bit_name])

    def model_bandwidth(self, ts: float) -> float:
        """The observer / open-loop hold bandwidth at sample time ``ts`` (s), rad/s: the
        configured one, else DEFAULT_MODEL_BANDWIDTH_RAD_S limited to 0.2/ts (50 rad/s up to
        ts = 4 ms), so that the default is valid at every allowed ts."""
        if self.model_bandwidth_rad_s is not None:
            return self.model_bandwidth_rad_s
        return min(DEFAULT_MODEL_BANDWIDTH_RAD_S, MODEL_BANDWIDTH_TS / ts)

    def model_window_s(self, ts: float) -> float:
        """The plausibility window at sample time ``ts`` (s), s: the configured one, else
        DEFAULT_MODEL_TIME_S moved into MODEL_DEFAULT_TICKS ticks of ts (0.024 s at ts = 1 ms;
        252 ticks at ts = 10 us), so that the default is valid at every allowed ts."""
        if self.model_time_s is not None:
            return self.model_time_s
        lo, hi = MODEL_DEFAULT_TICKS
        return round(min(max(DEFAULT_MODEL_TIME_S, lo * ts), hi * ts), 12)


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
DEFAULT_STEPS_RAD: tuple[float, ...] = _d("steps_rad", "experiment")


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


#: Longest experiment (every phase at its full length), s; its t column must fit 32 bits in us.
MAX_EXPERIMENT_S = 3600.0

PAPER_AXES: tuple[tuple[str, float, float], ...] = (("left", 159.0, 11.0), ("right", 260.0, 13.0))
DEFAULT_POLE: float = _d("pole")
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


def _boolean(raw: Any, field_name: str, source: str) -> bool:
    if not isinstance(raw, bool):
        raise ConfigError(field_name, raw, "must be true or false", source)
    return raw


def _choice(raw: Any, field_name: str, k: Key, source: str) -> Any:
    if k.integer:  # an integer (10.0 would reach the firmware as a floating-point literal)
        raw = _integer(raw, field_name, source)
    if isinstance(raw, bool) or raw not in k.choices:
        raise ConfigError(field_name, raw, k.message or "must be one of "
                          + " | ".join(map(str, k.choices)), source)
    return raw


def parse_key(k: Key, raw: Any, field_name: str, source: str, ts: float = 0.0) -> Any:
    """One value of key ``k``, validated as the key table says: a ``bool``, ``choice``,
    ``number`` or ``integer`` (in its range), or one of the robot's kinds that depend on the
    sample time ``ts`` (s; ``ts``, ``pole``, ``time``, ``hi_ts``), which the other tables do
    not use."""
    if k.kind == "bool":
        return _boolean(raw, field_name, source)
    if k.kind == "choice":
        return _choice(raw, field_name, k, source)
    if k.kind == "ts":
        return check_ts(raw, source, field_name)
    if k.kind == "pole":
        return check_pole(raw, ts, field_name, source)
    if k.kind == "time":
        return _fault_time(raw, field_name, ts, source, bool(k.off))
    value: float = _integer(raw, field_name, source) if k.kind == "integer" else \
        _number(raw, field_name, source)
    _check_range(value, field_name, k.lo, k.high(ts), k.lo_open, source, raw)
    return value


def check_ts(raw: Any, source: str = "", field_name: str = "ts") -> float:
    """Validate a sample time in seconds."""
    k = key("top", "ts")
    ts = _number(raw, field_name, source)
    _check_range(ts, field_name, 0.0, k.hi, True, source, raw)
    if ts < TS_MIN_S:
        raise ConfigError(field_name, raw, f"must be >= {TS_MIN_S:g} (10 us)", source)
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


#: the fault keys (top level and per axis), in table order
_FAULT_KEYS: tuple[Key, ...] = tuple(k for k in keys("top") if k.scope == "both")


def parse_faults(table: Mapping[str, Any], base: FaultSpec, ts: float, prefix: str,
                 source: str) -> FaultSpec:
    """The ``fault_*`` keys of ``table`` on top of ``base`` (validated; times checked vs ts)."""
    vals: dict[str, Any] = {}
    reactions = dict(base.reactions)
    for k in _FAULT_KEYS:
        if k.name not in table:
            continue
        value = parse_key(k, table[k.name], prefix + k.name, source, ts)
        if k.attr:
            vals[k.attr] = value
        else:  # fault_reaction_<bit>
            reactions[k.name[len("fault_reaction_"):].upper()] = value
    if reactions:
        vals["reactions"] = tuple(sorted(reactions.items()))
    spec = replace(base, **vals)
    check_faults(spec, ts, prefix, source)
    return spec


def check_model_time(value: float, field_name: str, ts: float, source: str = "") -> None:
    """The plausibility window: 0 (off) or 2 ... MODEL_MAX_TICKS ticks of ts."""
    if value == 0:
        return
    ticks = fault_ticks(value, ts) if value > 0 else -1
    if not 2 <= ticks <= MODEL_MAX_TICKS:
        raise ConfigError(field_name, value, f"must be 0 (off) or 2 ... {MODEL_MAX_TICKS} ticks "
                          f"of ts = {ts:g} s", source)


def check_faults(f: FaultSpec, ts: float, prefix: str = "", source: str = "") -> None:
    """Re-check the times of ``f`` against ``ts`` (a --ts override changes the tick counts)."""
    for k in _FAULT_KEYS:
        value = getattr(f, k.attr) if k.attr else None
        if value is None:
            continue
        if k.kind == "time":
            check_fault_time(value, prefix + k.name, ts, source, bool(k.off))
        elif k.kind == "window":
            check_model_time(value, prefix + k.name, ts, source)
        elif k.hi_ts is not None and value * ts > k.hi_ts:
            raise ConfigError(prefix + k.name, value, f"must be <= {k.hi_ts:g}/ts = "
                              f"{k.hi_ts / ts:g} {k.unit}", source)


def check_known(table: Mapping[str, Any], known: tuple[str, ...], prefix: str,
                source: str) -> None:
    """Every key of ``table`` is one of ``known``."""
    for name in table:
        if name not in known:
            raise ConfigError(f"{prefix}{name}", table[name],
                              f"unknown key (known: {', '.join(known)})", source)


def _axis(name: str, table: Mapping[str, Any], ts: float, default_pole: float,
          source: str, faults: FaultSpec | None = None) -> AxisSpec:
    prefix = f"axes.{name}"
    if not AXIS_NAME_RE.match(name):
        raise ConfigError(prefix, name, f"axis names must match {AXIS_NAME_PATTERN}", source)
    if not isinstance(table, Mapping):
        raise ConfigError(prefix, table, "must be a table", source)
    check_known(table, tuple(AXIS_KEYS), prefix + ".", source)
    own = tuple(k for k in keys("axis") if k.scope == "axis")
    for k in own:
        if k.default_doc == "required" and k.name not in table:
            raise ConfigError(f"{prefix}.{k.name}", None, "required key is missing", source)
    vals: dict[str, Any] = {}
    for k in own:
        if k.kind == "speed":  # the default depends on A and B
            a, b = vals["A"], vals["B"]
            raw = table.get(k.name, 2.0 * a / b if b > 0 else 100.0)
        elif k.kind == "pole":
            raw = table.get(k.name, default_pole)
        elif k.name in table or k.default is not None:
            raw = table.get(k.name, k.default)
        else:
            vals[k.name] = None
            continue
        vals[k.name] = parse_key(k, raw, f"{prefix}.{k.name}", source, ts)
    speed = vals["max_speed_rad_s"]
    counts_per_tick = speed * ts * vals["counts_per_rev"] / (2 * math.pi)
    if counts_per_tick > MAX_COUNTS_PER_TICK:
        raise ConfigError(f"{prefix}.max_speed_rad_s", speed, f"too fast: {counts_per_tick:.0f} "
                          f"counts per tick (limit {MAX_COUNTS_PER_TICK})", source)
    return AxisSpec(name=name, **vals,
                    faults=parse_faults(table, faults or FaultSpec(), ts, f"{prefix}.", source))


def _experiment(raw: Any, ts: float, axes: tuple[AxisSpec, ...], source: str) -> ExperimentSpec:
    """Validate the ``[experiment]`` table against the sample time and the axes."""
    if raw is None:
        raw = {}
    if not isinstance(raw, Mapping):
        raise ConfigError("experiment", raw, "must be a table", source)
    check_known(raw, tuple(EXPERIMENT_KEYS), "experiment.", source)
    vals = {k.name: parse_key(k, raw.get(k.name, k.default), f"experiment.{k.name}", source, ts)
            for k in keys("experiment") if k.kind != "steps"}
    steps_raw = raw.get("steps_rad", list(DEFAULT_STEPS_RAD))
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
    rest, hold, top, rate = vals["rest_s"], vals["step_hold_s"], vals["ramp_max"], \
        vals["ramp_rate"]
    longest = max(3 * rest + 2 * top / rate, rest + len(steps) * hold) + 10 * ts
    if longest > MAX_EXPERIMENT_S:
        raise ConfigError("experiment", f"{longest:.0f} s", f"an experiment may take at most "
                          f"{MAX_EXPERIMENT_S:g} s (shorter holds, fewer steps or a faster "
                          "ramp)", source)
    return ExperimentSpec(**vals, steps_rad=steps)


def from_mapping(data: Mapping[str, Any], source: str = "robot.toml") -> RobotSpec:
    """Build a validated RobotSpec from parsed TOML data."""
    check_known(data, (*TOP_KEYS, "axes", "experiment", "stm32"), "", source)
    top: dict[str, Any] = {}
    for k in keys("top"):
        if k.scope == "top":
            top[k.name] = parse_key(k, data.get(k.name, k.default), k.name, source,
                                     top.get("ts", 0.0))
    ts, default_pole = top.pop("ts"), top.pop("pole")
    axes_raw = data.get("axes")
    if not isinstance(axes_raw, Mapping) or not axes_raw:
        raise ConfigError("axes", axes_raw, "at least one [axes.<name>] table is required",
                          source)
    if len(axes_raw) > 8:
        raise ConfigError("axes", len(axes_raw), "at most 8 axes", source)
    faults = parse_faults(data, FaultSpec(), ts, "", source)
    axes = tuple(_axis(name, tbl, ts, default_pole, source, faults)
                 for name, tbl in axes_raw.items())
    return RobotSpec(ts_s=ts, axes=axes, **top,
                     experiment=_experiment(data.get("experiment"), ts, axes, source),
                     stm32=stm32_map.parse(data.get("stm32"), tuple(a.name for a in axes),
                                           source),
                     source=source)



def paper_robot(**top: Any) -> RobotSpec:
    """The paper's robot (Table 1) with the default pole and sample time; ``top``: top-level
    robot.toml keys on top of it (``fault_check=True``)."""
    data = {**top, "axes": {n: {"A": a, "B": b, "counts_per_rev": DEFAULT_COUNTS_PER_REV}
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
    disc = spec.discretization if discretization is None else \
        _choice(discretization, "--discretization", key("top", "discretization"), "command line")
    return replace(spec, ts_s=ts_s, axes=axes, discretization=disc)
