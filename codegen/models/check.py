"""Bit-exact Python model of the power-up wiring check of ``fault.c`` (one axis).

``CheckModel(cfg, pos)`` is the check of one axis after ``climbgen_check_start()``: ``result``
is climbgen.c's byte (climbgen_check_t), the rest ``fault_check_t``, which the C keeps in the
bytes of the idle controller state (:meth:`CheckModel.words`); ``cfg`` is one axis'
``d["faults"]["axes"][i]["check"]`` (the design data).  ``step(pos)`` advances the two
pushes with this tick's position (counts, modulo 2^32) and returns the verdict
(:data:`RUNNING` while a push goes on); ``cmd()`` is the Q14 command of the running push.
docs/faults.md explains the pushes and why each verdict is what it says.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .fault import TIMER_MAX
from .ints import wrapdiff32

#: climbgen_check_t (fault.h), by code: climbgen.codegen.fault_data.CHECK_RESULTS names them.
OFF, RUNNING, PASSED, REVERSED, NO_MOTION, UNDECIDED, ABORTED = range(7)


@dataclass
class CheckModel:
    """State and step of one axis' check, like ``fault_check_t`` / ``fault_check_step``."""

    cfg: dict[str, Any]
    pos: int = 0

    def __post_init__(self) -> None:
        self.start(self.pos)

    def start(self, pos: int) -> None:
        """``climbgen_check_start``: the forward push from ``pos`` (or OFF)."""
        on = bool(self.cfg["enabled"])
        self.result = RUNNING if on else OFF
        if on:
            self.origin = self.ext = pos
            self.timer = self.moved = 0
            self.phase = 1

    @property
    def running(self) -> bool:
        """climbgen_check() == RUNNING."""
        return self.result == RUNNING

    def abort(self) -> None:
        """Another detector latched during the check (climbgen_check_tick)."""
        if self.result == RUNNING:
            self.result = ABORTED

    def words(self) -> tuple[int, int, int]:
        """The int32 words of the controller state (acc1, acc2, pos_prev) that climbgen.c's copy
        of ``fault_check_t`` leaves in it (little-endian: start, ext, timer | phase << 16 |
        moved << 24)."""
        return (self.origin, self.ext, self.timer | self.phase << 16 | self.moved << 24)

    def cmd(self) -> int:
        """``fault_check_cmd``: +cmd forward, -cmd backward, Q14."""
        return self.cfg["cmd_q14"] if self.phase == 1 else -self.cfg["cmd_q14"]

    def _push(self, pos: int, moved: int) -> None:
        self.phase, self.origin, self.ext, self.timer, self.moved = 2, pos, pos, 0, moved

    def step(self, pos: int) -> int:
        """``fault_check_step`` without the latch: the verdict of this tick (RUNNING: none)."""
        c = self.cfg
        fwd = self.phase == 1
        with_ = wrapdiff32(pos, self.ext) if fwd else wrapdiff32(self.ext, pos)
        against = wrapdiff32(self.origin, pos) if fwd else wrapdiff32(pos, self.origin)
        away = not fwd and self.moved
        limit = c["away_counts"] if away else c["counts"]
        ticks = c["away_ticks"] if away else c["ticks"]
        verdict = RUNNING
        if with_ < 0:
            self.ext, with_ = pos, 0
        self.timer = min(TIMER_MAX, self.timer + 1)
        if with_ >= c["counts"]:
            if fwd:
                self._push(pos, 1)
            else:
                verdict = PASSED
        elif against >= limit:
            verdict = UNDECIDED if self.moved else REVERSED
        elif self.timer >= ticks:
            if fwd:
                self._push(pos, 0)
            else:
                verdict = UNDECIDED if self.moved else NO_MOTION
        self.result = verdict
        return verdict
