"""Bit-exact Python model of the generated trajectory module (``trajectory.c``), and its exact
real-valued reference.

The integer model mirrors every C operation (Python's ``>>`` floors like ``traj_asr64``; the
sign-magnitude products truncate like ``traj_smulshr`` and ``traj_mulv``) and asserts every range
that :mod:`climbgen.codegen.trajectory_data` proves, so a test that drives it is also a test of the
proof.  Units: positions and targets in counts, references in Q4 counts (1/16 count), durations
and dwells in ticks.  :func:`exact_offsets` is the real-valued trajectory in exact rational
arithmetic, the yardstick for the error bound.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

from .. import trajectory_data as td
from .ints import to_int32

_M32 = (1 << 32) - 1
MODE_IDLE, MODE_MOVE, MODE_DWELL = 0, 1, 2


#: x modulo 2^32 as a signed 32-bit value (like ``climbgen_to_int32``, climbgen_util.h)
wrap32 = to_int32


class RangeViolation(AssertionError):
    """A value left the range that trajectory_data proves for it."""


def _check(cond: bool, what: str) -> None:
    if not cond:
        raise RangeViolation(what)


def smulshr(x: int, a: int, sh: int) -> int:
    """sgn(x) floor(|x| a / 2^sh): the C helper ``traj_smulshr`` (result must fit int64)."""
    _check(abs(x) < 1 << 63 and 0 <= a < 1 << 64 and 1 <= sh <= 127, "smulshr operands")
    p = (abs(x) * a) >> sh
    if p >= 1 << 63:          # (the messages of the hot helpers are formatted only to raise)
        raise RangeViolation(f"smulshr result 2^{p.bit_length()}")
    return -p if x < 0 else p


def mulv(b: int, v: int) -> int:
    """sgn(v) floor(b |v| / 2^16) for |b| < 2^47, |v| < 2^16 (``traj_mulv``)."""
    if abs(b) >= 1 << 47:
        raise RangeViolation(f"Horner value 2^{abs(b).bit_length()} >= 2^47")
    _check(abs(v) < 1 << 16, "time variable")
    p = (b * abs(v)) >> 16
    return -p if v < 0 else p


@dataclass(frozen=True)
class TrajConfig:
    """Everything the C gets from trajectory.h/.c for one axis (global tables + traj_cfg[i])."""

    eps: tuple[int, ...]
    queue_length: int
    max_ticks: int
    max_delta: int
    a1: int
    a1_shift: int
    a2: int
    a2_shift: int
    ff_min_ticks: int

    @property
    def degree(self) -> int:
        return len(self.eps) - 1

    @classmethod
    def from_design(cls, d: dict[str, Any], axis: str) -> "TrajConfig":
        g, a = d["trajectory"], d["axes"][axis]["trajectory"]
        return cls(eps=tuple(g["eps"]), queue_length=g["queue_length"], max_ticks=g["max_ticks"],
                   max_delta=g["max_delta_counts"], a1=a["a1"], a1_shift=a["a1_shift"],
                   a2=a["a2"], a2_shift=a["a2_shift"], ff_min_ticks=a["ff_min_ticks"])


@dataclass(frozen=True)
class MoveCoefficients:
    """Per-move data computed when a move starts (``traj_setup``)."""

    n: int
    sigma: int
    des: tuple[int, ...]
    ref: tuple[int, ...] | None     # None: no feedforward for this move

    def v(self, k: int) -> int:
        """The time variable (2k - N) 2^(16 - sigma) at tick k."""
        return (2 * k - self.n) << (16 - self.sigma)


def rho_q62(n: int, sigma: int) -> int:
    """floor(2^(62 + sigma) / n) by 16-bit long division, as the C does."""
    rem, q = (1 << sigma) - n, 0
    for _ in range(4):
        rem <<= 16
        q = (q << 16) | (rem // n)
        rem %= n
    return (1 << 62) + (q >> 2)


def setup(cfg: TrajConfig, d: int, n: int) -> MoveCoefficients:
    """Per-move coefficients for a move of d counts in n >= 2 ticks."""
    _check(2 <= n <= min(cfg.max_ticks, td.MAX_TICKS_LIMIT) and abs(d) <= cfg.max_delta,
           "move arguments")
    deg = cfg.degree
    sigma = (n - 1).bit_length()
    rho = rho_q62(n, sigma)
    mant, expo = 1 << 62, 0
    x = [0] * (deg + 3)
    for j in range(deg + 1):
        x[j] = smulshr(d * cfg.eps[j], mant, 48 - expo)
        _check(abs(x[j]) < 1 << 55, "X_j")
        p = (mant * rho) >> 62
        if p >= 1 << 63:
            p >>= 1
            expo += 1
        mant = p
    half = 1 << (td.X_FRAC_BITS - 1)
    des = tuple((x[j] + half) >> td.X_FRAC_BITS for j in range(deg + 1))
    ref = None
    if n >= cfg.ff_min_ticks:
        out = []
        for j in range(deg + 1):
            t1 = smulshr((j + 1) * x[j + 1], cfg.a1, cfg.a1_shift + sigma)
            t2 = smulshr((j + 1) * (j + 2) * x[j + 2], cfg.a2, cfg.a2_shift + 2 * sigma)
            total = x[j] + t1 + t2
            _check(abs(total) < 1 << 62, "coefficient sum")
            out.append((total + half) >> td.X_FRAC_BITS)
        ref = tuple(out)
        # T1 and T2 of the top coefficient use X_(deg+1) = X_(deg+2) = 0: the ATmega's
        # evaluation shares the first Horner product of theta* and theta_ref (traj_eval2)
        _check(ref[-1] == des[-1], "theta_ref's top coefficient differs from theta*'s")
    return MoveCoefficients(n=n, sigma=sigma, des=des, ref=ref)


def _over_limit(b: int) -> RangeViolation:
    return RangeViolation(f"Horner value 2^{abs(b).bit_length()} >= limit")


def horner(c: tuple[int, ...], v: int, limit: float = td.HORNER_LIMIT) -> int:
    """Offset in Q4 LSB: round(sum c_j (v / 2^16)^j / 2^6), evaluated as the C does; every
    Horner value must stay below ``limit`` (theta*: ``DES_HORNER_LIMIT``, the ATmega's 40 bits)."""
    b = c[-1]
    if not abs(b) < limit:
        raise _over_limit(b)
    for cj in reversed(c[:-1]):
        b = cj + mulv(b, v)
        if not abs(b) < limit:
            raise _over_limit(b)
    out = (b + (1 << (td.GUARD_BITS - 1))) >> td.GUARD_BITS
    _check(abs(out) < td.OUT_LIMIT, "output offset")
    return out


def evaluate(mc: MoveCoefficients, k: int) -> tuple[int, int]:
    """(theta* offset, theta_ref offset) in Q4 LSB at tick 0 <= k <= n, relative to 16 P0."""
    if k <= 0:
        return 0, 0
    if k >= mc.n:
        raise ValueError("k = n is the exact target, not an evaluation")
    v = mc.v(k)
    des = horner(mc.des, v, td.DES_HORNER_LIMIT)
    return des, (horner(mc.ref, v) if mc.ref is not None else des)


@dataclass
class _Move:
    target: int
    delta: int
    duration: int
    dwell: int


@dataclass
class TrajModel:
    """One axis: the queue and the current move (mirrors ``traj_state_t`` and its functions).

    The producer side (``push``, ``prepare``) and the consumer side (``step``) share only what
    the C publishes: the queue and the ``ready`` flag of the spare coefficient buffer.
    ``prepare`` is one slice of ``traj_prepare``; the coefficients of a move become visible to
    ``step`` after :func:`climbgen.codegen.trajectory_data.prep_slices` slices (1 for a 1-tick
    move).
    """

    cfg: TrajConfig
    queue: list[_Move] = field(default_factory=list)
    start: int = 0
    target: int = 0
    last: int = 0
    mode: int = MODE_IDLE
    k: int = 0
    n: int = 0
    dwell: int = 0
    dwell_left: int = 0
    coeffs: MoveCoefficients | None = None
    d: int = 0
    ready: MoveCoefficients | None = None      # the published spare buffer (None: not ready)
    ready_flag: bool = False
    slices_done: int = 0

    def init(self, pos: int) -> None:
        """traj_init: hold at pos (counts)."""
        pos = wrap32(pos)
        self.queue.clear()
        self.start = self.target = self.last = pos
        self.mode, self.k, self.n, self.dwell, self.dwell_left = MODE_IDLE, 0, 0, 0, 0
        self.coeffs = None
        self.ready, self.ready_flag, self.slices_done = None, False, 0

    def push(self, target: int, duration: int, dwell: int) -> bool:
        """traj_push: queue a move; False when rejected."""
        target, duration, dwell = wrap32(target), duration & _M32, dwell & _M32
        if len(self.queue) >= self.cfg.queue_length:
            return False
        if duration == 0 or duration > self.cfg.max_ticks:
            return False
        delta = wrap32(target - self.last)
        if abs(delta) > self.cfg.max_delta:
            return False
        self.queue.append(_Move(target, delta, duration, dwell))
        self.last = target
        return True

    def slices_needed(self, duration: int) -> int:
        """traj_prepare calls that prepare a move of ``duration`` ticks."""
        return 1 if duration < 2 else td.prep_slices(self.cfg.degree)

    def prepare(self) -> bool:
        """One slice of traj_prepare; True when it did some work."""
        if self.ready_flag or not self.queue:
            return False
        mv = self.queue[0]
        self.slices_done += 1
        if self.slices_done >= self.slices_needed(mv.duration):
            self.ready = setup(self.cfg, mv.delta, mv.duration) if mv.duration >= 2 else None
            self.ready_flag, self.slices_done = True, 0
        return True

    def prepare_all(self) -> int:
        """traj_prepare until it has nothing to do; returns the number of slices."""
        n = 0
        while self.prepare():
            n += 1
        return n

    def _start_next(self) -> None:
        mv = self.queue.pop(0)
        self.d = mv.delta
        self.start, self.target = self.target, mv.target
        self.n, self.k, self.dwell, self.dwell_left = mv.duration, 0, mv.dwell, 0
        self.mode = MODE_MOVE
        self.coeffs, self.ready, self.ready_flag = self.ready, None, False

    def step(self) -> tuple[int, int]:
        """traj_step: (returned theta_ref, *desired_q4 = theta*), both Q4, wrapped to int32."""
        out: tuple[int, int] | None = None
        if self.mode == MODE_MOVE:
            self.k += 1
            if self.k >= self.n:
                self.mode, self.dwell_left = MODE_DWELL, self.dwell
            else:
                assert self.coeffs is not None
                des, ref = evaluate(self.coeffs, self.k)
                base = self.start << 4
                out = wrap32(base + ref), wrap32(base + des)
        elif self.mode == MODE_DWELL and self.dwell_left > 0:
            self.dwell_left -= 1
        if self.mode != MODE_MOVE and self.dwell_left == 0:
            if self.ready_flag:
                self._start_next()
            else:
                self.mode = MODE_IDLE
        if out is None:
            hold = self.start if self.mode == MODE_MOVE else self.target
            out = wrap32(hold << 4), wrap32(hold << 4)
        return out

    def idle(self) -> bool:
        """traj_idle."""
        return self.mode == MODE_IDLE and not self.queue


def exact_offsets(d: int, n: int, k: int, order: int,
                  a_ticks: Fraction | None) -> tuple[Fraction, Fraction]:
    """Exact (theta*, theta_ref) offsets in Q4 LSB of a move of d counts in n ticks, at tick k.

    ``a_ticks`` = alpha / Ts (exact); None means no feedforward (theta_ref = theta*).
    """
    coeffs = td.TAU_POLYNOMIALS[order]
    tau = Fraction(k, n)
    s = sum(c * tau**i for i, c in enumerate(coeffs))
    des = 16 * d * s
    if a_ticks is None:
        return des, des
    s1 = sum(i * c * tau ** (i - 1) for i, c in enumerate(coeffs) if i >= 1)
    s2 = sum(i * (i - 1) * c * tau ** (i - 2) for i, c in enumerate(coeffs) if i >= 2)
    a = a_ticks / n
    return des, 16 * d * (s + 2 * a * s1 + a * a * s2)
