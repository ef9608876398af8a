"""Bit-exact model of the L298N output stage (l298n.c): a Q14 command to the bridge's pins."""

from __future__ import annotations

#: 1.0 in Q14, the command's full scale
ONE = 1 << 14


def output(cmd: int, top: int, lo: int, zero_brake: bool, invert: bool
           ) -> tuple[int, int, int, int]:
    """(compare, in1, in2, enable) from the definition in l298n.h.

    cmd: Q14 command (clamped to +-1); top: PWM compare value of full duty (timer ticks);
    lo: the smallest nonzero duty (deadband compensation, timer ticks); zero_brake: command 0
    brakes (both inputs low, enable high) instead of coasting; invert: the motor is wired
    backwards.  round(x / 2^14), ties up, as the exact rational floor((2 x + 2^14) / 2^15).
    """
    c = max(-ONE, min(ONE, cmd))
    if c == 0:
        return (top, 0, 0, 1) if zero_brake else (0, 0, 0, 0)
    lo = min(lo, top)
    compare = lo + (2 * abs(c) * (top - lo) + ONE) // (2 * ONE)
    fwd = (c > 0) != invert
    return compare, int(fwd), int(not fwd), 1
