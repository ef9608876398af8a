"""The one table of keys: robot.toml's and a scenario file's; scope, unit, type, default,
range and meaning of each.

:data:`KEYS` drives everything that knows a key: the defaults of the frozen specs in
codegen/config.py, the range checks and their one-line messages (``config.parse_key``,
``config.check_known``; sim/scenarios.py uses the same two for a scenario file, and
codegen/stm32_map.py the known keys of ``[stm32]``, whose pins and timers it checks itself),
the ``climbgen --help`` and ``climbgen sim --help`` key lists (:data:`TOP_KEYS`,
:data:`AXIS_KEYS`, :data:`EXPERIMENT_KEYS`, :data:`STM32_KEYS`, :data:`STM32_AXIS_KEYS`,
:data:`SCENARIO_KEYS`: key -> (unit, default, range) text, :func:`help_lines`) and the key
tables of README.md and docs/faults.md (:func:`markdown`, kept in step by ``make docs-keys``;
tests/test_config_keys.py fails when they drift).  Units are in the table; times are seconds
and become ticks of ts (rounded, ties up).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: Fastest allowed pole, as a fraction of the sample rate: ``|pole| * ts <= MAX_POLE_TS``.
#: With four poles at p and the controller pole at -(4p + B), |p|*Ts = 0.2 already puts the
#: controller pole near |c_a|*Ts = 0.8; beyond it the discrete design no longer resembles the
#: continuous one (Tustin warps the poles by tens of percent) and one encoder count moves the
#: command by several times full scale.
MAX_POLE_TS = 0.2
#: Slowest allowed pole (rad/s).  Slower poles give gains too small to represent in 16 bits.
MIN_POLE_ABS = 1.0
#: Sample time limits, s.
TS_MIN_S = 1e-5
TS_MAX_S = 0.1
#: Longest fault timer, ticks (the C keeps them in uint16_t).
FAULT_MAX_TICKS = 65535
#: Longest plausibility window, ticks (uint8_t in the C).
MODEL_MAX_TICKS = 255
#: Default plausibility window (s); when the key is absent it is limited to
#: MODEL_DEFAULT_TICKS ticks of ts (FaultSpec.model_window_s), so that any allowed ts works.
DEFAULT_MODEL_TIME_S = 0.024
#: Default observer / open-loop hold bandwidth, rad/s, limited to MODEL_BANDWIDTH_TS / ts
#: (FaultSpec.model_bandwidth), so that any allowed ts works.
DEFAULT_MODEL_BANDWIDTH_RAD_S = 50.0
MODEL_BANDWIDTH_TS = 0.2
#: Range of the default window, ticks: the shortest allowed window ... the longest one that is
#: a multiple of the 4-tick check period within MODEL_MAX_TICKS.
MODEL_DEFAULT_TICKS = (2, 252)
#: Default longest hold (s); fault_data limits it to FAULT_MAX_TICKS ticks of ts.
DEFAULT_HOLD_TIME_S = 30.0
#: Fault reactions (docs/faults.md), in precedence order: when several bits latch in one tick
#: the later one in this tuple wins.
REACTIONS = ("hold", "hold_open_loop", "brake", "coast")
#: Largest travel of the power-up check, counts (it moves at most a few times this).
CHECK_MAX_COUNTS = 1000
#: Fastest encoder reading the speed clamp may allow, counts per tick.
MAX_COUNTS_PER_TICK = 1000

#: Where a key may stand.  robot.toml: the top level, an ``[axes.<name>]`` table, both (a
#: top-level value for every axis that an axis table overrides), the ``[experiment]`` table,
#: ``[stm32.<family>]`` and ``[stm32.<family>.axes.<name>]`` (the Cortex-M port's timers and
#: pins, checked by codegen/stm32_map.py).  A scenario file (sim/scenarios.py): its top level,
#: ``[plant]``, ``[plant.axes.<name>]``, each ``[[moves]]`` and each ``[[faults]]`` table.
SCOPES = ("top", "axis", "both", "experiment", "stm32", "stm32_axis",
          "scenario", "plant", "plant_axis", "move", "fault")
#: Where each scope's keys stand, as a field name prefix (``<name>``: the table's own name).
PREFIXES = {"top": "", "axis": "axes.<name>.", "both": "", "experiment": "experiment.",
            "stm32": "stm32.<family>.", "stm32_axis": "stm32.<family>.axes.<name>.",
            "scenario": "", "plant": "plant.", "plant_axis": "plant.axes.<name>.",
            "move": "moves[].", "fault": "faults[]."}
#: Kinds of a key that hold a table or a list of tables: known keys, but no row of their own.
STRUCTURE_KINDS = ("table", "list")


@dataclass(frozen=True)
class Key:
    """One robot.toml key.

    Attributes:
        name: the TOML key.
        scope: one of :data:`SCOPES`.
        unit: unit of the value ("-" for none, "bool").
        kind: how it is parsed: ``number``, ``integer``, ``bool``, ``choice`` (one of
            ``choices``; ``integer`` ones are integers first), ``time`` (a fault time: 0 = off
            where ``off`` is set, else 1 ... FAULT_MAX_TICKS ticks of ts), ``window`` (the
            plausibility window, checked against ts by ``config.check_model_time``), ``ts``,
            ``pole``, ``speed`` (max_speed_rad_s), ``steps`` (a list of steps, rad), ``text``
            (a string), ``timer``, ``pin``, ``pins`` (stm32_map checks them against the
            family's part), ``table`` / ``list`` (:data:`STRUCTURE_KINDS`).
        default: the value when the key is absent (None: required, computed or inherited;
            ``default_doc`` says which).
        lo, hi, lo_open: the range of a number (``lo < x`` when ``lo_open``, else ``lo <= x``;
            None: no limit on that side).
        hi_ts: the upper limit is ``hi_ts / ts``.
        choices: the allowed values of a ``choice``.
        integer: a ``choice`` of integers (parsed as an integer first).
        off: a ``time`` that 0 turns off, and the word for it ("off", "no limit").
        attr: the field of the spec it fills (FaultSpec, AxisSpec, RobotSpec, ExperimentSpec;
            default: the key's name; "" for the reactions, which fill FaultSpec.reactions).
        doc: what it means (the text after the range in --help and the tables).
        default_doc, range_doc: the text of the default / range where it is not the value.
        message: the error text of a ``choice`` (default "must be one of a | b") or a ``text``
            (default "must be a non-empty string").
    """

    name: str
    scope: str
    unit: str
    kind: str
    default: Any = None
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_ts: float | None = None
    choices: tuple[Any, ...] = ()
    integer: bool = False
    off: str = ""
    attr: str = ""
    doc: str = ""
    default_doc: str = ""
    range_doc: str = ""
    message: str = ""

    def __post_init__(self) -> None:
        if self.scope not in SCOPES:
            raise ValueError(f"key {self.name}: scope {self.scope!r} is not one of {SCOPES}")
        if not self.attr and self.scope != "both":  # a field of the same name
            object.__setattr__(self, "attr", self.name)

    def high(self, ts: float) -> float | None:
        """The upper limit at sample time ``ts`` (s)."""
        return self.hi_ts / ts if self.hi_ts is not None else self.hi

    def default_text(self) -> str:
        """The default as the docs show it."""
        return self.default_doc or _value_text(self.default)

    def range_text(self) -> str:
        """The allowed values as the docs show it (ASCII), with the meaning after a colon."""
        rng = self.range_doc or _range(self)
        return f"{rng}: {self.doc}" if self.doc and rng else rng or self.doc


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e7 else f"{x:g}"


def _value_text(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return _num(v)
    if isinstance(v, tuple):
        return "[" + ", ".join(_num(x) for x in v) + "]"
    return str(v)


def _range(k: Key) -> str:
    if k.kind == "bool":
        return "true | false"
    if k.kind == "choice":
        return " | ".join(map(str, k.choices))
    if k.kind == "time":
        lo = "1 tick" if k.off else "1"
        rng = f"{lo} ... {FAULT_MAX_TICKS} ticks"
        return f"0 ({k.off}) or {rng}" if k.off else rng
    if k.kind == "window":
        return f"0 (off) or 2 ... {MODEL_MAX_TICKS} ticks"
    lo = "" if k.lo is None else f"{_num(k.lo)} {'<' if k.lo_open else '<='} "
    hi = f" <= {_num(k.hi_ts)}/ts" if k.hi_ts is not None else \
        "" if k.hi is None else f" <= {_num(k.hi)}"
    return f"{lo}x{hi}" if lo or hi else ""


def _fault(name: str, unit: str, kind: str, default: Any, **kw: Any) -> Key:
    return Key(name, "both", unit, kind, default, attr=kw.pop("attr", name[len("fault_"):]),
               **kw)


#: Default reaction per fault bit: closed-loop hold where the encoder is still trusted, the
#: model-based open-loop hold where it is not.  Every default keeps the paper robot on the wall.
_REACTION_DEFAULTS = (("STALL", "hold"), ("ENCODER_ERRORS", "hold_open_loop"),
                      ("ENCODER_JUMP", "hold_open_loop"), ("RUNAWAY", "hold_open_loop"),
                      ("TRACKING", "hold"), ("PLAUSIBILITY", "hold_open_loop"),
                      ("WIRING", "brake"))

KEYS: tuple[Key, ...] = (
    # ---- top level -----------------------------------------------------------------------
    # (ts first: the checks of the keys after it depend on it)
    Key("ts", "top", "s", "ts", 0.001, TS_MIN_S, TS_MAX_S, attr="ts_s",
        range_doc=f"{TS_MIN_S:g} <= ts <= {TS_MAX_S:g}".replace("e-0", "e-"), doc="sample time"),
    Key("pole", "top", "rad/s", "pole", -50.0,
        range_doc=f"-{MAX_POLE_TS}/ts <= pole <= -{_num(MIN_POLE_ABS)}",
        doc="the quadruple closed-loop pole of every axis"),
    Key("discretization", "top", "-", "choice", "tustin", choices=("tustin", "exact"),
        message="must be 'tustin' or 'exact'"),
    Key("pwm_top", "top", "timer ticks", "integer", 799, 15, 65535),
    Key("pwm_frequency_hz", "top", "Hz", "number", 20000.0, 100.0, 100000.0),
    Key("zero_command", "top", "-", "choice", "brake", choices=("brake", "coast"),
        doc="what the L298N does at command 0"),
    Key("min_duty", "top", "PWM fraction", "number", 0.0, 0.0, 0.5, default_doc="0 (off)",
        doc="deadband compensation: nonzero commands start at this duty"),
    Key("feedforward", "top", "bool", "bool", True,
        doc="flatness feedforward theta* + 2a theta*' + a^2 theta*''"),
    Key("trajectory_order", "top", "-", "choice", 10, choices=(10, 5), integer=True,
        doc="Bezier polynomial order"),
    Key("queue_length", "top", "moves", "integer", 8, 1, 64, doc="motion queue per axis"),
    # ---- per axis ([axes.<name>]) --------------------------------------------------------
    Key("A", "axis", "rad/s^2 per PWM", "number", None, 0.0, 1e5, True, default_doc="required",
        doc="plant gain"),
    Key("B", "axis", "1/s", "number", None, 0.0, 1e3, default_doc="required", doc="plant pole"),
    Key("counts_per_rev", "axis", "counts", "integer", None, 16, 1 << 20, default_doc="required",
        doc="encoder counts per wheel revolution (4x decoding, after the gearbox)"),
    Key("pole", "axis", "rad/s", "pole", None, default_doc="top-level pole",
        range_doc="as top-level pole"),
    Key("max_speed_rad_s", "axis", "rad/s", "speed", None, 0.0, None, True,
        default_doc="2*A/B (or 100 if B = 0)",
        doc=f"at most {MAX_COUNTS_PER_TICK} counts per tick; faster readings are clamped"),
    Key("invert_encoder", "axis", "bool", "bool", False, doc="count the encoder backwards"),
    Key("invert_motor", "axis", "bool", "bool", False,
        doc="swap IN1/IN2 (motor wired backwards)"),
    Key("min_duty", "axis", "PWM fraction", "number", None, 0.0, 0.5,
        default_doc="top-level min_duty",
        doc="this wheel's deadband compensation (identify writes its static friction)"),
    # ---- fault detection (docs/faults.md): top level and per axis ------------------------
    _fault("fault_stall_duty", "PWM fraction", "number", 0.95, lo=0.0, hi=1.0, lo_open=True,
           doc="|command| >= x is saturated"),
    _fault("fault_stall_counts", "counts", "integer", 3, lo=0, hi=10000,
           doc="'not moving' = within x counts"),
    _fault("fault_stall_time_s", "s", "time", 0.2, off="off"),
    _fault("fault_runaway_duty", "PWM fraction", "number", 0.5, lo=0.0, hi=1.0, lo_open=True,
           doc="|command| >= x is large"),
    _fault("fault_runaway_counts", "counts", "integer", 20, lo=0, hi=10000,
           doc="wrong-way travel that trips"),
    _fault("fault_runaway_time_s", "s", "time", 0.2, off="off",
           doc="must exceed the longest braking"),
    _fault("fault_jump_counts", "counts per tick", "integer", None, lo=0, hi=32767,
           default_doc="max_speed_rad_s per tick, rounded up", doc="0 = off"),
    _fault("fault_encoder_errors", "invalid transitions", "integer", 8, lo=0, hi=65535,
           doc="0 = off (ISR mode)"),
    _fault("fault_encoder_leak_s", "s per forgotten error", "time", 0.1),
    _fault("fault_tracking_rad", "rad", "number", 0.3, lo=0.0, hi=100.0, lo_open=True,
           doc="|theta* - position|"),
    _fault("fault_tracking_time_s", "s", "time", 0.5, off="off"),
    *(_fault(f"fault_reaction_{bit.lower()}", "-", "choice", r, choices=REACTIONS, attr="",
             doc=f"the reaction to {bit}") for bit, r in _REACTION_DEFAULTS),
    _fault("fault_hold_duty", "PWM fraction", "number", 0.9, lo=0.0, hi=1.0, lo_open=True,
           doc="command limit of a hold"),
    _fault("fault_hold_time_s", "s", "time", None, off="no limit",
           default_doc=f"{_num(DEFAULT_HOLD_TIME_S)} (at most {FAULT_MAX_TICKS} ticks)",
           doc="then brake + HOLD_TIMEOUT"),
    _fault("fault_hold_escape_rad", "rad", "number", 0.05, lo=0.0, hi=10.0,
           doc="0 = never; encoder travel that ends an open-loop hold"),
    _fault("fault_model_time_s", "s", "window", None,
           default_doc=f"{_num(DEFAULT_MODEL_TIME_S)} (within {MODEL_DEFAULT_TICKS[0]} ... "
                       f"{MODEL_DEFAULT_TICKS[1]} ticks)",
           doc="plausibility window, rounded up to a multiple of 4 ticks (at most 252); "
               "0: the model only serves the open-loop hold"),
    _fault("fault_model_mismatch", "-", "number", 0.35, lo=0.0, hi=1.0,
           doc="tolerated relative error of A and B"),
    _fault("fault_model_load_duty", "PWM fraction", "number", 0.5, lo=0.0, hi=2.0,
           doc="tolerated load change within a window"),
    _fault("fault_model_counts", "counts", "number", 1.5, lo=0.0, hi=100.0, lo_open=True,
           doc="fixed tolerance (quantization, observer error)"),
    _fault("fault_model_bandwidth_rad_s", "rad/s", "number", None, lo=1.0,
           hi_ts=MODEL_BANDWIDTH_TS,
           default_doc=f"{_num(DEFAULT_MODEL_BANDWIDTH_RAD_S)} (at most "
                       f"{_num(MODEL_BANDWIDTH_TS)}/ts)",
           doc="observer and open-loop hold"),
    _fault("fault_check", "bool", "bool", False,
           doc="the power-up wiring check before the first move; off: not compiled in"),
    _fault("fault_check_duty", "PWM fraction", "number", 0.5, lo=0.0, hi=1.0, lo_open=True,
           doc="the pushes' duty; above the holding duty plus the friction"),
    _fault("fault_check_counts", "counts", "integer", 4, lo=1, hi=CHECK_MAX_COUNTS,
           doc="the travel that decides a push (N)"),
    _fault("fault_check_time_s", "s", "time", 0.05,
           doc="the longest push (the backward push after a moving forward one: twice)"),
    # ---- [experiment] (the firmware's identification experiments, docs/identify.md) -----
    Key("kp", "experiment", "PWM per count", "number", 0.005, 0.0, 1.0, True,
        doc="P gain of the step experiment"),
    Key("ramp_rate", "experiment", "PWM/s", "number", 0.02, 0.001, 0.05,
        doc="open-loop ramp slope"),
    Key("ramp_max", "experiment", "PWM fraction", "number", 0.2, 0.02, 1.0,
        doc="end of the ramp"),
    Key("ramp_stop_counts", "experiment", "counts", "integer", 100, 15, 1_000_000,
        doc="the ramp ends once the wheel moved this far"),
    Key("rest_s", "experiment", "s", "number", 1.0, 0.1, 60.0,
        doc="u = 0 before/after each ramp, before the steps"),
    Key("step_hold_s", "experiment", "s", "number", 1.0, 0.1, 60.0,
        doc="hold of each reference step"),
    Key("steps_rad", "experiment", "rad", "steps", (1.0, -2.0, 1.5, -0.5, -1.0, 1.0, -0.8, 0.4),
        range_doc="2..64 relative steps, 0 < |step| <= 100, both signs, each at least one "
                  "count"),
)


# ---- [stm32.<family>] (codegen/stm32_map.py; the Cortex-M port's README.md) -----------------
_STM32_KEYS: tuple[Key, ...] = (
    Key("pwm_timer", "stm32", "-", "timer", "TIM1",
        range_doc="a 4-channel timer of the family: G0 TIM1-TIM3, F1 TIM1-TIM4, F4 TIM1-TIM5; "
                  "not an encoder timer"),
    Key("axes", "stm32", "-", "table", doc="one [stm32.<family>.axes.<name>] table per axis"),
    Key("pwm_pin", "stm32_axis", "pin", "pin",
        default_doc="channel n+1 of pwm_timer (TIM1: PA8, PA9, PA10, PA11)",
        range_doc="a pin of a pwm_timer channel; one channel per axis"),
    Key("encoder_timer", "stm32_axis", "-", "timer",
        default_doc="G0/F1 TIM2, TIM3, TIM4; F4 TIM5, TIM3, TIM4, TIM2",
        range_doc="an encoder-mode timer of the family other than pwm_timer, one per axis"),
    Key("encoder_pins", "stm32_axis", "[A, B]", "pins",
        default_doc="first CH1, CH2 pins of encoder_timer (F4 fourth axis: PA15, PB3)",
        range_doc="a CH1 pin and a CH2 pin of encoder_timer"),
    Key("dir_pins", "stm32_axis", "[IN1, IN2]", "pins",
        default_doc="PB12/PB13, PB14/PB15, PB0/PB1, PB8/PB9",
        range_doc="GPIO pins of ports A/B the part has, not reserved (PA2 log TX, PA13/PA14 "
                  "SWD; F1 also PA15/PB3/PB4 JTAG), each pin used once"),
)

# ---- scenario files (sim/scenarios.py; `climbgen sim --scenario FILE`) -------------------------
#: Fault kinds of a scenario's [[faults]] and, per kind, its own keys and modes (first: default).
FAULT_KINDS = ("stall", "encoder_lost", "encoder_miswired", "tracking", "wiring")
FAULT_KIND_KEYS: dict[str, tuple[str, ...]] = {
    "stall": (), "encoder_lost": ("mode", "jump_counts"), "encoder_miswired": ("mode",),
    "tracking": ("torque_nm",), "wiring": ("mode",)}
FAULT_MODES: dict[str, tuple[str, ...]] = {
    "stall": ("",), "encoder_lost": ("freeze", "jump"), "encoder_miswired": ("reversed", "shorted"),
    "tracking": ("",), "wiring": ("encoder_reversed", "motor_reversed")}
#: Keys of a [[faults]] table of every kind but ``wiring`` (there from power-up).
FAULT_TIMES = ("at_s", "until_s", "clear_s")
#: Longest scenario and latest event, s.
SCENARIO_MAX_S = 3600.0

_SCENARIO_KEYS: tuple[Key, ...] = (
    Key("name", "scenario", "-", "text", default_doc="the file name",
        range_doc="letters, digits and _ . + -, not starting with a dot or a dash, at most 64 "
                  "characters", doc="names <name>.png and <name>.csv in --out"),
    Key("description", "scenario", "-", "text", default_doc="the file's path",
        doc="the plot's title and the messages name it"),
    Key("duration_s", "scenario", "s", "number", None, 0.0, SCENARIO_MAX_S, True,
        default_doc="required", doc="simulated time; at least until the last move arrives"),
    Key("feedforward", "scenario", "bool", "bool", True, doc="the firmware's flatness feedforward"),
    Key("encoder", "scenario", "-", "choice", choices=("counter", "isr"),
        default_doc="isr if a fault needs it, else counter",
        doc="a 16-bit counter per tick, or every A/B edge through the ISR decoder"),
    Key("plant", "scenario", "-", "table"),
    Key("moves", "scenario", "-", "list"),
    Key("faults", "scenario", "-", "list"),
    Key("disturbances", "plant", "bool", "bool", True, doc="friction, gravity, adhesion"),
    Key("inclination_deg", "plant", "deg", "number", 90.0, 0.0, 90.0, doc="90 = vertical wall"),
    Key("heading_deg", "plant", "deg", "number", 0.0, -360.0, 360.0, doc="0 = straight up"),
    Key("payload_kg", "plant", "kg", "number", 0.0, 0.0, 20.0, doc="added to the robot mass"),
    Key("axes", "plant", "-", "table"),
    Key("A", "plant_axis", "rad/s^2 per PWM", "number", None, 0.0, 1e5, True,
        default_doc="the design's", doc="reduced-model A of the physical wheel"),
    Key("B", "plant_axis", "1/s", "number", None, 0.0, 1e3, default_doc="the design's",
        doc="reduced-model B of the physical wheel"),
    Key("static_duty", "plant_axis", "PWM fraction", "number", None, 0.0, 0.5,
        default_doc="the plant's", doc="break-away friction"),
    Key("coulomb_duty", "plant_axis", "PWM fraction", "number", None, 0.0, 0.5,
        default_doc="the plant's", doc="sliding friction"),
    Key("target_rad", "move", "rad", "number", None, -5000.0, 5000.0, default_doc="required",
        doc="relative to the start position"),
    Key("duration_s", "move", "s", "number", None, 0.0, 60.0, True, default_doc="required"),
    Key("dwell_s", "move", "s", "number", 0.0, 0.0, SCENARIO_MAX_S, doc="rest after the move"),
    Key("axis", "move", "-", "text", default_doc="every axis", doc="the one axis that moves",
        message="must be an axis name"),
    Key("start_s", "move", "s", "number", None, 0.0, SCENARIO_MAX_S, default_doc="at once",
        doc="not queued before this time"),
    Key("kind", "fault", "-", "choice", choices=FAULT_KINDS, default_doc="required"),
    Key("axis", "fault", "-", "text", default_doc="required", doc="the faulty axis",
        message="must be an axis name"),
    Key("at_s", "fault", "s", "number", None, 0.0, SCENARIO_MAX_S, default_doc="required",
        doc="the fault appears (not for wiring)"),
    Key("until_s", "fault", "s", "number", None, 0.0, SCENARIO_MAX_S, default_doc="never",
        range_doc=f"at_s < x <= {_num(SCENARIO_MAX_S)}", doc="the cause goes away"),
    Key("clear_s", "fault", "s", "number", None, 0.0, SCENARIO_MAX_S, default_doc="never",
        range_doc=f"at_s < x <= {_num(SCENARIO_MAX_S)}",
        doc="the harness calls host_fault_clear(axis)"),
    Key("mode", "fault", "-", "text", default_doc="the kind's first",
        range_doc="; ".join(f"{k}: {' | '.join(m)}" for k, m in FAULT_MODES.items() if m[0])),
    Key("jump_counts", "fault", "counts", "integer", 1000, -32767, 32767,
        doc="nonzero; encoder_lost with mode = jump"),
    Key("torque_nm", "fault", "N m", "number", -0.5, -20.0, 20.0,
        doc="tracking: the external load at the wheel (negative pulls down the wall)"),
)

KEYS += _STM32_KEYS + _SCENARIO_KEYS


def keys(scope: str) -> tuple[Key, ...]:
    """The keys of one table: ``top`` and ``axis`` include the ``both`` (fault) keys."""
    return tuple(k for k in KEYS if k.scope == scope or (k.scope == "both"
                                                          and scope in ("top", "axis")))


def key(scope: str, name: str) -> Key:
    """The key ``name`` of ``scope`` (KeyError if there is none)."""
    for k in keys(scope):
        if k.name == name:
            return k
    raise KeyError(f"{scope}.{name}")


def names(scope: str) -> tuple[str, ...]:
    """The names of the keys of one table, tables and lists included (the known keys)."""
    return tuple(k.name for k in keys(scope))


def _texts(scope: str) -> dict[str, tuple[str, str, str]]:
    return {k.name: (k.unit, "top-level " + k.name if scope == "axis" and k.scope == "both"
                     else k.default_text(), k.range_text())
            for k in keys(scope) if k.kind not in STRUCTURE_KINDS}


def help_lines(texts: dict[str, tuple[str, str, str]], indent: int) -> list[str]:
    """One ``--help`` line per key of ``texts`` (key -> (unit, default, range)), indented by
    ``indent`` spaces, the key padded to column 24."""
    return [f"{' ' * indent}{k:<{24 - indent}} {unit}; default {default}; {rng}"
            for k, (unit, default, rng) in texts.items()]


#: key -> (unit, default, range) of each table, for ``--help`` and the tests.
TOP_KEYS = _texts("top")
AXIS_KEYS = _texts("axis")
EXPERIMENT_KEYS = _texts("experiment")
FAULT_KEYS = {k.name: TOP_KEYS[k.name] for k in KEYS if k.scope == "both"}
STM32_KEYS = _texts("stm32")
STM32_AXIS_KEYS = _texts("stm32_axis")
#: scope -> its keys' texts, for the scenario file's key list (``climbgen sim --help``)
SCENARIO_KEYS = {scope: _texts(scope) for scope in ("scenario", "plant", "plant_axis", "move",
                                                    "fault")}
#: Default reaction per fault bit name (STALL, ..., PLAUSIBILITY, WIRING).
DEFAULT_REACTIONS: dict[str, str] = {bit: key("top", f"fault_reaction_{bit.lower()}").default
                                     for bit, _ in _REACTION_DEFAULTS}


# ---- the docs' tables -----------------------------------------------------------------------

_MD = (("<=", "≤"), (">=", "≥"), ("...", "…"), ("|", "\\|"))
#: the marker lines around a generated table in a markdown file
BEGIN = "<!-- generated by `make docs-keys` from codegen/config_keys.py: {name} -->"
END = "<!-- end of generated table -->"


def _md(text: str) -> str:
    for a, b in _MD:
        text = text.replace(a, b)
    return text


def _row(label: str, k: Key, default: str) -> str:
    return f"| {label} | {_md(k.unit)} | {_md(default)} | {_md(k.range_text())} |"


def markdown(name: str) -> str:
    """The generated table ``name``: ``config``, ``stm32``, ``scenario`` (README) or
    ``faults`` (README, docs/faults.md)."""
    rows = ["| key | unit | default | range |", "|---|---|---|---|"]
    if name == "config":
        rows += [_row(f"`{k.name}`", k, k.default_text()) for k in KEYS if k.scope == "top"]
        rows += [_row(f"`axes.<name>.{k.name}`", k, k.default_text())
                 for k in KEYS if k.scope == "axis"]
        rows.append("| `fault_*` (top level or per axis) | see \"Faults\" | | fault detection "
                    "thresholds and reactions |")
        rows += [_row(f"`experiment.{k.name}`", k, k.default_text())
                 for k in KEYS if k.scope == "experiment"]
    elif name == "faults":
        rows += [_row(f"`{k.name}`", k, k.default_text()) for k in KEYS if k.scope == "both"]
    elif name in _SCOPE_TABLES:
        rows += [_row(f"`{PREFIXES[k.scope]}{k.name}`", k, k.default_text()) for k in KEYS
                 if k.scope in _SCOPE_TABLES[name] and k.kind not in STRUCTURE_KINDS]
    else:
        raise KeyError(name)
    return "\n".join(rows) + "\n"


#: the tables that are one row per key of their scopes, in order
_SCOPE_TABLES = {"stm32": ("stm32", "stm32_axis"),
                 "scenario": ("scenario", "plant", "plant_axis", "move", "fault")}
#: the files that hold each generated table, relative to the repository
TABLE_FILES = {"config": ("README.md",), "faults": ("README.md", "docs/faults.md"),
               "stm32": ("README.md",), "scenario": ("README.md",)}


def refresh(text: str) -> str:
    """``text`` with every generated table replaced by its current rendering."""
    for name in TABLE_FILES:
        begin = BEGIN.format(name=name)
        while begin in text:
            head, rest = text.split(begin, 1)
            if END not in rest:
                raise ValueError(f"{begin} without {END}")
            _old, tail = rest.split(END, 1)
            text = head + "\x00" + tail
        text = text.replace("\x00", f"{begin}\n{markdown(name)}{END}")
    return text

