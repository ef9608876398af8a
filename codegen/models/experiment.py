"""A bit-exact Python model of the generated ``experiment.c`` (tests/test_experiment.py).

Written from the documented algorithm (experiment.h, codegen/experiment_data.py) on the design
data ``d["experiment"]``, with Python integers: every C intermediate is reproduced with its
modulo-2^32 wrap where the C has one.  ``exact_*`` give the mathematically exact values the
log is meant to print, to compare the integer arithmetic against.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

from .ints import MASK32 as M32
from .ints import to_int32  # noqa: F401 (the model's API)


def fmt_fixed(v: int, decimals: int) -> str:
    """v / 10^decimals, at least one digit before the point (exp_put_fixed)."""
    s = str(v & M32).rjust(decimals + 1, "0")
    return s if decimals == 0 else f"{s[:-decimals]}.{s[-decimals:]}"


def fmt_frac(frac: int, digits: int) -> str:
    """The first digits of the Q32 fraction, truncated (exp_put_frac)."""
    out = []
    for _ in range(digits):
        frac *= 10
        out.append(str(frac >> 32))
        frac &= M32
    return "".join(out)


def fmt_rad(ax: dict[str, Any], counts: int, decimals: int) -> str:
    m = abs(counts)
    v = m * ax["rad_q"] + ax["rad_round"]
    s = ax["rad_shift"]
    hi, lo = v >> 32, v & M32
    frac = ((hi << (32 - s)) & M32) | (lo >> s)
    return ("-" if counts < 0 else "") + str(hi >> s) + "." + fmt_frac(frac, decimals)


def fmt_u(x: dict[str, Any], cmd: int, top: int) -> str:
    c = min(abs(cmd), top)
    a = c * 1000
    e6 = (a // top) * 1000 + ((a % top) * 1000 + top // 2) // top
    return ("-" if cmd < 0 else "") + fmt_fixed(e6, x["u_decimals"])


def format_row(d: dict[str, Any], axis: int, tick: int, ref: int, pos: int, cmd: int) -> str:
    """exp_format_row()."""
    x = d["experiment"]
    ax = x["axes"][axis]
    t = fmt_fixed((tick * x["t"]["step"]) & M32, x["t"]["decimals"])
    return (f"{t},{fmt_rad(ax, ref, x['pos_decimals'])},{fmt_rad(ax, pos, x['pos_decimals'])},"
            f"{fmt_u(x, cmd, d['pwm_top'])}\n")


@dataclass
class Experiment:
    """exp_t and exp_tick() for one axis; feed it the 16-bit counter of every tick."""

    d: dict[str, Any]
    axis: int
    kind: int
    raw: int
    invert_encoder: bool = False
    pos_u: int = 0
    tick_n: int = 0
    phase_tick: int = 0
    pos: int = 0
    ref: int = 0
    phase_pos: int = 0
    cmd: int = 0
    phase: int = 0
    running: bool = True
    log: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.log.append(self.d["experiment"]["header"] + "\n")

    def _phases(self) -> int:
        x = self.d["experiment"]
        return 5 if self.kind == x["kinds"]["ramp"] else 1 + x["num_steps"]

    def _over(self) -> bool:
        x = self.d["experiment"]
        if self.kind == x["kinds"]["ramp"] and self.phase % 2 == 1:
            moved = abs(to_int32(self.pos - self.phase_pos))
            return (self.phase_tick > x["ramp"]["ticks"]
                    or moved >= x["ramp"]["stop_counts"])
        if self.kind == x["kinds"]["ramp"] or self.phase == 0:
            return self.phase_tick >= x["rest_ticks"]
        return self.phase_tick >= x["hold_ticks"]

    def tick(self, raw: int) -> bool:
        """One exp_tick(); returns running.  ``self.cmd`` is the signed compare driven."""
        if not self.running:
            return False
        x = self.d["experiment"]
        step = (raw - self.raw) & 0xFFFF
        self.raw = raw & 0xFFFF
        if self.invert_encoder:
            step = (-step) & 0xFFFF
        self.pos_u = (self.pos_u + step - (0x10000 if step & 0x8000 else 0)) & M32
        self.pos = to_int32(self.pos_u)
        while self._over():
            self.phase += 1
            self.phase_tick = 0
            self.phase_pos = self.pos
            if self.phase >= self._phases():
                self.running = False
                self.cmd = 0
                self.log.append("\n")
                return False
        top = self.d["pwm_top"]
        if self.kind == x["kinds"]["ramp"]:
            self.ref = 0
            if self.phase % 2 == 1:
                r = x["ramp"]
                c = min((self.phase_tick * r["inc"] + r["half"]) >> r["q"], r["max_compare"])
                self.cmd = c if self.phase == 1 else -c
            else:
                self.cmd = 0
        else:
            self.ref = 0 if self.phase == 0 else \
                x["axes"][self.axis]["step_ref_counts"][self.phase - 1]
            e = to_int32(self.ref - self.pos)
            p = x["p"]
            c = min((min(abs(e), p["e_clamp"]) * p["kq"] + p["half"]) >> p["ks"], top)
            self.cmd = -c if e < 0 else c
        self.log.append(format_row(self.d, self.axis, self.tick_n, self.ref, self.pos, self.cmd))
        self.tick_n += 1
        self.phase_tick += 1
        return True


def exact_u(cmd: int, top: int) -> Fraction:
    return Fraction(max(-top, min(top, cmd)), top)
