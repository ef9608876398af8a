"""Control tick (climbgen.c) through the host port, bit-exact against Python models.

Per tick and axis the C must give: position = the encoder model of the counters, reference and
desired = what the trajectory module returns for the same pushes (a shadow instance of it, run
beside the tick in the same library), fault code = climbgen.codegen.models.fault.FaultModel of
(position, desired, previous command), command = climbgen.codegen.models.gpi.GpiModel of (reference, position) while there
is no fault, and from the tick a fault latches the reaction (climbgen.codegen.models.tick: hold,
open-loop hold, brake, coast; moves are rejected), outputs = the L298N model of the command or the
pins of the reaction.  The trajectory itself is
not modelled here, so the test holds for the real module as well as for the test stand-in.
"""

from __future__ import annotations

import ctypes
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from climbgen.codegen.fixedpoint import FixedPointPlan, Term
from climbgen.codegen.models.check import CheckModel
from climbgen.codegen.models.fault import FaultModel
from climbgen.codegen.models.gpi import GpiModel
from climbgen.codegen.models.tick import axis_tick, check_start, start_rest

import fwbuild
from climbgen.codegen.models.encoder import M16
from climbgen.codegen.models.ints import to_int32 as wrap32
from climbgen.codegen.models.l298n import output as l298n_model

SHADOW = r"""
#include "trajectory.h"
/* A second trajectory instance per axis, fed the same pushes as the tick's (test only). */
static traj_state_t shadow[CLIMBGEN_NUM_AXES];
void shadow_init(uint8_t i, int32_t pos) { traj_init(&shadow[i], pos); }
/* like the host port's main loop: every pending preparation completes after a push or a tick */
static void shadow_prepare(uint8_t i)
{
    while (traj_prepare(&traj_cfg[i], &shadow[i]) != 0U) {
    }
}
uint8_t shadow_push(uint8_t i, int32_t target, uint32_t duration, uint32_t dwell)
{
    uint8_t queued = traj_push(&shadow[i], target, duration, dwell);
    shadow_prepare(i);
    return queued;
}
int32_t shadow_step(uint8_t i, int32_t *desired)
{
    int32_t ref = traj_step(&traj_cfg[i], &shadow[i], desired);
    shadow_prepare(i);
    return ref;
}
uint8_t shadow_idle(uint8_t i) { return traj_idle(&shadow[i]); }
"""


def plan_of(axis: dict[str, Any]) -> FixedPointPlan:
    """The FixedPointPlan of one axis, from its design data."""
    f = axis["fixed_point"]

    def term(key: str) -> Term:
        return Term(f[key]["coef"], f[key]["k"])

    return FixedPointPlan(q_w=f["q_w"], s=f["s"], q_v=f["q_v"], e_max=f["e_max"],
                          dy_max=f["dy_max"], lam=f["lam"], gamma1=term("gamma1"),
                          gamma2=term("gamma2"), alpha=term("alpha"), m0=term("m0"),
                          t0=term("t0"), e_clamp_transparent=f["e_clamp_transparent"],
                          bounds=dict(axis["bounds"]))


class Harness:
    """The C library and the models side by side."""

    def __init__(self, lib: ctypes.CDLL, data: dict[str, Any]) -> None:
        self.lib = lib
        self.data = data
        self.names = data["axis_order"]
        self.n = len(self.names)
        fw = data["firmware"]
        self.top = data["pwm_top"]
        self.lo = [int(a["min_compare"]) for a in fw["axes"]]
        self.brake = bool(fw["zero_brake"])
        self.invert_motor = [bool(a["invert_motor"]) for a in fw["axes"]]
        self.invert_enc = [bool(a["invert_encoder"]) for a in fw["axes"]]
        self.fault_cfg = data["faults"]["axes"]
        lib.host_fault.restype = ctypes.c_uint8
        lib.host_fault.argtypes = [ctypes.c_uint8]

    def start(self, counters: list[int]) -> None:
        lib = self.lib
        lib.host_hal_reset()
        for i, c in enumerate(counters):
            lib.host_set_counter(i, c)
        lib.host_init()
        self.raw = list(counters)
        self.pos = [0] * self.n
        self.gpi = [GpiModel(plan_of(self.data["axes"][name]), 0) for name in self.names]
        for g in self.gpi:
            start_rest(g, self.brake)
        self.fault = [FaultModel(self.fault_cfg[i], 0, 0) for i in range(self.n)]
        for f in self.fault:
            f.start(0, 0)
        self.check = [CheckModel(self.fault_cfg[i]["check"], 0) for i in range(self.n)]
        for c, g in zip(self.check, self.gpi):
            check_start(c, g, 0)
        self.cmd = [0] * self.n
        self.ref = [0] * self.n
        self.desired = [0] * self.n
        for i in range(self.n):
            lib.shadow_init(i, 0)

    def move(self, i: int, target: int, duration: int, dwell: int) -> None:
        got = self.lib.host_move(i, target, duration, dwell)
        if self.fault[i].code:
            assert got == 0                                     # rejected while in fault
        else:
            assert got == self.lib.shadow_push(i, target, duration, dwell)

    def tick(self, counters: list[int]) -> None:
        lib = self.lib
        for i, c in enumerate(counters):
            lib.host_set_counter(i, c)
        writes = lib.host_writes()
        lib.host_tick()
        written = 0
        for i, c in enumerate(counters):
            step = (c - self.raw[i]) & M16
            self.raw[i] = c
            if self.invert_enc[i]:
                step = (-step) & M16
            self.pos[i] = wrap32(self.pos[i] + (step - 0x10000 if step & 0x8000 else step))

            def traj_step(i: int = i) -> tuple[int, int]:
                desired = ctypes.c_int32()
                ref = lib.shadow_step(i, ctypes.byref(desired))
                return ref, desired.value

            r = axis_tick(self.fault[i], self.gpi[i], self.pos[i], self.cmd[i], 0, traj_step,
                          self.top, self.check[i], self.desired[i])
            self.cmd[i] = r.cmd
            written += 3 if r.written else 0     # dir, pwm, enable; none at rest (on change)
            if r.ref_q4 is not None:
                self.ref[i], self.desired[i] = r.ref_q4, r.desired_q4
            braked = r.pins
            out = l298n_model(self.cmd[i], self.top, self.lo[i], self.brake, self.invert_motor[i])
            assert lib.host_fault(i) == self.fault[i].code
            assert lib.host_check(i) == self.check[i].result
            assert lib.host_position(i) == self.pos[i]
            assert lib.host_reference_q4(i) == self.ref[i]
            assert lib.host_desired_q4(i) == self.desired[i]
            assert lib.host_command_q14(i) == self.cmd[i]
            assert (lib.host_compare(i), lib.host_in1(i), lib.host_in2(i), lib.host_enable(i)) \
                == (out if braked is None else braked)
            if not self.fault[i].code:
                assert lib.host_idle(i) == lib.shadow_idle(i)
        assert lib.host_writes() == writes + written


def _lib(tree: Any, name: str) -> ctypes.CDLL:
    lib = fwbuild.declare(fwbuild.shared_lib(tree, SHADOW, name=name, extra_flags=fwbuild.UBSAN))
    lib.shadow_step.restype = ctypes.c_int32
    lib.shadow_step.argtypes = [ctypes.c_uint8, ctypes.POINTER(ctypes.c_int32)]
    lib.shadow_push.restype = ctypes.c_uint8
    lib.shadow_push.argtypes = [ctypes.c_uint8, ctypes.c_int32, ctypes.c_uint32, ctypes.c_uint32]
    lib.shadow_init.argtypes = [ctypes.c_uint8, ctypes.c_int32]
    lib.shadow_idle.restype = ctypes.c_uint8
    lib.shadow_idle.argtypes = [ctypes.c_uint8]
    return lib


@pytest.fixture(scope="module")
def harness(tmp_path_factory: pytest.TempPathFactory) -> Harness:
    tree, data = fwbuild.cached_tree(tmp_path_factory)
    return Harness(_lib(tree, "libtick.so"), data)


#: robot.toml keys that switch every fault detector off.
FAULTS_OFF = {"fault_stall_time_s": 0, "fault_runaway_time_s": 0, "fault_tracking_time_s": 0,
              "fault_jump_counts": 0, "fault_encoder_errors": 0, "fault_model_time_s": 0}


@pytest.fixture(scope="module")
def coast(tmp_path_factory: pytest.TempPathFactory) -> Harness:
    """zero_command = coast, min_duty 0.06, right motor and encoder inverted, no fault
    detection (so arbitrary inputs reach the controller's clamps)."""
    data = fwbuild.robot(right={"invert_motor": True, "invert_encoder": True},
                         zero_command="coast", min_duty=0.06, **FAULTS_OFF)
    tree, data = fwbuild.cached_tree(tmp_path_factory, "tick-coast", data)
    return Harness(_lib(tree, "libtickc.so"), data)


@pytest.fixture(scope="module")
def checked(tmp_path_factory: pytest.TempPathFactory) -> Harness:
    """The power-up wiring check on (fault_check = true): short pushes (2 counts, 30 ms) on the
    left axis, the defaults on the right; the left's WIRING reaction is the closed-loop hold."""
    data = fwbuild.robot(left={"fault_check_counts": 2, "fault_check_time_s": 0.03,
                               "fault_reaction_wiring": "hold"}, fault_check=True)
    tree, data = fwbuild.cached_tree(tmp_path_factory, "tick-check", data)
    return Harness(_lib(tree, "libtickw.so"), data)


def test_init_reads_encoders_holds_and_brakes(harness: Harness, coast: Harness) -> None:
    for h in (harness, coast):
        h.start([65000, 123])
        lib = h.lib
        for i in range(h.n):
            assert (lib.host_compare(i), lib.host_in1(i), lib.host_in2(i),
                    lib.host_enable(i)) == (h.top, 0, 0, 1)     # braked and enabled
            assert lib.host_position(i) == 0 and lib.host_command_q14(i) == 0
            assert lib.host_idle(i) == 1
        assert lib.host_writes() == 3 * h.n and lib.host_ticks() == 0
        h.tick([65000, 123])                                   # at rest: command 0
        for i in range(h.n):
            assert lib.host_command_q14(i) == 0 and lib.host_reference_q4(i) == 0
        # a zero command brakes with zero_command = brake, coasts with coast
        assert harness is not h or lib.host_enable(0) == 1
        assert coast is not h or lib.host_enable(0) == 0
        assert lib.host_ticks() == 1


def test_the_bridge_is_written_on_change(harness: Harness, coast: Harness) -> None:
    """At rest (the controller skipped) the tick writes no pin: the bridge still shows the
    command; it writes every tick the controller steps, every tick of a reaction, and again
    after climbgen_fault_clear().  The harness checks every pin and the count against the model."""
    for h in (harness, coast):
        lib = h.lib
        h.start([0, 0])
        w = lib.host_writes()
        h.tick([0, 0])
        # braked at init = command 0 with zero_command = brake: no write; coast: map(0) once
        assert lib.host_writes() - w == (0 if h is harness else 3 * h.n)
        w = lib.host_writes()
        for _ in range(5):
            h.tick([0, 0])
        assert lib.host_writes() == w                        # at rest: nothing written
        h.move(0, 40, 20, 0)
        w = lib.host_writes()
        for _ in range(5):
            h.tick([0, 0])
        # axis 0 steps from the reference's first change (its first tick still at 0), axis 1
        # rests
        assert lib.host_writes() - w == 3 * 4
        if h is harness:
            h.tick([0, 200])                                 # a jump: ENCODER_JUMP latches
            assert h.fault[1].code != 0
            w = lib.host_writes()
            h.tick([0, 200])
            assert lib.host_writes() - w == 6                # a reaction writes every tick
            assert lib.host_fault_clear(1) != 0
            h.fault[1].start(h.pos[1], 0)
            h.gpi[1].reset(h.pos[1], 0)
            h.cmd[1], h.desired[1] = 0, h.pos[1] * 16
            h.ref[1] = h.desired[1]
            lib.shadow_init(1, h.pos[1])
            w = lib.host_writes()
            h.tick([0, 200])
            assert lib.host_writes() - w == 6                # after the clear: written again


def test_out_of_range_axis(harness: Harness) -> None:
    lib = harness.lib
    harness.start([0, 0])
    n = harness.n
    assert lib.host_move(n, 100, 100, 0) == 0 and lib.host_move(255, 100, 100, 0) == 0
    for get in (lib.host_position, lib.host_reference_q4, lib.host_desired_q4,
                lib.host_command_q14, lib.host_idle, lib.host_compare):
        assert get(n) == 0
    assert lib.host_num_axes() == n and lib.host_pwm_top() == harness.top
    assert lib.host_ts_us() == 1000 and lib.host_counts_per_rev(0) == 1200
    assert lib.host_format_version() == harness.data["format_version"]


def test_queue_rejections_are_passed_through(harness: Harness) -> None:
    harness.start([0, 0])
    results = [harness.lib.host_move(0, 100 * k, 50, 0) for k in range(80)]
    assert results[0] == 1 and results[-1] == 0          # the queue fills up
    harness.start([0, 0])
    for k in range(80):
        harness.move(0, 100 * k, 50, 0)                  # same answers as the shadow


def _plant_run(h: Harness, ticks: int, moves: dict[int, list[tuple[int, int, int, int]]],
               counters: list[int], miswired: tuple[int, ...] = ()) -> None:
    """Closed loop with an integer toy wheel per axis (the C sees only counter values).

    A motor or encoder configured as inverted is wired backwards in the toy too, so the loop is
    stable in every configuration; the motors of the axes in ``miswired`` are wired the other
    way round than configured.
    """
    h.start(counters)
    motor = [(1 if i in miswired else -1) if inv else (-1 if i in miswired else 1)
             for i, inv in enumerate(h.invert_motor)]
    enc = [-1 if inv else 1 for inv in h.invert_enc]
    speed = [0] * h.n
    pos_q8 = [(enc[i] * c) << 8 for i, c in enumerate(counters)]
    for t in range(ticks):
        for (i, target, duration, dwell) in moves.get(t, []):
            h.move(i, target, duration, dwell)
        for i in range(h.n):
            c, in1, in2, en = (h.lib.host_compare(i), h.lib.host_in1(i), h.lib.host_in2(i),
                               h.lib.host_enable(i))
            duty = 0 if not en or in1 == in2 else (c if in1 else -c)
            speed[i] += (motor[i] * duty * 2000 // h.top - speed[i]) // 64
            pos_q8[i] += speed[i]
        h.tick([(enc[i] * (p >> 8)) & M16 for i, p in enumerate(pos_q8)])


def test_closed_loop_bit_exact_long_run(harness: Harness, coast: Harness) -> None:
    """3000 ticks, feasible and saturating moves, counters starting near the wrap."""
    moves = {0: [(0, 1200, 600, 100), (1, -2400, 900, 0)], 5: [(0, -600, 40, 200)],
             1500: [(1, 5000, 300, 10), (0, 70000, 1000, 0)]}
    _plant_run(coast, 3000, moves, [65530, 3])             # no fault detection
    assert abs(coast.lib.host_position(1) - 5000) < 50     # the loop settles on the target
    assert abs(coast.lib.host_command_q14(0)) == 1 << 14   # the fast one saturates
    # with the default detectors the toy wheel cannot follow 70000 counts in 1 s: axis 0
    # latches a fault and holds (bit-exact with the models, tick by tick)
    _plant_run(harness, 3000, moves, [65530, 3])
    assert harness.fault[0].code != 0 and harness.fault[0].reaction in (1, 2)
    assert abs(harness.lib.host_command_q14(0)) <= harness.fault_cfg[0]["hold_cmd_q14"]


@settings(max_examples=25, deadline=None)
@given(counters=st.tuples(st.integers(0, M16), st.integers(0, M16)),
       steps=st.lists(st.tuples(st.integers(-3000, 3000), st.integers(-3000, 3000)),
                      min_size=1, max_size=150),
       moves=st.lists(st.tuples(st.integers(0, 149), st.integers(0, 1),
                                st.integers(-2**31, 2**31 - 1), st.integers(0, 400),
                                st.integers(0, 50)), max_size=6))
def test_tick_bit_exact_any_inputs(harness: Harness, coast: Harness, counters: tuple[int, int],
                                   steps: list[tuple[int, int]],
                                   moves: list[tuple[int, int, int, int, int]]) -> None:
    """Arbitrary counter jumps (far beyond the speed clamp) and arbitrary move requests, with
    the fault detectors (a jump latches ENCODER_JUMP) and without (the controller's clamps)."""
    for h in (harness, coast):
        h.start(list(counters))
        raw = list(counters)
        for t, step in enumerate(steps):
            for (when, axis, target, duration, dwell) in moves:
                if when == t:
                    h.move(axis, target, duration, dwell)
            raw = [(r + s) & M16 for r, s in zip(raw, step)]
            h.tick(raw)


def test_power_up_check_bit_exact(checked: Harness) -> None:
    """The check pushes, passes and hands over to the controller (moves queued meanwhile wait
    and then run); with a miswired motor it latches WIRING (left: hold, right: brake), tick by
    tick as climbgen.codegen.models.check / models.tick say."""
    from climbgen.codegen.models.check import PASSED, REVERSED, RUNNING
    moves = {0: [(0, 300, 200, 0), (1, -300, 200, 0)]}
    _plant_run(checked, 400, moves, [65530, 3])
    assert [c.result for c in checked.check] == [PASSED, PASSED]
    assert [f.code for f in checked.fault] == [0, 0]
    assert abs(checked.lib.host_position(0) - 300) < 10      # the queued move ran
    checked.start([0, 0])
    assert [checked.lib.host_check(i) for i in range(2)] == [RUNNING, RUNNING]
    _plant_run(checked, 300, moves, [0, 0], miswired=(0, 1))
    assert [c.result for c in checked.check] == [REVERSED, REVERSED]
    # right: WIRING, braked; left: WIRING, held closed loop, which with the wrong sign the
    # plausibility check contradicts: the hold turns open loop (PLAUSIBILITY)
    assert [f.code for f in checked.fault] == [0x80 | 0x20, 0x80]
    assert [f.reaction for f in checked.fault] == [2, 3]
    # a clear runs the check again (the cause persists: WIRING again), in the models too
    for i in range(2):
        assert checked.lib.host_fault_clear(i) == checked.fault[i].code
        checked.fault[i].start(checked.pos[i], 0)
        checked.gpi[i].reset(checked.pos[i], 0)
        checked.cmd[i] = 0
        check_start(checked.check[i], checked.gpi[i], checked.pos[i])
        checked.lib.shadow_init(i, checked.pos[i])
        checked.ref[i] = checked.desired[i] = 16 * checked.pos[i]
        assert checked.lib.host_check(i) == RUNNING


@settings(max_examples=15, deadline=None)
@given(counters=st.tuples(st.integers(0, M16), st.integers(0, M16)),
       steps=st.lists(st.tuples(st.integers(-12, 12), st.integers(-12, 12)),
                      min_size=1, max_size=120))
def test_power_up_check_bit_exact_any_inputs(checked: Harness, counters: tuple[int, int],
                                             steps: list[tuple[int, int]]) -> None:
    """Arbitrary encoder steps during the check (each verdict, jumps that abort it)."""
    checked.start(list(counters))
    raw = list(counters)
    for t, step in enumerate(steps):
        if t == 3:
            checked.move(0, 50, 20, 0)
        raw = [(r + s) & M16 for r, s in zip(raw, step)]
        checked.tick(raw)


@pytest.mark.parametrize("drift, verdict", [(0, 4), (1, 5)])
def test_power_up_check_no_motion_and_undecided(checked: Harness, drift: int,
                                                verdict: int) -> None:
    """A wheel that does not move under either push (encoder or motor not connected): NO_MOTION
    (4) after both timeouts; one that moves one way under both pushes (a load larger than the
    check's duty): UNDECIDED (5); both latch WIRING, bit-exact."""
    checked.start([100, 100])
    raw = [100, 100]
    for _ in range(400):
        raw = [(r + drift) & M16 for r in raw]
        checked.tick(raw)
    assert [c.result for c in checked.check] == [verdict, verdict]
    assert [f.code & 0x80 for f in checked.fault] == [0x80, 0x80]
