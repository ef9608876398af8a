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

STALL, ENCODER_ERRORS, ENCODER_JUMP, RUNAWAY, TRACKING = 0x01, 0x02, 0x04, 0x08, 0x10
M32 = 0xFFFFFFFF
TIMER_MAX = 0xFFFF


def wrapdiff(a: int, b: int) -> int:
    """(a - b) modulo 2^32 as a signed 32-bit value."""
    d = (a - b) & M32
    return d - (1 << 32) if d & 0x80000000 else d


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
    peak: dict[str, int] = field(default_factory=lambda: {
        "stall_ticks": 0, "runaway_ticks": 0, "runaway_back_counts": 0, "tracking_ticks": 0,
        "jump_counts": 0, "bucket": 0})

    def __post_init__(self) -> None:
        self.init(self.pos, self.errors)

    def init(self, pos: int, errors: int) -> None:
        """``fault_init``: no fault, every detector restarted at ``pos``."""
        self.pos_prev = pos
        self.stall_anchor = self.run_anchor = pos
        self.stall_timer = self.run_timer = self.track_timer = 0
        self.err_last = errors & 0xFFFF
        self.err_bucket = self.err_leak = 0
        self.run_dir = 0
        self.code = 0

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
        self.code = code
        return code
