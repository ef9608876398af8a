"""Fault-detection data: the integer thresholds of ``fault.c`` (``d["faults"]``, render input).

``fault_data(spec)`` turns each axis' :class:`climbgen.codegen.config.FaultSpec` (PWM fractions,
counts, radians, seconds) into what the C compares against, exactly and deterministically:

* command thresholds in Q14: ``ceil(duty * 2^14)`` (decimal-exact), so ``|cmd| >= threshold``
  is exactly ``|cmd| / 2^14 >= duty``;
* times in ticks of Ts: ``round(t / ts)`` ties up (:func:`climbgen.codegen.config.fault_ticks`); 0 =
  off;
* the tracking limit in Q4 counts (1/16 count): ``round(rad * counts_per_rev / (2 pi) * 16)``;
* the jump limit in counts per tick: by default the controller's speed clamp
  (:func:`climbgen.codegen.fixedpoint.dy_limit`: ``max_speed_rad_s`` per tick, rounded up).

The templates only print these numbers; the bit-exact Python model of the C is
:mod:`climbgen.codegen.models.fault`, and the meaning of every detector is in docs/faults.md.
"""

from __future__ import annotations

import math
from dataclasses import replace
from fractions import Fraction
from typing import Any

from . import fault_plausibility, fixedpoint
from .config import (DEFAULT_HOLD_TIME_S, FAULT_MAX_TICKS, AxisSpec, RobotSpec,
                     fault_ticks)

#: Q14 full scale of the command (1.0 == full PWM).
CMD_ONE = 1 << 14
#: Q4: fraction bits of the desired position theta* (1/16 count).
Q4 = 16

#: (bit, C name, short description): the fault code is the OR of the bits.
BITS: tuple[tuple[int, str, str], ...] = (
    (0x01, "STALL", "command saturated while the wheel does not move (blocked wheel, lost "
                    "encoder in counter mode)"),
    (0x02, "ENCODER_ERRORS", "invalid quadrature transitions (ISR mode: both channels changed)"),
    (0x04, "ENCODER_JUMP", "position step per tick beyond the physically possible"),
    (0x08, "RUNAWAY", "position moves persistently against a large command (miswired or "
                      "reversed encoder, motor polarity)"),
    (0x10, "TRACKING", "the tracking error theta* - position beyond the limit for too long "
                       "(overload)"),
    (0x20, "PLAUSIBILITY", "the encoder disagrees with the motion the wheel's model predicts "
                           "from the applied command (frozen or reversed encoder, blocked wheel)"),
    (0x40, "HOLD_TIMEOUT", "a holding reaction reached its time limit: the axis now brakes"),
    (0x80, "WIRING", "the power-up check found the encoder counting against the motor "
                     "(reversed encoder or motor polarity), no motion, or could not decide"),
)
#: The bits a detector sets (HOLD_TIMEOUT is set by the reaction, not a detector).
DETECTOR_BITS = BITS[:6]
#: The bit of the power-up wiring check (its reaction: fault_check_cfg[], not reaction[]).
WIRING_BIT = BITS[7]
#: After a first push that moved, the second may coast this many times the check's counts the
#: first push's way before it counts as moving against its command (its stopping distance).
CHECK_AWAY = 4
#: ... and it lasts up to this many times the check's time (it has to stop the wheel first).
CHECK_AWAY_TIME = 2
#: Number of detector bits (fault.h FAULT_DETECTORS).
DETECTORS = len(DETECTOR_BITS)
#: Reaction codes of fault.h (climbgen_fault_reaction_t), by robot.toml name.
REACTION_CODES = {"hold": 1, "hold_open_loop": 2, "brake": 3, "coast": 4}


#: Results of the power-up wiring check (fault.h climbgen_check_t), by code.
CHECK_RESULTS = ("off", "running", "passed", "reversed", "no_motion", "undecided", "aborted")


def names(code: int) -> list[str]:
    """The names of the bits set in a fault code, in bit order."""
    return [name for bit, name, _ in BITS if code & bit]


def _q14(duty: float) -> int:
    """Smallest Q14 magnitude >= duty (decimal-exact), at least 1, at most 2^14."""
    return min(CMD_ONE, max(1, math.ceil(Fraction(repr(duty)) * CMD_ONE)))


def axis_faults(axis: AxisSpec, index: int, ts: float) -> dict[str, Any]:
    """The thresholds of one axis, integers for the C and the physical values for the docs."""
    f = axis.faults
    counts_per_rad = axis.counts_per_rev / (2 * math.pi)
    jump = fixedpoint.dy_limit(axis, ts) if f.jump_counts is None else f.jump_counts
    track_q4 = max(1, int(math.floor(f.tracking_rad * counts_per_rad * Q4 + 0.5)))
    ticks = {k: fault_ticks(getattr(f, k + "_s"), ts)
             for k in ("stall_time", "runaway_time", "tracking_time", "encoder_leak")}
    hold_ticks = (min(FAULT_MAX_TICKS, fault_ticks(DEFAULT_HOLD_TIME_S, ts))
                  if f.hold_time_s is None else fault_ticks(f.hold_time_s, ts))
    return {
        "name": axis.name,
        "index": index,
        "stall_cmd_q14": _q14(f.stall_duty),
        "stall_duty": f.stall_duty,
        "stall_counts": f.stall_counts,
        "stall_ticks": ticks["stall_time"],
        "stall_time_s": f.stall_time_s,
        "runaway_cmd_q14": _q14(f.runaway_duty),
        "runaway_duty": f.runaway_duty,
        "runaway_counts": f.runaway_counts,
        "runaway_ticks": ticks["runaway_time"],
        "runaway_time_s": f.runaway_time_s,
        "jump_counts": jump,
        "jump_rad_s": round(jump / ts / counts_per_rad, 6),
        "jump_default": f.jump_counts is None,
        "encoder_errors": f.encoder_errors,
        "encoder_leak_ticks": ticks["encoder_leak"],
        "encoder_leak_s": f.encoder_leak_s,
        "tracking_q4": track_q4,
        "tracking_counts": round(track_q4 / Q4, 6),
        "tracking_rad": f.tracking_rad,
        "tracking_ticks": ticks["tracking_time"],
        "tracking_time_s": f.tracking_time_s,
        "reactions": {name: f.reaction(name) for _, name, _ in (*DETECTOR_BITS, WIRING_BIT)},
        "reaction_codes": [REACTION_CODES[f.reaction(name)] for _, name, _ in DETECTOR_BITS],
        "hold_duty": f.hold_duty,
        "hold_cmd_q14": _q14(f.hold_duty),
        "hold_time_s": round(hold_ticks * ts, 9) if f.hold_time_s is None else f.hold_time_s,
        "hold_ticks": hold_ticks,
        "hold_escape_rad": f.hold_escape_rad,
        "hold_escape_counts": min(65535, int(math.floor(f.hold_escape_rad * counts_per_rad + 0.5))),
        "model": _model(axis, index, ts),
        "check": _check(axis, ts),
    }


def _check(axis: AxisSpec, ts: float) -> dict[str, Any]:
    """The power-up wiring check (fault_check_cfg[]): two pushes of +-duty, each decided by
    ``counts`` of travel or ended after ``ticks``; the second push, after a first one that
    moved, tolerates ``away_counts`` of coasting the first push's way (CHECK_AWAY x counts) and
    lasts up to ``away_ticks`` (CHECK_AWAY_TIME x ticks)."""
    f = axis.faults
    return {
        "enabled": f.check,
        "duty": f.check_duty,
        "cmd_q14": _q14(f.check_duty),
        "counts": f.check_counts,
        "away_counts": CHECK_AWAY * f.check_counts,
        "time_s": f.check_time_s,
        "ticks": fault_ticks(f.check_time_s, ts),
        "away_ticks": min(FAULT_MAX_TICKS, CHECK_AWAY_TIME * fault_ticks(f.check_time_s, ts)),
        "reaction": f.reaction("WIRING"),
        "reaction_code": REACTION_CODES[f.reaction("WIRING")],
    }


def _model(axis: AxisSpec, index: int, ts: float) -> dict[str, Any]:
    """The plausibility plan; with the check off (window 0) the observer and the predictor
    still run, on the default window, for the open-loop hold."""
    f = axis.faults
    window_s = f.model_window_s(ts)
    check = window_s > 0
    axis = replace(axis, faults=replace(f, model_time_s=window_s if check else None))
    m = fault_plausibility.plan(axis, ts, index, f"axes.{axis.name}.")
    return {**m, "check": check, "model_time_s": window_s,
            "mismatch": f.model_mismatch, "load_duty": f.model_load_duty,
            "counts": f.model_counts, "bandwidth_rad_s": f.model_bandwidth(ts)}


def fault_data(spec: RobotSpec) -> dict[str, Any]:
    """``d["faults"]``: the fault bits and, per axis in firmware order, the thresholds."""
    return {
        "bits": [{"bit": bit, "hex": f"0x{bit:02X}", "name": name, "what": what}
                 for bit, name, what in BITS],
        "detectors": len(DETECTOR_BITS),
        "w_bits": fault_plausibility.W_BITS,
        "check_every": fault_plausibility.CHECK_EVERY,
        "w_lim": ((fault_plausibility.W_LIM_DUTY << 14) - 1) << fault_plausibility.W_BITS,
        "reactions": [{"code": c, "name": n, "c": "CLIMBGEN_REACT_" + n.upper()}
                      for n, c in REACTION_CODES.items()],
        "checks": [{"code": c, "name": n} for c, n in enumerate(CHECK_RESULTS)],
        "axes": [axis_faults(ax, i, spec.ts_s) for i, ax in enumerate(spec.axes)],
        "check_any": any(ax.faults.check for ax in spec.axes),
    }
