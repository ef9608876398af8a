"""Input sequences for the controller unit: co-simulation runs, edge cases, seeded random.

Every case starts with the init event (all states reset), so cases are independent and a
vector may be split between programs.  Per-axis sequences use that axis's own limits: the error
clamp ``e_max`` (Q4 counts) and the speed clamp ``dy_max`` (counts per tick).  Positions are
counts (int32, wrapping), references Q4 counts (1/16 count, int32, wrapping).

The closed-loop cases record the inputs of a co-simulation: the bit-exact model drives the
nonlinear plant of :mod:`climbgen.sim.plant` (friction, gravity; encoder of the axis's
counts_per_rev), or, for an (A, B) the physical motor model cannot represent, the exact ZOH of
A/(s(s+B)). Replayed open-loop on the target, they must give the same commands as in the
co-simulation.
"""

from __future__ import annotations

import math
import random
from typing import Any, Callable, Sequence

from climbgen.codegen.fixedpoint import FixedPointPlan
from climbgen.codegen.model import GpiModel

from .vectors import Case, Event, Step, int32

I32_MAX, I32_MIN = 2**31 - 1, -(2**31)
EV_INIT, EV_RESET = 0, 1
Seq = list[tuple[int, int]]          # (ref_q4, pos) per step, one axis


def _zip_case(name: str, purpose: str, init: Sequence[int], per_axis: Sequence[Seq]) -> Case:
    n = len(per_axis[0])
    assert all(len(s) == n for s in per_axis), name
    case = Case(name, purpose, [Event(EV_INIT, tuple(int32(p) for p in init))])
    for k in range(n):
        case.items.append(Step(tuple(int32(v) for seq in per_axis for v in seq[k])))
    return case


def _per_axis(plans: Sequence[FixedPointPlan], name: str, purpose: str,
              fn: Callable[[int, FixedPointPlan], tuple[int, Seq]]) -> Case:
    made = [fn(i, p) for i, p in enumerate(plans)]
    return _zip_case(name, purpose, [m[0] for m in made], [m[1] for m in made])


# ------------------------------------------------------------------------ co-simulation
class ZohPlant:
    """Fallback plant: exact ZOH of theta'' = A u - B theta' per axis (rad, u = signed duty),
    encoder counts = floor; the bridge is ideal (brake and coast both give u = 0)."""

    def __init__(self, design: dict[str, Any], c0: Sequence[int]) -> None:
        self.ts = float(design["ts"])
        self.ax = {}
        for a, c in zip(design["axis_order"], c0):
            d = design["axes"][a]
            self.ax[a] = {"A": d["A"], "B": d["B"], "k": d["counts_per_rev"] / (2 * math.pi),
                          "c0": int(c), "th": 0.0, "w": 0.0}

    def counts(self, axis: str) -> int:
        x = self.ax[axis]
        return x["c0"] + math.floor(x["th"] * x["k"])

    def counter16(self, axis: str) -> int:
        return self.counts(axis) & 0xFFFF

    def step(self, drive: dict[str, Any]) -> None:
        t = self.ts
        for a, bi in drive.items():
            x = self.ax[a]
            u = (bi.duty if bi.in1 else -bi.duty) if (bi.enable and bi.in1 != bi.in2) else 0.0
            b = x["B"]
            if b > 1e-9:
                e = math.exp(-b * t)
                x["th"] += (1 - e) / b * x["w"] + x["A"] * u * (t / b - (1 - e) / b**2)
                x["w"] = e * x["w"] + (1 - e) * x["A"] * u / b
            else:
                x["th"] += x["w"] * t + 0.5 * x["A"] * u * t * t
                x["w"] += x["A"] * u * t


def plant_for(design: dict[str, Any], c0: Sequence[int]) -> Any:
    """The co-simulation plant of a design, encoders starting at ``c0`` (counts): the nonlinear
    :class:`climbgen.sim.plant.Plant` (friction, gravity) whose reduced model is each axis's (A, B),
    or :class:`ZohPlant` when the physical motor model cannot give that (A, B)."""
    from climbgen.sim.params import RobotParams, for_reduced_model
    from climbgen.sim.plant import Plant

    axes = design["axis_order"]
    try:
        params = {a: for_reduced_model(design["axes"][a]["A"], design["axes"][a]["B"],
                                       encoder_cpr_motor=design["axes"][a]["counts_per_rev"]
                                       / 18.75) for a in axes}
        return Plant(params, RobotParams(), ts=float(design["ts"]),
                     initial_counts=dict(zip(axes, c0)))
    except ValueError:
        return ZohPlant(design, c0)


def _plant(design: dict[str, Any], c0: list[int]) -> tuple[Callable[[int], int],
                                                           Callable[[list[int]], None]]:
    """(counts(axis index), step(commands Q14)) of the co-simulation plant."""
    from climbgen.sim.plant import BridgeInput

    axes = design["axis_order"]
    plant = plant_for(design, c0)

    def counts(i: int) -> int:
        return plant.counts(axes[i])

    def step(us: list[int]) -> None:
        plant.step({a: BridgeInput.signed(u / 16384.0) for a, u in zip(axes, us)})
    return counts, step


def cosim_case(design: dict[str, Any], plans: Sequence[FixedPointPlan], name: str,
               c0: list[int], move_counts: list[int], n: int) -> Case:
    """Closed loop: reference step of ``move_counts`` from encoder offset ``c0`` (counts)."""
    counts, step = _plant(design, c0)
    models = [GpiModel(p, pos=int32(c)) for p, c in zip(plans, c0)]
    refs = [int32((c + m) * 16) for c, m in zip(c0, move_counts)]
    seqs: list[Seq] = [[] for _ in plans]
    for _ in range(n):
        us = []
        for i, m in enumerate(models):
            pos = int32(counts(i))
            seqs[i].append((refs[i], pos))
            us.append(m.step(refs[i], pos))
        step(us)
    return _zip_case(name, f"co-simulation: step of {move_counts} counts from counter {c0}, "
                     "nonlinear plant, replayed open loop", [int32(c) for c in c0], seqs)


# ------------------------------------------------------------------------ edge cases
def _saturation(i: int, p: FixedPointPlan) -> tuple[int, Seq]:
    p0 = 12345 + 1000 * i
    big = 4 * p.e_max
    seq = ([(p0 * 16 + big, p0)] * 300 + [(p0 * 16 - big, p0)] * 300 + [(p0 * 16, p0)] * 200)
    return p0, seq


def _max_error(i: int, p: FixedPointPlan) -> tuple[int, Seq]:
    p0 = -777 - 31 * i
    e = p.e_max
    errs = [e, e + 1, -e, -e - 1, e - 1, -e + 1, I32_MAX, I32_MIN, 0, 2**27, -(2**27), 1, -1]
    return p0, [(p0 * 16 + err, p0) for err in errs for _ in range(15)]


def _ramp(p0: int, dy: int, n: int, lead: int) -> Seq:
    return [((p0 + k * dy + lead) * 16, p0 + k * dy) for k in range(n)]


def _wrap(which: str, sign: int) -> Callable[[int, FixedPointPlan], tuple[int, Seq]]:
    def make(i: int, p: FixedPointPlan) -> tuple[int, Seq]:
        d = p.dy_max * sign
        # pos wraps at +-2^31; pos * 16 (the reference scale) already at +2^27 / -2^27 - 1
        edge = (2**31 if which == "pos" else 2**27) * sign
        p0 = edge - 60 * d - (1 if sign > 0 else 0) - 3 * i
        return int32(p0), _ramp(p0, d, 120, 4 * sign)
    return make


def _max_speed(i: int, p: FixedPointPlan) -> tuple[int, Seq]:
    d = p.dy_max
    p0 = 100 * i
    seq = _ramp(p0, d, 300, 3)
    p1 = p0 + 300 * d
    seq += _ramp(p1, -d, 300, -3)
    p2 = p1 - 300 * d
    seq += _ramp(p2, d + 1, 50, 0)               # beyond the speed clamp
    p3 = p2 + 50 * (d + 1)
    seq += _ramp(p3, -(d + 1), 50, 0)
    pos = p3 - 50 * (d + 1)
    for jump in (1000, -1000, I32_MAX, I32_MIN, d + 2, -(d + 2)):
        pos = int32(pos + jump)
        seq += [(pos * 16, pos)] * 10
    return p0, seq


def _idle(i: int, p: FixedPointPlan) -> tuple[int, Seq]:
    p0 = 1000 + i
    return p0, [(p0 * 16 + 2 * p.e_max, p0)] * 200 + [(p0 * 16, p0)] * 6000


def _random_walk(seed: int) -> Callable[[int, FixedPointPlan], tuple[int, Seq]]:
    def make(i: int, p: FixedPointPlan) -> tuple[int, Seq]:
        rng = random.Random(seed * 1000 + i)
        pos = rng.randrange(I32_MIN, I32_MAX)
        ref = pos * 16
        seq: Seq = []
        for _ in range(1500):
            pos += rng.randint(-(p.dy_max + 2), p.dy_max + 2)
            if rng.random() < 0.02:
                ref = pos * 16 + rng.randint(-2 * p.e_max, 2 * p.e_max)
            seq.append((ref, pos))
        return int32(seq[0][1]), seq
    return make


def _random_raw(seed: int, n: int) -> Callable[[int, FixedPointPlan], tuple[int, Seq]]:
    def make(i: int, p: FixedPointPlan) -> tuple[int, Seq]:
        rng = random.Random(seed * 1000 + 500 + i)
        seq = [(rng.randrange(I32_MIN, I32_MAX + 1), rng.randrange(I32_MIN, I32_MAX + 1))
               for _ in range(n)]
        return seq[0][1], seq
    return make


def _reset_case(plans: Sequence[FixedPointPlan], seed: int) -> Case:
    rng = random.Random(seed * 1000 + 900)
    n = len(plans)
    pos = [500 + 7 * i for i in range(n)]
    case = Case("bumpless_reset", "gpi_reset with in-range and out-of-range commands, "
                "then small errors", [Event(EV_INIT, tuple(pos))])
    for cmd in (0, 16384, -16384, 32767, -32768, 8191, -1, 12345):
        for i in range(n):
            case.items.append(Event(EV_RESET, (i, pos[i], cmd)))
        for _ in range(40):
            pos = [q + rng.randint(-1, 1) for q in pos]
            case.items.append(Step(tuple(int32(v) for i in range(n)
                                         for v in (pos[i] * 16 + rng.randint(-64, 64), pos[i]))))
    return case


def controller_cases(design: dict[str, Any], plans: Sequence[FixedPointPlan],
                     seed: int) -> list[Case]:
    """The full back-to-back vector of the controller unit."""
    n = len(plans)
    cpr = [int(design["axes"][a]["counts_per_rev"]) for a in design["axis_order"]]
    cases = [
        cosim_case(design, plans, "cosim_step_wrap_up", [I32_MAX - 300] * n,
                   [c // 2 for c in cpr], 600),
        cosim_case(design, plans, "cosim_step_wrap_down", [I32_MIN + 200] * n,
                   [-c // 2 for c in cpr], 400),
        _per_axis(plans, "saturation", "error far beyond the clamp, both signs, wheel blocked: "
                  "u saturated, no wind-up", _saturation),
        _per_axis(plans, "max_error", "error at, just inside and beyond +-e_max, and +-2^31",
                  _max_error),
        _per_axis(plans, "wrap_pos_up", "position counts up through INT32_MAX",
                  _wrap("pos", 1)),
        _per_axis(plans, "wrap_pos_down", "position counts down through INT32_MIN",
                  _wrap("pos", -1)),
        _per_axis(plans, "wrap_ref_up", "pos * 16 (reference scale) wraps upwards",
                  _wrap("ref", 1)),
        _per_axis(plans, "wrap_ref_down", "pos * 16 (reference scale) wraps downwards",
                  _wrap("ref", -1)),
        _per_axis(plans, "max_speed", "+-dy_max per tick, beyond the clamp, and jumps up to "
                  "+-2^31", _max_speed),
        _per_axis(plans, "long_idle", "saturating error, then 6 s at zero error: states decay "
                  "to their fixed point", _idle),
        _reset_case(plans, seed),
        _per_axis(plans, "random_walk", f"seed {seed}: speed in +-(dy_max + 2), reference "
                  "jumps within +-2 e_max", _random_walk(seed)),
        _per_axis(plans, "random_raw", f"seed {seed}: uniform int32 reference and position",
                  _random_raw(seed, 300)),
    ]
    return cases


def controller_cost_cases(design: dict[str, Any], plans: Sequence[FixedPointPlan]) -> list[Case]:
    """Representative operation for cost figures: a step response, saturation, clamps, random."""
    n = len(plans)
    cpr = [int(design["axes"][a]["counts_per_rev"]) for a in design["axis_order"]]
    sat = _per_axis(plans, "saturation", "saturated both ways", _saturation)
    sat.items = sat.items[:1] + sat.items[1:801:8]
    return [
        cosim_case(design, plans, "cosim_step", [0] * n, cpr, 300),
        sat,
        _per_axis(plans, "max_error", "error clamps", _max_error),
        _per_axis(plans, "random_raw", "uniform int32 inputs", _random_raw(1, 60)),
    ]
