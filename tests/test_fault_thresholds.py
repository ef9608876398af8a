"""Every fault threshold of docs/faults.md, one tick on each side, on the bit-exact host build.

``fault_update()`` of the generated ``fault.c`` (host library, UBSan) is driven with chosen
inputs against the paper robot's generated ``fault_cfg[]`` table, for both axes (their jump
limits differ: 6 and 8 counts per tick).  For each comparison in a detector there is an input
exactly at the threshold and one a step beyond it, and the test names the tick the fault must
latch on (or that it never does): a ``>`` turned into ``>=`` (or ``>=`` into ``>``, ``<=``
into ``<``) anywhere in the detectors fails here, not only in the golden diff.

Thresholds (defaults, docs/faults.md): STALL |cmd| >= stall_cmd with the position within
+-stall_counts of the anchor for stall_ticks ticks; ENCODER_JUMP |step| > jump_counts;
ENCODER_ERRORS bucket >= encoder_errors, one forgotten per encoder_leak_ticks; RUNAWAY
|cmd| >= runaway_cmd, no count the commanded way for runaway_ticks and more than
runaway_counts against it; TRACKING |theta* - pos| > tracking_q4 for tracking_ticks ticks.
"""

from __future__ import annotations

import ctypes
from typing import Any

import pytest

from climbgen.codegen.fault_model import (ENCODER_ERRORS, ENCODER_JUMP, RUNAWAY, STALL, TRACKING,
                                 FaultModel)

import fwbuild
from test_faults import FaultCfg, FaultState

FULL = 16384                            # Q14 full command
Tick = tuple[int, int, int, int]        # position (counts), theta* (Q4), command (Q14), errors


@pytest.fixture(scope="module")
def detector(tmp_path_factory: pytest.TempPathFactory) -> tuple[ctypes.CDLL, list[Any]]:
    """The generated fault.c (paper robot) as a host library, and its fault_cfg[] rows."""
    tree, data = fwbuild.cached_tree(tmp_path_factory)
    lib = fwbuild.shared_lib(tree, name="libthresholds.so", extra_flags=fwbuild.UBSAN)
    lib.fault_init.argtypes = [ctypes.POINTER(FaultState), ctypes.c_int32, ctypes.c_uint16]
    lib.fault_init.restype = None
    lib.fault_update.argtypes = [ctypes.POINTER(FaultCfg), ctypes.POINTER(FaultState),
                                 ctypes.c_int32, ctypes.c_int32, ctypes.c_int16, ctypes.c_uint16]
    lib.fault_update.restype = ctypes.c_uint8
    rows = fwbuild.table(lib, "fault_cfg", FaultCfg, len(data["faults"]["axes"]))
    return lib, list(zip(rows, data["faults"]["axes"]))


def trips(lib: ctypes.CDLL, cfg: FaultCfg, ticks: list[Tick], start: int = 0) -> tuple[int, int]:
    """(first tick that latches, its code), ticks counted from 1 after fault_init at position
    ``start``; (0, 0) if none does.  The C result is also checked against
    climbgen.codegen.fault_model tick by tick."""
    s = FaultState()
    lib.fault_init(ctypes.byref(s), start, 0)
    model = FaultModel(cfg_dict(cfg), start, 0)
    for k, (pos, desired, cmd, err) in enumerate(ticks, start=1):
        code = lib.fault_update(ctypes.byref(cfg), ctypes.byref(s), pos, desired, cmd, err)
        assert code == model.update(pos, desired, cmd, err), k
        if code:
            return k, code
    return 0, 0


def cfg_dict(c: FaultCfg) -> dict[str, int]:
    """The design-data form of a fault_cfg_t row (what FaultModel takes)."""
    return {"tracking_q4": c.tracking_q4, "stall_cmd_q14": c.stall_cmd,
            "runaway_cmd_q14": c.runaway_cmd, "stall_counts": c.stall_counts,
            "stall_ticks": c.stall_ticks, "runaway_counts": c.runaway_counts,
            "runaway_ticks": c.runaway_ticks, "jump_counts": c.jump_counts,
            "encoder_errors": c.encoder_errors, "encoder_leak_ticks": c.encoder_leak_ticks,
            "tracking_ticks": c.tracking_ticks}


Axis = tuple[ctypes.CDLL, FaultCfg, dict[str, Any]]


@pytest.fixture(params=["left", "right"])
def axis(request: pytest.FixtureRequest, detector: tuple[ctypes.CDLL, list[Any]]) -> Axis:
    """(the library, one axis' fault_cfg_t row, its design data), for each axis."""
    lib, rows = detector
    row, fa = rows[["left", "right"].index(request.param)]
    return lib, row, fa


def test_the_table_holds_the_documented_defaults(axis: Axis) -> None:
    """The numbers docs/faults.md states, in the generated table (so the tests below test
    the documented thresholds)."""
    _, c, fa = axis
    assert (c.stall_cmd, c.stall_counts, c.stall_ticks) == (15565, 3, 200)
    assert (c.runaway_cmd, c.runaway_counts, c.runaway_ticks) == (8192, 20, 200)
    assert c.jump_counts == {"left": 6, "right": 8}[fa["name"]] == fa["jump_counts"]
    assert (c.encoder_errors, c.encoder_leak_ticks) == (8, 100)
    assert (c.tracking_q4, c.tracking_ticks) == (917, 500)


@pytest.mark.parametrize("sign", [1, -1])
def test_stall_command_threshold(axis: Axis, sign: int) -> None:
    lib, c, _ = axis
    n = c.stall_ticks
    assert trips(lib, c, [(0, 0, sign * c.stall_cmd, 0)] * (n + 50)) == (n, STALL)
    assert trips(lib, c, [(0, 0, sign * (c.stall_cmd - 1), 0)] * (n + 50)) == (0, 0)


@pytest.mark.parametrize("sign", [1, -1])
def test_stall_window_threshold(axis: Axis, sign: int) -> None:
    """A wheel that shakes by exactly +-stall_counts around the anchor is stalled; one count
    more restarts the window every tick."""
    lib, c, _ = axis
    n = c.stall_ticks
    at = [(sign * c.stall_counts * (k % 2), 0, FULL, 0) for k in range(1, n + 50)]
    assert trips(lib, c, at) == (n, STALL)
    beyond = [(sign * (c.stall_counts + 1) * (k % 2), 0, FULL, 0) for k in range(1, n + 50)]
    assert trips(lib, c, beyond) == (0, 0)


def test_stall_time_threshold(axis: Axis) -> None:
    """stall_ticks - 1 saturated ticks, one free tick (the anchor moves on), again: no trip;
    stall_ticks in a row: trips on exactly that tick."""
    lib, c, _ = axis
    n = c.stall_ticks
    short = [(0, 0, FULL, 0)] * (n - 1) + [(0, 0, 0, 0)]
    assert trips(lib, c, short * 3) == (0, 0)
    assert trips(lib, c, [(0, 0, 0, 0)] + [(0, 0, FULL, 0)] * n) == (n + 1, STALL)


@pytest.mark.parametrize("sign", [1, -1])
def test_jump_threshold(axis: Axis, sign: int) -> None:
    lib, c, _ = axis
    j = c.jump_counts
    walk = [(sign * j * k, 0, 0, 0) for k in range(1, 40)]      # j counts every tick
    assert trips(lib, c, walk) == (0, 0)
    assert trips(lib, c, [(0, 0, 0, 0), (sign * j, 0, 0, 0), (sign * (2 * j + 1), 0, 0, 0)]) \
        == (3, ENCODER_JUMP)


def test_encoder_error_count_threshold(axis: Axis) -> None:
    lib, c, _ = axis
    lim = c.encoder_errors
    assert trips(lib, c, [(0, 0, 0, lim - 1)] * 1000) == (0, 0)
    assert trips(lib, c, [(0, 0, 0, 0)] * 5 + [(0, 0, 0, lim)]) == (6, ENCODER_ERRORS)


def test_encoder_error_leak_threshold(axis: Axis) -> None:
    """lim - 1 errors at tick 1: the bucket forgets one at tick 1 + leak_ticks - 1, after the
    compare of that tick.  One more error up to that tick trips; from the next tick on it
    takes two."""
    lib, c, _ = axis
    lim, leak = c.encoder_errors, c.encoder_leak_ticks

    def burst(at: int, extra: int) -> list[Tick]:
        return [(0, 0, 0, lim - 1)] * (at - 1) + [(0, 0, 0, lim - 1 + extra)] * 5

    assert trips(lib, c, burst(leak, 1)) == (leak, ENCODER_ERRORS)
    assert trips(lib, c, burst(leak + 1, 1)) == (0, 0)
    assert trips(lib, c, burst(leak + 1, 2)) == (leak + 1, ENCODER_ERRORS)


def _away(dir_: int, cmd: int, back: int, n: int) -> list[Tick]:
    """Command ``dir_ * cmd`` from tick 1; the wheel moves 1 count per tick against it until
    it is ``back`` counts away from where the command began, then stands still."""
    return [(-dir_ * min(k - 1, back), 0, dir_ * cmd, 0) for k in range(1, n + 1)]


@pytest.mark.parametrize("dir_", [1, -1])
def test_runaway_command_threshold(axis: Axis, dir_: int) -> None:
    lib, c, _ = axis
    r, far = c.runaway_ticks, c.runaway_counts + 30
    assert trips(lib, c, _away(dir_, c.runaway_cmd, far, r + 50)) == (r + 1, RUNAWAY)
    assert trips(lib, c, _away(dir_, c.runaway_cmd - 1, far, r + 50)) == (0, 0)


@pytest.mark.parametrize("dir_", [1, -1])
def test_runaway_distance_threshold(axis: Axis, dir_: int) -> None:
    """Exactly runaway_counts against the command is allowed (a braking wheel), one more
    trips as soon as the time has run; standing still is not a count the commanded way."""
    lib, c, _ = axis
    r, lim = c.runaway_ticks, c.runaway_counts
    assert trips(lib, c, _away(dir_, c.runaway_cmd, lim, 3 * r)) == (0, 0)
    assert trips(lib, c, _away(dir_, c.runaway_cmd, lim + 1, 3 * r)) == (r + 1, RUNAWAY)


def test_runaway_time_threshold(axis: Axis) -> None:
    """Running away from tick 1 trips at tick runaway_ticks + 1 (tick 1 only notes the
    command); one count the commanded way at tick runaway_ticks restarts the time there."""
    lib, c, _ = axis
    r = c.runaway_ticks
    pos, ticks = 0, []
    for k in range(1, 3 * r):
        pos += 1 if k == r else -1 if k > 1 else 0
        ticks.append((pos, 0, c.runaway_cmd, 0))
    assert trips(lib, c, ticks) == (2 * r, RUNAWAY)
    assert trips(lib, c, ticks[:r - 1] + [(-r, 0, c.runaway_cmd, 0)] * 2) == (r + 1, RUNAWAY)


@pytest.mark.parametrize("sign", [1, -1])
def test_tracking_threshold(axis: Axis, sign: int) -> None:
    lib, c, _ = axis
    t, q = c.tracking_ticks, c.tracking_q4
    assert trips(lib, c, [(0, sign * q, 0, 0)] * (t + 50)) == (0, 0)
    assert trips(lib, c, [(0, sign * (q + 1), 0, 0)] * (t + 50)) == (t, TRACKING)
    # the same away from 0 (pos in counts, theta* in Q4 counts)
    assert trips(lib, c, [(-37, -37 * 16 + sign * q, 0, 0)] * (t + 50), -37) == (0, 0)
    assert trips(lib, c, [(-37, -37 * 16 + sign * (q + 1), 0, 0)] * (t + 50), -37) == \
        (t, TRACKING)
    gap = [(0, sign * (q + 1), 0, 0)] * (t - 1) + [(0, 0, 0, 0)]
    assert trips(lib, c, gap * 3) == (0, 0)
