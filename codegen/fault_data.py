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
:mod:`climbgen.codegen.fault_model`, and the meaning of every detector is in docs/faults.md.
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Any

from . import fixedpoint
from .config import AxisSpec, RobotSpec, fault_ticks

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
)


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
    }


def fault_data(spec: RobotSpec) -> dict[str, Any]:
    """``d["faults"]``: the fault bits and, per axis in firmware order, the thresholds."""
    return {
        "bits": [{"bit": bit, "hex": f"0x{bit:02X}", "name": name, "what": what}
                 for bit, name, what in BITS],
        "axes": [axis_faults(ax, i, spec.ts_s) for i, ax in enumerate(spec.axes)],
    }
