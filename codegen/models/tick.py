"""Bit-exact model of one axis of ``climbgen_tick()`` (climbgen.c): detectors and reactions.

The trajectory has no Python model, so the caller supplies it: ``traj_step()`` returns
``(ref_q4, desired_q4)`` of the axis' trajectory for this tick (a shadow instance of the C
module, or the values a record holds).  An axis in fault leaves its trajectory frozen; a HOLD's
reference is the position of detection in Q4 (:func:`q4`).  The
controller is :class:`codegen.models.gpi.GpiModel`, the detectors and the reactions
:class:`codegen.models.fault.FaultModel`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from .fault import BRAKE, COAST, HOLD, HOLD_OPEN_LOOP, FaultModel, clamp
from .gpi import GpiModel

#: Bridge pins (compare, in1, in2, enable) of COAST; BRAKE is (pwm_top, 0, 0, 1).
COASTED = (0, 0, 0, 0)


@dataclass
class TickResult:
    """What one axis' tick left: the command and, if not mapped by l298n_map, the pins."""

    cmd: int
    pins: tuple[int, int, int, int] | None   # None: l298n_map(cmd)
    ref_q4: int | None                      # None: the trajectory did not step
    desired_q4: int | None


def q4(pos: int) -> int:
    """climbgen_q4(): pos (counts) in Q4, modulo 2^32, as int32_t."""
    return ((pos * 16 + (1 << 31)) % (1 << 32)) - (1 << 31)


def axis_tick(fault: FaultModel, gpi: GpiModel, pos: int, cmd_prev: int, errors: int,
              traj_step: Callable[[], tuple[int, int]], top: int) -> TickResult:
    """One axis of the tick, as climbgen_axis_tick(): returns the new command and pins."""
    ref = desired = None
    cmd, pins = cmd_prev, None
    if fault.code == 0:
        ref, desired = traj_step()
        if fault.update(pos, desired, cmd_prev, errors) == 0:
            return TickResult(gpi.step(ref, pos), None, ref, desired)
        if fault.reaction == HOLD:
            gpi.reset(pos, fault.lh)
    before = fault.reaction
    r = fault.hold(pos, cmd_prev)
    if r == HOLD and before != r:
        gpi.reset(pos, fault.lh)
    if r == HOLD:
        ref = desired = q4(fault.pos_hold)
        cmd = clamp(gpi.step(ref, pos), fault.cfg["hold_cmd_q14"])
    elif r == HOLD_OPEN_LOOP:
        cmd = fault.uh
    elif r == COAST:
        cmd, pins = 0, COASTED
    else:
        assert r == BRAKE
        cmd, pins = 0, (top, 0, 0, 1)
    return TickResult(cmd, pins, ref, desired)
