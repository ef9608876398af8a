"""Bit-exact model of one axis of ``climbgen_tick()`` (climbgen.c): detectors and reactions.

The trajectory has no Python model, so the caller supplies it: ``traj_step()`` returns
``(ref_q4, desired_q4)`` of the axis' trajectory for this tick (a shadow instance of the C
module, or the values a record holds).  An axis in fault leaves its trajectory frozen; a HOLD's
reference is the position of detection in Q4 (:func:`q4`).  The
controller is :class:`climbgen.codegen.models.gpi.GpiModel` (skipped at rest, :func:`control`:
the bridge is then not written, ``TickResult.written``), the detectors and the reactions
:class:`climbgen.codegen.models.fault.FaultModel`, the power-up wiring check
:class:`climbgen.codegen.models.check.CheckModel`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from .check import PASSED, RUNNING, CheckModel
from .fault import BRAKE, COAST, HOLD, HOLD_OPEN_LOOP, FaultModel, clamp
from .gpi import GpiModel, GpiState
from .ints import to_int32

#: Bridge pins (compare, in1, in2, enable) of COAST; BRAKE is (pwm_top, 0, 0, 1).
COASTED = (0, 0, 0, 0)


@dataclass
class TickResult:
    """What one axis' tick left: the command and, if not mapped by l298n_map, the pins."""

    cmd: int
    pins: tuple[int, int, int, int] | None   # None: l298n_map(cmd)
    ref_q4: int | None                      # None: the trajectory did not step
    desired_q4: int | None
    written: bool = True                    # False: at rest, the bridge was not written


def start_rest(gpi: GpiModel, zero_brake: bool) -> None:
    """climbgen_init()'s rest flag: at rest (the zero state, command 0) if the braked bridge
    is what command 0 maps to (zero_command = brake), else the first tick steps."""
    gpi.rest = bool(zero_brake)
    gpi.rest_ref = 0


def control(gpi: GpiModel, ref_q4: int, pos: int) -> tuple[int, bool]:
    """climbgen_control(): (command, stepped).  stepped = False: at rest (the last step left
    the state unchanged with dy = 0, same reference and position), the C skips the step and
    the bridge write; the model steps anyway, which gives the same command and state."""
    ref_q4, pos = to_int32(ref_q4), to_int32(pos)
    st = gpi.state
    if ref_q4 != gpi.rest_ref:
        gpi.rest, gpi.rest_ref = False, ref_q4
        return gpi.step(ref_q4, pos), True
    if not gpi.rest or pos != st.pos_prev:
        still, acc = pos == st.pos_prev, (st.acc1, st.acc2)
        u = gpi.step(ref_q4, pos)
        gpi.rest = still and acc == (gpi.state.acc1, gpi.state.acc2)
        return u, True
    return gpi.step(ref_q4, pos), False


def q4(pos: int) -> int:
    """climbgen_q4(): pos (counts) in Q4, modulo 2^32, as int32_t."""
    return ((pos * 16 + (1 << 31)) % (1 << 32)) - (1 << 31)


def _alias(check: CheckModel, gpi: GpiModel) -> None:
    """The check's state in the bytes of the controller state (climbgen.c's memcpy)."""
    acc1, acc2, pos_prev = (to_int32(w) for w in check.words())
    gpi.state = GpiState(acc1=acc1, acc2=acc2, pos_prev=pos_prev)


def check_start(check: CheckModel, gpi: GpiModel, pos: int) -> None:
    """climbgen_check_start(): the check from ``pos`` (if configured), in the controller's
    bytes."""
    check.start(pos)
    if check.running:
        _alias(check, gpi)


def _check_tick(fault: FaultModel, gpi: GpiModel, check: CheckModel, pos: int,
                cmd_prev: int, errors: int, desired_prev: int,
                traj_step: Callable[[], tuple[int, int]]) -> TickResult | None:
    """climbgen_check_axis_tick(): the detectors, then the check's push; None when a fault
    latched (the reaction follows), else this tick's result."""
    if fault.update(pos, desired_prev, cmd_prev, errors):
        check.abort()
    else:
        verdict = check.step(pos)
        _alias(check, gpi)
        if verdict not in (RUNNING, PASSED):
            fault.raise_wiring(pos, check.cfg["reaction_code"])
    if fault.code:
        if fault.reaction == HOLD:
            gpi.reset(pos, fault.lh)
        return None
    if check.running:
        return TickResult(check.cmd(), None, None, None)
    gpi.reset(pos, 0)                       # passed: command 0 this tick, the controller next
    return TickResult(0, None, None, None)


def axis_tick(fault: FaultModel, gpi: GpiModel, pos: int, cmd_prev: int, errors: int,
              traj_step: Callable[[], tuple[int, int]], top: int,
              check: CheckModel | None = None, desired_prev: int = 0) -> TickResult:
    """One axis of the tick, as climbgen_axis_tick(): returns the new command and pins.

    ``check``: the axis' power-up check (None: as if it were off); ``desired_prev``: theta* of
    the last tick (the detectors see it while the check runs, the trajectory waits)."""
    ref = desired = None
    cmd, pins = cmd_prev, None
    if check is not None and check.running:
        r = _check_tick(fault, gpi, check, pos, cmd_prev, errors, desired_prev, traj_step)
        if r is not None:
            return r
    elif fault.code == 0:
        ref, desired = traj_step()
        if fault.update(pos, desired, cmd_prev, errors) == 0:
            u, stepped = control(gpi, ref, pos)
            return TickResult(u, None, ref, desired, stepped)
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
