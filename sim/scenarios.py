"""Co-simulation scenarios: the paper's experiments built in, user scenarios from TOML.

A scenario is a list of moves per axis (target angle relative to the start, duration, dwell),
a total duration, the plant's disturbances and parameter overrides, and whether the firmware's
flatness feedforward is on.  Built in (section 5 of the paper):

* ``case1-bezier``: 0 -> pi/3 in 0.3 s (Figure 7, Bezier);
* ``case1-step``: a pi/3 step (Figure 7, step) — a one-tick move, whose polynomial is flat at both
  ends, so the controller sees a pure step with no feedforward;
* ``case2``: 0 -> pi/3 in 0.8 s (Figure 8);
* ``case3``: three moves of pi/3 up and three down, 0.8 s each, back to 0 (Figure 9).

Scenario file (TOML)::

    name = "heavy-climb"          # optional, default: the file name
    duration_s = 4.0              # simulated time, s (0 < d <= 3600)
    feedforward = true            # optional, default true
    [plant]                       # optional
    disturbances = true           # friction, gravity, adhesion on/off
    inclination_deg = 90          # wall inclination, 90 = vertical
    heading_deg = 0               # 0 = climbing straight up
    payload_kg = 0.5              # added to the robot mass
    [plant.axes.left]             # optional: the plant's truth differs from the design
    A = 170.0                     # rad/s^2 per PWM (reduced model of the physical plant)
    B = 12.0                      # 1/s
    static_duty = 0.08            # break-away friction, PWM fraction
    coulomb_duty = 0.05           # sliding friction, PWM fraction
    [[moves]]                     # in order; 'axis' limits a move to one axis
    target_rad = 1.0472           # relative to the start position
    duration_s = 0.8
    dwell_s = 0.2
    start_s = 1.0                 # optional: not queued before this time (default: at once)
    [[faults]]                    # optional fault injection (docs/faults.md)
    kind = "stall"                # stall | encoder_lost | encoder_miswired | tracking
    axis = "left"
    at_s = 0.3                    # the fault appears (s after t = 0)
    until_s = 0.9                 # optional: the cause goes away
    clear_s = 1.0                 # optional: the harness calls host_fault_clear(axis)

Fault kinds and their own keys:

* ``stall``: the wheel is mechanically blocked (``Plant.set_locked``).
* ``encoder_lost``: ``mode = "freeze"`` (default; the counter stops) or ``"jump"`` (the counter
  jumps by ``jump_counts`` once and keeps that offset; counter input only).
* ``encoder_miswired``: ``mode = "reversed"`` (default; A and B swapped from at_s on: the count
  runs backwards from where it was) or ``"shorted"`` (A and B tied together: only invalid
  transitions reach the decoder; needs the ISR input, see ``encoder``).
* ``tracking``: a heavy external load, ``torque_nm`` at the wheel (default -0.5, negative pulls
  down the wall) (``Plant.set_external_torque``).
* ``wiring``: miswired from power-up (no ``at_s``, ``until_s``, ``clear_s``), what the firmware's
  power-up check (robot.toml ``fault_check``) is for: ``mode = "encoder_reversed"`` (default; A
  and B swapped: the count runs backwards) or ``"motor_reversed"`` (the motor's leads swapped:
  IN1 and IN2 reach the bridge the other way round).

``encoder = "counter" | "isr"`` (top level, optional) chooses how the encoder reaches the firmware:
a 16-bit counter value per tick (default) or every A/B edge through the firmware's 4x ISR decoder
(default when a fault needs it).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from climbgen.codegen.config import ConfigError, RobotSpec, check_known, parse_key
from climbgen.codegen.config_keys import (FAULT_KIND_KEYS, FAULT_MODES, FAULT_TIMES,
                                          STRUCTURE_KINDS, key, keys, names)
from climbgen.codegen.trajectory_data import MAX_DELTA_COUNTS, max_ticks

STEP_RAD = math.pi / 3
#: A scenario's name names its output files (<name>.png, <name>.csv in --out): a plain file
#: name, no directory part, not hidden.
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}$")
#: the plant parameters a scenario may override per axis (``[plant.axes.<name>]``)
PLANT_AXIS_KEYS: tuple[str, ...] = names("plant_axis")


@dataclass(frozen=True)
class Move:
    """One move: to ``target_rad`` (relative to the start) in ``duration_s``, then dwell."""

    target_rad: float
    duration_s: float
    dwell_s: float = 0.0
    axis: str | None = None
    start_s: float | None = None


ENCODER_INPUTS: tuple[str, ...] = key("scenario", "encoder").choices


@dataclass(frozen=True)
class Fault:
    """One injected fault (times in s after t = 0; see the module docstring)."""

    kind: str
    axis: str
    at_s: float
    until_s: float | None = None
    clear_s: float | None = None
    mode: str = ""
    jump_counts: int = 1000
    torque_nm: float = -0.5

    def needs_isr(self) -> bool:
        """A fault that only exists on the A/B lines (the decoder must see the edges)."""
        return self.kind == "encoder_miswired" and self.mode == "shorted"

    def at_power_up(self) -> bool:
        """A wiring fault: there from power-up (before the pre-roll), never removed."""
        return self.kind == "wiring"

    def needs_counter(self) -> bool:
        """A fault that only exists as a counter value (edges cannot jump)."""
        return self.kind == "encoder_lost" and self.mode == "jump"

    def describe(self) -> dict[str, Any]:
        """JSON-ready description for metrics.json."""
        out: dict[str, Any] = {"kind": self.kind, "axis": self.axis, "at_s": self.at_s,
                               "until_s": self.until_s, "clear_s": self.clear_s}
        if self.mode:
            out["mode"] = self.mode
        if self.kind == "encoder_lost" and self.mode == "jump":
            out["jump_counts"] = self.jump_counts
        if self.kind == "tracking":
            out["torque_nm"] = self.torque_nm
        return out


@dataclass(frozen=True)
class PlantSetup:
    """Disturbances and parameter overrides of the plant for one scenario."""

    disturbances: bool = True
    inclination_deg: float = 90.0
    heading_deg: float = 0.0
    payload_kg: float = 0.0
    #: per-axis overrides of the plant's truth: (axis, key, value) with key in PLANT_AXIS_KEYS
    axis_overrides: tuple[tuple[str, str, float], ...] = ()

    def overrides_for(self, axis: str) -> dict[str, float]:
        """The plant overrides of one axis as a dict."""
        return {k: v for a, k, v in self.axis_overrides if a == axis}


@dataclass(frozen=True)
class Scenario:
    """A complete co-simulation experiment."""

    name: str
    description: str
    duration_s: float
    moves: tuple[Move, ...]
    feedforward: bool = True
    plant: PlantSetup = field(default_factory=PlantSetup)
    faults: tuple[Fault, ...] = ()
    encoder: str = "counter"

    def moves_for(self, axis: str) -> tuple[Move, ...]:
        """The moves that apply to ``axis``."""
        return tuple(m for m in self.moves if m.axis in (None, axis))

    def faults_for(self, axis: str) -> tuple[Fault, ...]:
        """The faults injected into ``axis``."""
        return tuple(f for f in self.faults if f.axis == axis)


def _case3() -> tuple[Move, ...]:
    up = [Move(STEP_RAD * (i + 1), 0.8, 0.4) for i in range(3)]
    down = [Move(STEP_RAD * (2 - i), 0.8, 0.4) for i in range(3)]
    return tuple(up + down)


BUILTIN: dict[str, Scenario] = {
    "case1-bezier": Scenario("case1-bezier", "0 -> pi/3 in 0.3 s (paper Figure 7, Bezier)",
                             1.0, (Move(STEP_RAD, 0.3, 0.0),)),
    "case1-step": Scenario("case1-step", "a pi/3 step (paper Figure 7, step input)",
                           1.0, (Move(STEP_RAD, 0.001, 0.0),)),
    "case2": Scenario("case2", "0 -> pi/3 in 0.8 s (paper Figure 8)",
                      1.5, (Move(STEP_RAD, 0.8, 0.0),)),
    "case3": Scenario("case3", "three moves of pi/3 up, three down, 0.8 s each (Figure 9)",
                      7.8, _case3()),
}


#: The fault-injection experiments (``climbgen sim --scenario faults``): the case-2 move, or a
#: longer climb, with one fault on one axis; the other axis must carry on undisturbed.
_CLIMB = Move(STEP_RAD, 0.8, 0.0)
#: Every fault scenario runs at least HOLD_S past the fault, so that the reaction's hold is seen.
HOLD_S = 10.5
FAULT_BUILTIN: dict[str, Scenario] = {
    "fault-stall": Scenario(
        "fault-stall", "left wheel blocked during the case-2 move, freed at 1 s, cleared at "
        "11 s, moved back", 12.5, (_CLIMB, Move(0.0, 0.8, 0.0, start_s=11.3)),
        faults=(Fault("stall", "left", 0.3, until_s=1.0, clear_s=11.0),)),
    "fault-encoder-lost": Scenario(
        "fault-encoder-lost", "left encoder stops counting during the case-2 move",
        0.3 + HOLD_S, (_CLIMB,), faults=(Fault("encoder_lost", "left", 0.3, mode="freeze"),)),
    "fault-encoder-jump": Scenario(
        "fault-encoder-jump", "left encoder counter jumps by 1000 counts", 0.3 + HOLD_S,
        (_CLIMB,), faults=(Fault("encoder_lost", "left", 0.3, mode="jump", jump_counts=1000),)),
    "fault-encoder-reversed": Scenario(
        "fault-encoder-reversed", "right encoder A/B swapped during the case-2 move",
        0.3 + HOLD_S, (_CLIMB,),
        faults=(Fault("encoder_miswired", "right", 0.3, mode="reversed"),)),
    "fault-encoder-shorted": Scenario(
        "fault-encoder-shorted", "right encoder A and B shorted (ISR decoding)", 0.3 + HOLD_S,
        (_CLIMB,), faults=(Fault("encoder_miswired", "right", 0.3, mode="shorted"),),
        encoder="isr"),
    "fault-tracking": Scenario(
        "fault-tracking", "a 0.5 N m load on the left wheel during a 4 rad climb in 2 s",
        0.2 + HOLD_S, (Move(4.0, 2.0, 0.0),),
        faults=(Fault("tracking", "left", 0.2, torque_nm=-0.5),)),
}


#: The power-up check experiments (``climbgen sim --scenario checks``; the firmware needs
#: ``fault_check = true``): the case-2 move queued at t = 0, with one axis miswired from
#: power-up, on the vertical wall.
CHECK_BUILTIN: dict[str, Scenario] = {
    "check-encoder-reversed": Scenario(
        "check-encoder-reversed", "right encoder A/B swapped from power-up, case-2 move", 1.5,
        (_CLIMB,), faults=(Fault("wiring", "right", 0.0, mode="encoder_reversed"),)),
    "check-motor-reversed": Scenario(
        "check-motor-reversed", "left motor leads swapped from power-up, case-2 move", 1.5,
        (_CLIMB,), faults=(Fault("wiring", "left", 0.0, mode="motor_reversed"),)),
}


def _values(scope: str, table: Mapping[str, Any], prefix: str, source: str,
            only: tuple[str, ...] | None = None) -> dict[str, Any]:
    """The keys of one ``scope`` table of the key table (codegen/config_keys.py), or of its keys
    ``only``: an unknown key or a missing required one is refused, each value is checked as its
    key says (text: a non-empty string), and an absent key with a default gets it."""
    known = names(scope) if only is None else only
    check_known(table, known, prefix, source)
    out: dict[str, Any] = {}
    for k in keys(scope):
        if k.name not in known:
            continue
        field_name = prefix + k.name
        if k.name not in table:
            if k.default_doc == "required":
                raise ConfigError(field_name, None, "required key is missing", source)
            if k.default is not None:
                out[k.name] = k.default
            continue
        raw = table[k.name]
        if k.kind in STRUCTURE_KINDS:
            out[k.name] = raw
        elif k.kind == "text":
            if not isinstance(raw, str) or not raw:
                raise ConfigError(field_name, raw, k.message or "must be a non-empty string",
                                  source)
            out[k.name] = raw
        else:
            out[k.name] = parse_key(k, raw, field_name, source)
    return out


def _table(raw: Any, field_name: str, source: str) -> Mapping[str, Any]:
    if not isinstance(raw, Mapping):
        raise ConfigError(field_name, raw, "must be a table", source)
    return raw


def from_mapping(data: Mapping[str, Any], source: str, default_name: str) -> Scenario:
    """Validate parsed TOML into a Scenario (keys: the key table's scenario scopes)."""
    top = _values("scenario", data, "", source)
    name = top.get("name", default_name)
    if not NAME_RE.match(name):
        raise ConfigError("name", name, "must be a plain file name (it names <name>.png and "
                          "<name>.csv in --out): letters, digits and _ . + -, not starting with "
                          "a dot or a dash, at most 64 characters", source)
    duration = top["duration_s"]
    pt = _values("plant", _table(top.get("plant", {}), "plant", source), "plant.", source)
    overrides: list[tuple[str, str, float]] = []
    axes_tbl = pt.get("axes", {})
    if not isinstance(axes_tbl, Mapping):
        raise ConfigError("plant.axes", axes_tbl, "must be a table of [plant.axes.<name>]",
                          source)
    for axis_name, tbl in axes_tbl.items():
        prefix = f"plant.axes.{axis_name}."
        tbl = _table(tbl, prefix[:-1], source)
        check_known(tbl, PLANT_AXIS_KEYS, prefix, source)
        overrides += [(axis_name, k, parse_key(key("plant_axis", k), v, prefix + k, source))
                      for k, v in tbl.items()]        # in file order
    plant = PlantSetup(disturbances=pt["disturbances"], inclination_deg=pt["inclination_deg"],
                       heading_deg=pt["heading_deg"], payload_kg=pt["payload_kg"],
                       axis_overrides=tuple(overrides))
    raw_moves = top.get("moves", [])
    if not isinstance(raw_moves, list) or not raw_moves:
        raise ConfigError("moves", raw_moves, "at least one [[moves]] table is required", source)
    moves = [Move(**_values("move", _table(m, f"moves[{i}]", source), f"moves[{i}].", source))
             for i, m in enumerate(raw_moves)]
    faults = _faults(top.get("faults", []), source)
    # an event after the end of the simulation would silently never happen
    for i, f in enumerate(faults):
        if f.at_s >= duration:
            raise ConfigError(f"faults[{i}].at_s", f.at_s, f"must be < duration_s = {duration:g} "
                              "(the fault would never be injected)", source)
    for i, m in enumerate(moves):
        if m.start_s is not None and m.start_s >= duration:
            raise ConfigError(f"moves[{i}].start_s", m.start_s, f"must be < duration_s = "
                              f"{duration:g} (the move would never start)", source)
    _check_moves_fit(moves, duration, source)
    encoder = _encoder_input(top.get("encoder"), faults, source)
    return Scenario(name=name, description=top.get("description", source),
                    duration_s=duration, moves=tuple(moves), feedforward=top["feedforward"],
                    plant=plant, faults=faults, encoder=encoder)


def moves_end_s(moves: Sequence[Move], axis: str | None) -> tuple[float, int]:
    """(time the last move of ``axis`` reaches its target, s; its index) when the moves run
    back to back as the firmware's queue runs them (each after the previous one's dwell, or at
    its ``start_s``, whichever is later); ``axis`` None: every move, "" (no axis' name): only
    the moves without an ``axis``, which every axis makes."""
    t, end, last = 0.0, 0.0, -1
    for i, m in enumerate(moves):
        if axis is not None and m.axis not in (None, axis):
            continue
        if m.start_s is not None:
            t = max(t, m.start_s)
        end, last = t + m.duration_s, i
        t = end + m.dwell_s
    return end, last


def _check_moves_fit(moves: Sequence[Move], duration: float, source: str) -> None:
    """A scenario must last until its last move has arrived (else the co-simulation would cut
    the move and report a mid-move error as the final error)."""
    # "" names no axis: the moves every axis makes
    for axis in ["", *sorted({m.axis for m in moves if m.axis is not None})]:
        end, last = moves_end_s(moves, axis)
        if end > duration + 1e-9:
            who = f" of axis {axis}" if axis else ""
            raise ConfigError("duration_s", duration, f"shorter than its moves: moves[{last}]"
                              f"{who} ends at {end:g} s; make duration_s >= {end:g}", source)


def _faults(raw: Any, source: str) -> tuple[Fault, ...]:
    """Validate the ``[[faults]]`` tables."""
    if not isinstance(raw, list):
        raise ConfigError("faults", raw, "must be a list of [[faults]] tables", source)
    out = []
    for i, f in enumerate(raw):
        prefix = f"faults[{i}]."
        f = _table(f, f"faults[{i}]", source)
        kind = parse_key(key("fault", "kind"), f.get("kind"), prefix + "kind", source)
        wiring = kind == "wiring"
        vals = _values("fault", f, prefix, source,
                       only=("kind", "axis", *(() if wiring else FAULT_TIMES),
                             *FAULT_KIND_KEYS[kind]))
        at = vals.setdefault("at_s", 0.0)
        for later in ("until_s", "clear_s"):
            if later in vals and vals[later] <= at:
                raise ConfigError(prefix + later, f[later], f"must be > at_s = {at:g}", source)
        modes = FAULT_MODES[kind]
        mode = vals.setdefault("mode", modes[0])
        if mode not in modes:
            raise ConfigError(prefix + "mode", mode, "must be one of " + " | ".join(modes),
                              source)
        if "jump_counts" in f:
            if mode != "jump":
                raise ConfigError(prefix + "jump_counts", f["jump_counts"],
                                  'only with mode = "jump"', source)
            if vals["jump_counts"] == 0:
                raise ConfigError(prefix + "jump_counts", f["jump_counts"],
                                  "must be a nonzero integer", source)
        out.append(Fault(**vals))
    return tuple(out)


def _encoder_input(raw: Any, faults: tuple[Fault, ...], source: str) -> str:
    """``encoder``: the default follows the faults; a contradiction is an error."""
    isr = any(f.needs_isr() for f in faults)
    counter = any(f.needs_counter() for f in faults)
    if isr and counter:
        raise ConfigError("faults", "shorted + jump",
                          "a shorted encoder needs the ISR input, a jump the counter input: "
                          "put them in separate scenarios", source)
    if raw is None:
        return "isr" if isr else "counter"
    if raw not in ENCODER_INPUTS:
        raise ConfigError("encoder", raw, "must be one of " + " | ".join(ENCODER_INPUTS), source)
    if (raw == "counter" and isr) or (raw == "isr" and counter):
        raise ConfigError("encoder", raw, "contradicts a fault: shorted needs 'isr', "
                          "jump needs 'counter'", source)
    return str(raw)


def check_limits(scenario: Scenario, spec: RobotSpec) -> None:
    """Raise ConfigError for a move the firmware's trajectory would reject (traj_push).

    Targets are rounded to counts and durations to ticks as the co-simulation does; a move may
    change the target by at most MAX_DELTA_COUNTS counts and last at most max_ticks(ts) ticks.
    Without this check the co-simulation would offer the move again every tick and never run it.
    """
    ts = spec.ts_s
    n_max = max_ticks(ts)
    for ax in spec.axes:
        kc = ax.counts_per_rev / (2 * math.pi)
        prev = 0
        for j, m in enumerate(scenario.moves):
            if m.axis not in (None, ax.name):
                continue
            ticks = max(1, int(round(m.duration_s / ts)))
            if ticks > n_max:
                raise ConfigError(f"moves[{j}].duration_s", m.duration_s,
                                  f"{ticks} ticks at ts = {ts:g} s: a move lasts at most "
                                  f"{n_max} ticks ({n_max * ts:g} s)", scenario.description)
            target = int(round(m.target_rad * kc))
            if abs(target - prev) > MAX_DELTA_COUNTS:
                raise ConfigError(f"moves[{j}].target_rad", m.target_rad,
                                  f"axis {ax.name} moves {target - prev} counts from the "
                                  f"previous target; a move covers at most {MAX_DELTA_COUNTS} "
                                  f"counts ({MAX_DELTA_COUNTS / kc:.6g} rad)",
                                  scenario.description)
            prev = target


def load(name_or_path: str) -> Scenario:
    """A built-in scenario by name (paper or fault injection), or a scenario TOML file."""
    if name_or_path in BUILTIN:
        return BUILTIN[name_or_path]
    if name_or_path in FAULT_BUILTIN:
        return FAULT_BUILTIN[name_or_path]
    if name_or_path in CHECK_BUILTIN:
        return CHECK_BUILTIN[name_or_path]
    path = Path(name_or_path)
    if not path.exists():
        raise ConfigError("--scenario", name_or_path,
                          f"neither a built-in scenario ({', '.join([*BUILTIN, *FAULT_BUILTIN, *CHECK_BUILTIN])})"
                          " nor a file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8").removeprefix("\ufeff"))
    except IsADirectoryError:
        raise ConfigError("--scenario", name_or_path, "is a directory, not a TOML file") from None
    except UnicodeDecodeError:
        raise ConfigError("--scenario", name_or_path, "is not UTF-8 text") from None
    except OSError as exc:
        raise ConfigError("--scenario", name_or_path,
                          f"cannot be read ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("--scenario", name_or_path, f"malformed TOML: {exc}") from None
    return from_mapping(data, str(path), path.stem)
