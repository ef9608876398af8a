"""Bit-exact models of the encoder module (encoder.c), from the definitions (Gray-code order,
true movement modulo 2^32), not from the C."""

from __future__ import annotations

from .ints import to_int32

M16 = 0xFFFF
#: AB = (A << 1) | B through one forward cycle (A leads B).
FORWARD_CYCLE = (0b00, 0b10, 0b11, 0b01)
FORWARD = {(FORWARD_CYCLE[i], FORWARD_CYCLE[(i + 1) % 4]) for i in range(4)}


def quad_step(prev: int, cur: int) -> int | None:
    """+1, -1, 0, or None (invalid) for the quadrature transition prev -> cur (ISR mode)."""
    if prev == cur:
        return 0
    if (prev, cur) in FORWARD:
        return 1
    if (cur, prev) in FORWARD:
        return -1
    return None


def counter_positions(pos0: int, raw0: int, raws: list[int], invert: bool) -> list[int]:
    """Positions (int32 counts) after each raw 16-bit timer value (counter mode): each step
    read as signed 16-bit, negated when ``invert``."""
    pos, last, out = pos0, raw0, []
    for raw in raws:
        step = (raw - last) & M16
        last = raw
        if invert:
            step = (-step) & M16
        pos = to_int32(pos + (step - 0x10000 if step & 0x8000 else step))
        out.append(pos)
    return out
