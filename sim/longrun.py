"""Long runs: the firmware far from position 0, past 2^24 counts, with thousands of counter wraps.

A robot that climbs for hours takes its position far beyond what a short test sees: the 16-bit
encoder counters wrap every 65536 counts (55 wheel revolutions), theta* in Q4 leaves int16 at
2^11 counts and wraps int32 at 2^27 counts, the position itself wraps int32 at 2^31 counts.
The firmware uses wrap-safe differences only, so a move far away must behave exactly like the
same move at 0.  This module shows it:

1. **reference**: the generated firmware (host port) against the nonlinear plant of
   :mod:`climbgen.sim.plant` on the vertical wall, 1 s of holding (the integrator takes up gravity),
   then a move profile (pi/3 up in 0.8 s, 0.4 s rest, back down, 0.4 s rest); the error
   theta* - theta (counts) of every tick is recorded;
2. **climb** (optional, ``physical_s``): a long sequence of the longest moves up the wall, still
   against the nonlinear plant (``make longrun``: one simulated hour of it);
3. **transit**: the firmware runs every tick of a long sequence of the longest moves
   (60 000 ticks) in one direction, against an integer reduced model of each wheel
   (speed' = A duty - B speed, the host example's toy wheel) written in C
   (:data:`TRANSIT_C`, linked into the same library), so millions of ticks take seconds.  The
   counters it presents move by at most a few counts per tick, so the firmware sees every
   16-bit wrap as a real decoder would; no firmware state is touched from outside;
4. **handover** to a fresh nonlinear plant whose encoder continues at the transit's counter
   value (its sub-count fraction set to 0, as at the start), 1 s of holding, then the same
   profile, recorded the same way.

The two error traces are compared tick by tick.  Every fault detector stays armed throughout
and must not trip.  Run ``climbgen longrun --help`` (``make longrun`` for the full hour);
tests/test_longrun.py runs a bounded slice (past 2^24 counts).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import math
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from climbgen.codegen import config, output, pipeline, render

from .cosim import PREROLL_S, bridge, make_plant
from .harness import BuildError, HostFirmware
from .plant import Plant
from .scenarios import Scenario

#: The transit loop, linked with the firmware and the host port (C99, strict warnings).
TRANSIT_C = r"""
/*
 * Long-run transit: the firmware (host port) against an integer reduced-model wheel per axis,
 * tick by tick, in C.  speed' = A duty - B speed (Euler at Ts, Q16 counts/tick), the host
 * example's toy wheel; the wheel owns its state here, like a port owns its HAL.
 */
#include <stdint.h>
#include "host_port.h"

static int64_t lr_pos_q16[CLIMBGEN_NUM_AXES];
static int32_t lr_speed_q16[CLIMBGEN_NUM_AXES];

void lr_set_wheel(uint8_t axis, int64_t pos_q16, int32_t speed_q16);
int64_t lr_wheel_pos_q16(uint8_t axis);
uint64_t lr_transit(const int32_t *acc_q16, const int32_t *decay_q16, int32_t *next_target,
                    const int32_t *delta, uint32_t duration, uint32_t moves, uint32_t settle,
                    int32_t *max_err_q4, uint8_t *fault);

void lr_set_wheel(uint8_t axis, int64_t pos_q16, int32_t speed_q16)
{
    if (axis < (uint8_t)CLIMBGEN_NUM_AXES) {
        lr_pos_q16[axis] = pos_q16;
        lr_speed_q16[axis] = speed_q16;
        host_set_counter(axis, (uint16_t)(((uint64_t)pos_q16 >> 16) & 0xFFFFU));
    }
}

int64_t lr_wheel_pos_q16(uint8_t axis)
{
    return (axis < (uint8_t)CLIMBGEN_NUM_AXES) ? lr_pos_q16[axis] : 0;
}

static int32_t lr_duty(uint8_t axis)
{
    int32_t c = (int32_t)host_compare(axis);

    if (host_enable(axis) == 0U || host_in1(axis) == host_in2(axis)) {
        return 0;
    }
    return (host_in1(axis) != 0U) ? c : -c;
}

/* Queue `moves` moves of delta[axis] counts in `duration` ticks per axis (no dwell), run until
 * every axis has finished them, then `settle` more ticks.  next_target[axis]: the target of the
 * next move (updated).  Stops early when an axis latches a fault (fault[axis] != 0).
 * max_err_q4[axis]: largest |theta* - position| seen, Q4 counts.  Returns the ticks run. */
uint64_t lr_transit(const int32_t *acc_q16, const int32_t *decay_q16, int32_t *next_target,
                    const int32_t *delta, uint32_t duration, uint32_t moves, uint32_t settle,
                    int32_t *max_err_q4, uint8_t *fault)
{
    uint32_t pushed[CLIMBGEN_NUM_AXES];
    uint64_t ticks = 0U;
    uint32_t rest = 0U;
    uint8_t i;

    for (i = 0U; i < (uint8_t)CLIMBGEN_NUM_AXES; i++) {
        pushed[i] = 0U;
        max_err_q4[i] = 0;
        fault[i] = 0U;
    }
    for (;;) {
        uint8_t busy = 0U;

        for (i = 0U; i < (uint8_t)CLIMBGEN_NUM_AXES; i++) {
            while (pushed[i] < moves
                   && host_move(i, next_target[i], duration, 0U) != 0U) {
                next_target[i] = (int32_t)((uint32_t)next_target[i] + (uint32_t)delta[i]);
                pushed[i]++;
            }
            if (pushed[i] < moves || host_idle(i) == 0U) {
                busy = 1U;
            }
        }
        if (busy == 0U) {
            if (rest >= settle) {
                break;
            }
            rest++;
        }
        host_tick();
        ticks++;
        for (i = 0U; i < (uint8_t)CLIMBGEN_NUM_AXES; i++) {
            uint32_t e = (uint32_t)host_desired_q4(i) - ((uint32_t)host_position(i) << 4);
            int32_t err = (e <= UINT32_C(0x7FFFFFFF)) ? (int32_t)e : -(int32_t)(~e) - 1;
            int64_t dv;

            if (err < 0) {
                err = (err == INT32_MIN) ? INT32_MAX : -err;
            }
            if (err > max_err_q4[i]) {
                max_err_q4[i] = err;
            }
            fault[i] = host_fault(i);
            dv = (int64_t)acc_q16[i] * lr_duty(i) / (int64_t)CLIMBGEN_PWM_TOP
                 - (int64_t)lr_speed_q16[i] * decay_q16[i] / 65536;
            lr_speed_q16[i] = (int32_t)(lr_speed_q16[i] + dv);
            lr_pos_q16[i] += lr_speed_q16[i];
            host_set_counter(i, (uint16_t)(((uint64_t)lr_pos_q16[i] >> 16) & 0xFFFFU));
            if (fault[i] != 0U) {
                return ticks;
            }
        }
    }
    return ticks;
}
"""

#: The recorded move profile, relative to where it starts (rad, s): up, rest, down, rest.
PROFILE = ((math.pi / 3, 0.8, 0.4), (0.0, 0.8, 0.4))
#: The longest move (ticks) and its length (counts): 0.83 count/tick on average, a peak of
#: 2.05 counts/tick (10.7 rad/s) for the toy wheel (left full-duty speed 2.76 counts/tick).
TRANSIT_TICKS = 60000
TRANSIT_COUNTS = 50000
#: Physical climb on the wall (gravity): 30000 counts in 60000 ticks, peak 6.4 rad/s.
CLIMB_COUNTS = 30000
SETTLE_TICKS = 2000


def build(spec: config.RobotSpec, workdir: Path) -> Path:
    """Generate the firmware and link it with the transit loop; cached by the design hash."""
    data = pipeline.build(spec)
    key = hashlib.sha256((json.dumps(data, sort_keys=True) + TRANSIT_C).encode()).hexdigest()
    tree = workdir / f"longrun-{key[:12]}"
    lib = tree / "liblongrun.so"
    if lib.exists():
        return lib
    output.write_tree(tree, render.render(data), force=True)
    (tree / "transit.c").write_text(TRANSIT_C)
    srcs = [tree / s for s in data["firmware"]["core_sources"]]
    cmd = ["gcc", *data["firmware"]["warn_flags"], "-O2", "-fPIC", "-shared", f"-I{tree}",
           f"-I{tree / 'ports' / 'host'}", "-o", str(lib), *map(str, srcs),
           str(tree / "ports" / "host" / "hal_host.c"), str(tree / "transit.c")]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise BuildError(f"building {lib} failed:\n{r.stdout}{r.stderr}")
    return lib


@dataclass
class Segment:
    """One recorded profile: per axis the error theta* - theta of every tick (counts)."""

    start_counts: dict[str, int]
    error_counts: dict[str, list[float]] = field(default_factory=dict)
    fault: dict[str, int] = field(default_factory=dict)


@dataclass
class LongRun:
    """The result of :func:`run` (JSON-ready through :meth:`summary`)."""

    reference: Segment
    far: Segment
    final_counts: dict[str, int]
    wraps: dict[str, int]
    transit_ticks: int
    physical_ticks: int
    transit_max_error_counts: dict[str, float]
    faults: dict[str, int]
    wall_s: float

    def max_difference_counts(self) -> dict[str, float]:
        """Largest |error far - error at 0| over the profile, per axis (counts)."""
        return {n: max(abs(a - b) for a, b in zip(self.reference.error_counts[n],
                                                   self.far.error_counts[n]))
                for n in self.reference.error_counts}

    def summary(self) -> dict[str, object]:
        ref, far = self.reference.error_counts, self.far.error_counts
        return {
            "final_counts": self.final_counts,
            "final_log2_counts": {n: round(math.log2(c), 3) for n, c in
                                  self.final_counts.items()},
            "counter16_wraps": self.wraps,
            "transit_ticks": self.transit_ticks,
            "physical_ticks": self.physical_ticks,
            "simulated_s": (self.transit_ticks + self.physical_ticks) * 1e-3,
            "faults": self.faults,
            "transit_max_error_counts": self.transit_max_error_counts,
            "reference_start_counts": self.reference.start_counts,
            "far_start_counts": self.far.start_counts,
            "max_abs_error_counts_at_0": {n: max(map(abs, v)) for n, v in ref.items()},
            "max_abs_error_counts_far": {n: max(map(abs, v)) for n, v in far.items()},
            "max_difference_counts": self.max_difference_counts(),
            "wall_s": round(self.wall_s, 1),
        }


class _Robot:
    """The firmware library, its transit loop, and the plant currently attached."""

    def __init__(self, spec: config.RobotSpec, lib_path: Path) -> None:
        self.spec = spec
        self.fw = HostFirmware(lib_path)
        lib = self.fw.lib
        lib.lr_set_wheel.argtypes = [ctypes.c_uint8, ctypes.c_int64, ctypes.c_int32]
        lib.lr_set_wheel.restype = None
        lib.lr_wheel_pos_q16.argtypes = [ctypes.c_uint8]
        lib.lr_wheel_pos_q16.restype = ctypes.c_int64
        p32 = ctypes.POINTER(ctypes.c_int32)
        lib.lr_transit.argtypes = [p32, p32, p32, p32, ctypes.c_uint32, ctypes.c_uint32,
                                   ctypes.c_uint32, p32, ctypes.POINTER(ctypes.c_uint8)]
        lib.lr_transit.restype = ctypes.c_uint64
        self.names = [ax.name for ax in spec.axes]
        self.n = len(self.names)
        self.kc = {ax.name: ax.counts_per_rev / (2 * math.pi) for ax in spec.axes}
        data = pipeline.build(spec)
        self.toy = [a["toy"] for a in data["firmware"]["axes"]]
        self.scenario = Scenario("longrun", "long run", 1.0, ())
        self.plant = self.new_plant({n: 0 for n in self.names})
        self.fw.start([self.plant.counter16(n) for n in self.names])
        self.ticks = 0
        self.physical_ticks = 0
        self.faults = {n: 0 for n in self.names}

    def new_plant(self, counts: dict[str, int]) -> Plant:
        return make_plant(self.spec, self.scenario, initial_counts=counts)

    def step(self) -> None:
        """One tick against the nonlinear plant."""
        outs = self.fw.tick([self.plant.counter16(n) for n in self.names])
        self.plant.step({n: bridge(o, self.fw.pwm_top, False) for n, o in zip(self.names, outs)})
        self.ticks += 1
        self.physical_ticks += 1
        for i, n in enumerate(self.names):
            self.faults[n] |= self.fw.fault(i)

    def hold(self, seconds: float) -> None:
        for _ in range(int(round(seconds / self.spec.ts_s))):
            self.step()

    def profile(self) -> Segment:
        """Run PROFILE from the current position and record theta* - theta (counts)."""
        ts = self.spec.ts_s
        origin = [self.fw.internals(i)[0] for i in range(self.n)]
        seg = Segment(start_counts={n: self.plant.counts(n) for n in self.names},
                      error_counts={n: [] for n in self.names})
        for i, n in enumerate(self.names):
            for target, dur, dwell in PROFILE:
                ok = self.fw.move(i, _wrap32(origin[i] + round(target * self.kc[n])),
                                  round(dur / ts), round(dwell / ts))
                assert ok, "profile move rejected"
        total = sum(round((d + w) / ts) for _, d, w in PROFILE)
        p0 = {n: self.plant.counts(n) for n in self.names}      # = origin - (fw - plant offset)
        off = {n: self.plant.counts(n) - math.floor(self.plant.angle(n) * self.kc[n])
               for n in self.names}                             # the plant's encoder offset
        for _ in range(total):
            self.step()
            for i, n in enumerate(self.names):
                des_q4 = self.fw.internals(i)[2]
                # theta* (middle of its count) and the true angle, counts from the start
                desired = _wrap32(des_q4 - (origin[i] << 4)) / 16.0 + 0.5
                true = (off[n] - p0[n]) + self.plant.angle(n) * self.kc[n]
                seg.error_counts[n].append(desired - true)
        seg.fault = dict(self.faults)
        return seg

    def held_target(self, i: int) -> int:
        """The position (counts, int32) an idle axis holds: its theta*, unwrapped from Q4."""
        pos, _ref, des_q4, _cmd = self.fw.internals(i)
        return _wrap32(pos + round(_wrap32(des_q4 - (pos << 4)) / 16))

    def climb(self, seconds: float) -> None:
        """The longest moves up the wall against the nonlinear plant, for ``seconds``."""
        end = self.physical_ticks + int(round(seconds / self.spec.ts_s))
        while self.physical_ticks < end:
            for i in range(self.n):
                if self.fw.lib.host_idle(i):
                    ok = self.fw.move(i, _wrap32(self.held_target(i) + CLIMB_COUNTS),
                                      TRANSIT_TICKS, 0)
                    assert ok, "climb move rejected"
            self.step()
        while not all(self.fw.lib.host_idle(i) for i in range(self.n)):
            self.step()                     # let the last moves finish

    def transit(self, plan: list[tuple[int, int]]) -> tuple[int, dict[str, float]]:
        """Leave the nonlinear plant, run ``plan`` = [(counts per move, moves), ...] on every
        axis in C (moves of TRANSIT_TICKS, then SETTLE_TICKS at rest), come back to a fresh
        nonlinear plant at the toy's position.  Returns (ticks, largest |theta* - position| per
        axis in counts)."""
        lib = self.fw.lib
        n = self.n
        for i, name in enumerate(self.names):
            cont = self.plant.counts(name) + (self.plant.angle(name) * self.kc[name] % 1.0)
            speed = self.plant.speed(name) * self.kc[name] * self.spec.ts_s
            lib.lr_set_wheel(i, int(math.floor(cont * 65536)), int(round(speed * 65536)))
        arr = ctypes.c_int32 * n
        acc = arr(*[t["acc_full_q16"] for t in self.toy])
        decay = arr(*[t["decay_q16"] for t in self.toy])
        worst = {name: 0.0 for name in self.names}
        ticks = 0
        for counts, moves in plan:
            nxt = arr(*[_wrap32(self.held_target(i) + counts) for i in range(n)])
            delta = arr(*[counts] * n)
            err = arr()
            fault = (ctypes.c_uint8 * n)()
            ticks += int(lib.lr_transit(acc, decay, nxt, delta, TRANSIT_TICKS, moves,
                                        SETTLE_TICKS, err, fault))
            for i, name in enumerate(self.names):
                self.faults[name] |= int(fault[i])
                worst[name] = max(worst[name], err[i] / 16.0)
        self.ticks += ticks
        pos_q16 = {name: lib.lr_wheel_pos_q16(i) for i, name in enumerate(self.names)}
        self.plant = self.new_plant({name: q >> 16 for name, q in pos_q16.items()})
        for name, q in pos_q16.items():       # continue at the toy's sub-count position, at rest
            self.plant.set_state(name, (q & 0xFFFF) / 65536 / self.kc[name], 0.0)
        return ticks, worst


def _wrap32(x: int) -> int:
    x &= 0xFFFFFFFF
    return x - (1 << 32) if x & 0x80000000 else x


def run(spec: config.RobotSpec, workdir: Path, goal_counts: int, physical_s: float = 0.0,
        log=None) -> LongRun:
    """The long run of the module docstring: reference at 0, optional climb, transit past
    ``goal_counts``, the same profile there."""
    t0 = time.perf_counter()
    robot = _Robot(spec, build(spec, workdir))
    say = log or (lambda _msg: None)
    robot.hold(PREROLL_S)
    # the reference profile at 0 starts like the far one: after a transit that ends with a
    # move up, a handover and 1 s of holding on the wall (down one move and back up here)
    robot.transit([(-TRANSIT_COUNTS, 1), (TRANSIT_COUNTS, 1)])
    robot.hold(PREROLL_S)
    start = {n: robot.plant.counts(n) for n in robot.names}
    reference = robot.profile()
    say(f"reference profile at {start}: faults {robot.faults}")
    if physical_s > 0:
        robot.climb(physical_s)
        say(f"climbed {physical_s:g} s on the wall: at "
            f"{ {n: robot.plant.counts(n) for n in robot.names} }, faults {robot.faults}")
    here = min(robot.plant.counts(n) for n in robot.names)
    ticks, err = robot.transit([(TRANSIT_COUNTS,
                                 max(1, math.ceil((goal_counts - here) / TRANSIT_COUNTS)))])
    say(f"transit: {ticks} ticks, now at {robot.plant.counts(robot.names[0])} counts "
        f"(max |theta* - pos| {err} counts), faults {robot.faults}")
    robot.hold(PREROLL_S)
    far = robot.profile()
    final = {n: robot.plant.counts(n) for n in robot.names}
    wraps = {n: (final[n] >> 16) - (start[n] >> 16) for n in robot.names}
    return LongRun(reference=reference, far=far, final_counts=final, wraps=wraps,
                   transit_ticks=robot.ticks - robot.physical_ticks,
                   physical_ticks=robot.physical_ticks,
                   transit_max_error_counts=err, faults=dict(robot.faults),
                   wall_s=time.perf_counter() - t0)



def campaign(out: Path, hours: float, goal_log2: float,
             log: Callable[[str], None] = print) -> bool:
    """``make longrun``: ``hours`` of simulated climbing, then a transit past 2^goal_log2
    counts; writes ``out/longrun.json`` and ``log``s its summary.  True if the error trace far
    away matched within one count and no fault latched."""
    out.mkdir(parents=True, exist_ok=True)
    res = run(config.paper_robot(), out, int(2 ** goal_log2), physical_s=hours * 3600.0, log=log)
    summary = res.summary()
    (out / "longrun.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    for key, value in summary.items():
        log(f"{key:28s} {value}")
    ok = all(v <= 1.0 for v in res.max_difference_counts().values()) and \
        not any(res.faults.values())
    log("OK: same error trace far away (within 1 count), no fault" if ok else "FAILED")
    return ok
