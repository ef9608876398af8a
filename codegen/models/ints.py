"""Integer helpers of the bit-exact models: what the C does to int32 values, on Python ints."""

from __future__ import annotations

MASK32 = (1 << 32) - 1


def to_int32(x: int) -> int:
    """x reduced modulo 2^32 into the int32 range [-2^31, 2^31) (positions may wrap)."""
    x &= MASK32
    return x - (1 << 32) if x & 0x80000000 else x


def wrapdiff32(a: int, b: int) -> int:
    """(a - b) modulo 2^32 as a signed 32-bit value, like the C helper."""
    return to_int32(a - b)


def clamp(x: int, lim: int) -> int:
    """x limited to [-lim, lim]."""
    return -lim if x < -lim else lim if x > lim else x


def rshift_round(x: int, n: int) -> int:
    """round(x / 2^n), ties towards +infinity (x + 2^(n-1), then floor); x for n = 0."""
    return (x + (1 << (n - 1))) >> n if n > 0 else x
