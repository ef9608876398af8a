"""Bit-exact Python model of the generated ``fault.c`` (one axis), for the tests.

Written from the detector definitions in docs/faults.md, not from the C: positions are
integers taken modulo 2^32, commands Q14, ``desired_q4`` theta* in Q4 counts, ``errors`` the
port's invalid-transition counter modulo 2^16.  ``FaultModel(cfg, pos, errors).update(...)``
returns what ``fault_update()`` returns and keeps the same state.  ``cfg`` is one entry of
``d["faults"]["axes"]`` (the design data).

The model also records the largest value each timer reached (:attr:`FaultModel.peak`), which
the co-simulation tests use to show how far the normal scenarios stay from every threshold.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .ints import clamp, rshift_round, wrapdiff32

STALL, ENCODER_ERRORS, ENCODER_JUMP, RUNAWAY, TRACKING = 0x01, 0x02, 0x04, 0x08, 0x10
PLAUSIBILITY, HOLD_TIMEOUT, WIRING = 0x20, 0x40, 0x80
#: Reactions (fault.h climbgen_fault_reaction_t); a larger value takes precedence.
NONE, HOLD, HOLD_OPEN_LOOP, BRAKE, COAST = 0, 1, 2, 3, 4
M32 = 0xFFFFFFFF
TIMER_MAX = 0xFFFF
Q14_ONE = 1 << 14


def mulq(x: int, c: int) -> int:
    """round(x c / 2^16), ties up."""
    return (x * c + (1 << 15)) >> 16


def gain(x: int, c: int, k: int) -> int:
    """The gain (c, k): mulq(x, c) 256^k; k = -1: floor(mulq(x, c) / 256)."""
    return mulq(x, c) * 256**k if k >= 0 else mulq(x, c) >> 8


#: round(x / 2^n), ties up; (a - b) modulo 2^32 as int32 (the shared integer helpers)
rnd, wrapdiff = rshift_round, wrapdiff32


def _inc(t: int) -> int:
    return t + 1 if t < TIMER_MAX else t


@dataclass
class FaultModel:
    """State and update of one axis' detectors, like ``fault_state_t`` / ``fault_update``."""

    cfg: dict[str, Any]
    pos: int = 0
    errors: int = 0
    stall_anchor: int = 0
    run_anchor: int = 0
    stall_timer: int = 0
    run_timer: int = 0
    track_timer: int = 0
    err_bucket: int = 0
    err_leak: int = 0
    run_dir: int = 0
    code: int = 0
    reaction: int = 0
    peak: dict[str, int] = field(default_factory=lambda: {
        "stall_ticks": 0, "runaway_ticks": 0, "runaway_back_counts": 0, "tracking_ticks": 0,
        "jump_counts": 0, "bucket": 0, "model_ratio": 0.0})

    def __post_init__(self) -> None:
        self.init(self.pos, self.errors)

    def start(self, pos: int, errors: int) -> None:
        """``fault_start``: ``init``, the check waits for the observer to settle, and the first
        window is shortened to the axis' phase."""
        self.init(pos, errors)
        self.quiet = self.cfg["model"]["settle_ticks"]
        self.len = self.cfg["model"]["first_ticks"]

    def init(self, pos: int, errors: int) -> None:
        """``fault_init``: no fault, every detector restarted at ``pos``."""
        self.pos_prev = pos
        self.stall_anchor = self.run_anchor = pos
        self.stall_timer = self.run_timer = self.track_timer = 0
        self.err_last = errors & 0xFFFF
        self.err_bucket = self.err_leak = 0
        self.run_dir = 0
        self.code = 0
        # plausibility: window observer (v0, w), the window's sums
        self.v0 = self.w = 0
        self.hv = self.hp = 0
        self.u0 = self.wq = self.wh = 0
        self.len = 0
        self._zero()
        self.resid = self.tol = 0
        # reaction
        self.reaction = NONE
        self.uh = self.lh = 0
        self.stage = self.ol_started = self.quiet = 0

    # -- the reduced model (fault_plausibility) --------------------------------------------
    def _zero(self) -> None:
        self.su = self.ssu = self.sx = self.ssx = self.pp = self.p = self.n = 0

    def _up(self, x: int) -> int:
        return x << self.cfg["model"]["frac_bits"]

    def _speed(self) -> int:
        """``fault_speed``: the model's speed now, from the window's start."""
        m = self.cfg["model"]
        nv = self.n * self.v0
        v = self.v0 - mulq(nv, m["c_b"]) + gain(self.su - self.n * self.wq, m["c_a"], m["k_a"])
        return clamp(v, m["v_lim"])

    def _restart(self) -> None:
        """``fault_restart``: a fresh window that ends where the current one would."""
        self.v0 = self._speed()
        self.len -= self.n
        self._zero()

    def _close(self, r: int) -> None:
        """``fault_close``: the window's residual corrects v0 and w."""
        m = self.cfg["model"]
        ve = (self.v0 - mulq(self._up(self.p), m["c_b"])
              + gain(self.su - self.n * self.wq, m["c_a"], m["k_a"]))
        self.v0 = clamp(ve + gain(r, m["c_lv"], m["k_lv"]), m["v_lim"])
        self.w = clamp(self.w - gain(r, m["c_lw"], m["k_lw"]), m["w_lim"])
        self.len = m["window_ticks"]
        self._zero()

    def _residual(self) -> int:
        """``fault_residual``: measured - predicted travel after n ticks of the window."""
        m = self.cfg["model"]
        n = self.n
        nv = n * self.v0
        pred = (nv - mulq(self._up(self.pp) + (nv >> 1), m["c_b"])
                + gain(self.ssu - ((self.su + self.wq * n * n) >> 1), m["c_a"], m["k_a"]))
        return self._up(self.p) - pred

    def _tolerance(self) -> int:
        """``fault_tolerance``."""
        m = self.cfg["model"]
        n = self.n
        d = self._up(self.pp) - (n * (n - 1) // 2) * self.v0
        var = gain(self.ssx, m["c_a"], m["k_a"]) + mulq(abs(d), m["c_b"])
        return m["q_tol"] + gain(var, m["c_k"], m["k_k"]) + m["load_tol"] * n * n

    def _plausibility(self, step: int, u: int, armed: bool = True) -> int:
        """One tick of the window (sums; the residual every CHECK_EVERY ticks counted back
        from the window's end); returns PLAUSIBILITY or 0."""
        m = self.cfg["model"]
        s = clamp(step, m["vmax_counts"])
        u = clamp(u, Q14_ONE)
        check = armed and bool(m["check"])
        if self.len == 0:
            self.len = m["window_ticks"]
        elif self.n >= self.len:             # the tick after a window's end
            self._close(self.sx)             # its residual, kept in sx on its last tick
        if self.n == 0:
            self.u0 = u
            self.wq = clamp(rnd(self.w, m["w_bits"]), Q14_ONE)
            self.wh += (self.wq - self.wh) >> 2
        self.su += u
        self.ssu += self.su
        self.sx += abs(u - self.u0)
        self.ssx += self.sx
        self.pp += self.p
        self.p += s
        self.n += 1
        if armed and self.quiet:
            self.quiet -= 1
            check = False
        code = 0
        check = check and (self.len - self.n) % m["check_every"] == 0
        if self.n >= self.len:               # the last tick: sx (not read again) keeps the
            self.sx = self._residual()       # residual for the close on the next tick
        if check:
            r = abs(self._residual())
            self.resid, self.tol = r, self._tolerance()   # the C skips tol for r <= q_tol
            code = PLAUSIBILITY if r > m["q_tol"] and r > self.tol else 0
            self.peak["model_ratio"] = max(self.peak["model_ratio"], r / self.tol)
        return code

    # in fault, fault.c keeps the position of detection and the hold's tick count in the
    # (then idle) stall detector's fields
    @property
    def pos_hold(self) -> int:
        """The position where the fault was detected (``stall_anchor`` in fault)."""
        return self.stall_anchor

    @property
    def hold_timer(self) -> int:
        """Ticks held (``stall_timer`` in fault)."""
        return self.stall_timer

    def _open_loop(self) -> None:
        self.reaction = HOLD_OPEN_LOOP
        self.hv, self.hp, self.uh, self.ol_started = self._speed(), 0, self.lh, 0

    def _latch(self, code: int, pos: int) -> None:
        """The reaction of a fault that latched now: the most conservative of its bits'."""
        r = NONE
        for i, react in enumerate(self.cfg["reaction_codes"]):
            if code & (1 << i):
                r = max(r, react)
        self._latch_as(r, pos)

    def raise_wiring(self, pos: int, reaction: int) -> int:
        """The power-up check's verdict latches WIRING with its own reaction (fault_check_step);
        returns the code."""
        self.code = WIRING
        self._latch_as(reaction, pos)
        return self.code

    def _latch_as(self, r: int, pos: int) -> None:
        """``fault_latch_as``: reaction ``r`` from now, the hold's start at ``pos``."""
        self.stall_timer = 0
        self.stage = self.quiet = 0
        self.stall_anchor = pos
        self.lh = clamp(self.wh, self.cfg["hold_cmd_q14"])
        self._open_loop()
        self.reaction = r
        self._restart()

    def _open_loop_step(self) -> None:
        c, m = self.cfg, self.cfg["model"]
        if self.ol_started:
            self.hv = clamp(self.hv + gain(self.uh - self.lh, m["c_a"], m["k_a"])
                            - mulq(self.hv, m["c_b"]), m["v_lim"])
            self.hp = clamp(self.hp + self.hv, m["p_lim"])
        self.ol_started = 1
        fb = rnd(m["kv"] * rnd(self.hv, m["v_shift"]) + m["kp"] * rnd(self.hp, m["p_shift"]),
                 m["k_shift"])
        self.uh = clamp(self.lh - fb, c["hold_cmd_q14"])

    def hold(self, pos: int, cmd_q14: int) -> int:
        """``fault_hold``: one tick of an axis in fault; returns the reaction in effect."""
        c = self.cfg
        if self.reaction in (HOLD, HOLD_OPEN_LOOP):
            if c["hold_ticks"] and self.hold_timer >= c["hold_ticks"]:
                self.reaction = BRAKE
                self.code |= HOLD_TIMEOUT
            else:
                if self.hold_timer:
                    step = wrapdiff(pos, self.pos_prev)
                    self.pos_prev = pos
                    # closed loop: the check runs; open loop: only the observer follows
                    bad = self._plausibility(step, cmd_q14, self.reaction == HOLD)
                    if self.reaction == HOLD and bad:
                        self.code |= bad
                        self.stage = 1
                        self._open_loop()
                    elif (self.reaction == HOLD_OPEN_LOOP and self.stage == 0
                          and c["hold_escape_counts"]
                          and abs(wrapdiff(pos, self.pos_hold)) > c["hold_escape_counts"]):
                        self.stage = 1
                        self.reaction = HOLD
                        self._restart()
                        self.quiet = self.cfg["model"]["settle_ticks"]
                self.stall_timer = _inc(self.stall_timer)
                if self.reaction == HOLD_OPEN_LOOP:
                    self._open_loop_step()
        return self.reaction

    def update(self, pos: int, desired_q4: int, cmd_q14: int, errors: int) -> int:
        """``fault_update``: one tick; returns the latched code."""
        if self.code:
            return self.code
        c = self.cfg
        mag = abs(cmd_q14)
        code = 0
        step = wrapdiff(pos, self.pos_prev)
        self.pos_prev = pos
        self.peak["jump_counts"] = max(self.peak["jump_counts"], abs(step))
        if c["jump_counts"] and abs(step) > c["jump_counts"]:
            code |= ENCODER_JUMP
        # leaky bucket of invalid transitions: add, compare, then leak
        fresh = (errors - self.err_last) & 0xFFFF
        self.err_last = errors & 0xFFFF
        self.err_bucket = min(TIMER_MAX, self.err_bucket + fresh)
        self.peak["bucket"] = max(self.peak["bucket"], self.err_bucket)
        if c["encoder_errors"] and self.err_bucket >= c["encoder_errors"]:
            code |= ENCODER_ERRORS
        if self.err_bucket == 0:
            self.err_leak = 0
        else:
            self.err_leak = _inc(self.err_leak)
            if self.err_leak >= c["encoder_leak_ticks"]:
                self.err_leak = 0
                self.err_bucket -= 1
        # stall: saturated while the wheel stays within +-stall_counts of the anchor
        if c["stall_ticks"]:
            if mag >= c["stall_cmd_q14"] and \
                    abs(wrapdiff(pos, self.stall_anchor)) <= c["stall_counts"]:
                self.stall_timer = _inc(self.stall_timer)
                self.peak["stall_ticks"] = max(self.peak["stall_ticks"], self.stall_timer)
                if self.stall_timer >= c["stall_ticks"]:
                    code |= STALL
            else:
                self.stall_timer = 0
                self.stall_anchor = pos
        # runaway: no step the commanded way for runaway_ticks, and moved against it
        if c["runaway_ticks"]:
            direction = (1 if cmd_q14 > 0 else -1) if mag >= c["runaway_cmd_q14"] else 0
            if direction == 0 or direction != self.run_dir or direction * step > 0:
                self.run_dir = direction
                self.run_anchor = pos
                self.run_timer = 0
            else:
                back = (wrapdiff(self.run_anchor, pos) if direction > 0
                        else wrapdiff(pos, self.run_anchor))
                self.run_timer = _inc(self.run_timer)
                self.peak["runaway_ticks"] = max(self.peak["runaway_ticks"], self.run_timer)
                self.peak["runaway_back_counts"] = max(self.peak["runaway_back_counts"], back)
                if self.run_timer >= c["runaway_ticks"] and back > c["runaway_counts"]:
                    code |= RUNAWAY
        # tracking: |theta* - pos| (Q4) beyond the limit
        if c["tracking_ticks"]:
            e = wrapdiff(desired_q4, (pos << 4) & M32)
            if abs(e) > c["tracking_q4"]:
                self.track_timer = _inc(self.track_timer)
                self.peak["tracking_ticks"] = max(self.peak["tracking_ticks"], self.track_timer)
                if self.track_timer >= c["tracking_ticks"]:
                    code |= TRACKING
            else:
                self.track_timer = 0
        code |= self._plausibility(step, cmd_q14)
        self.code = code
        if code:
            self._latch(code, pos)
        return code
