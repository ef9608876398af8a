"""The whole control tick as a PIL unit: ``climbgen_tick`` through a replaying PIL HAL.

The driver written here is also the HAL of the program: ``hal_encoder_counter(axis)`` returns
the counter value of the current step of the vector, ``hal_pwm_write`` / ``hal_dir_write`` /
``hal_enable`` record what the tick wrote.  Per step the target prints, per axis, the bridge
outputs (compare, in1, in2, enable), the number of HAL writes (3, or 0 on a tick at rest: the
bridge is written on change), and the tick's internal state
(position, reference, desired position, command, controller accumulators), then ``ticks``.

Probes: the whole tick and, per axis, each module's function called alone just before it, on a
copy of the module's state and chained like the tick chains them (``enc_update`` ->
``traj_step`` -> ``gpi_step_<axis>`` -> ``l298n_map``): the same computation as inside the
tick, costed alone.  The last output field counts the disagreements of those calls with what
the tick then computed (always 0).

Reference: the trajectory module has no Python model, so the expected outputs are the host
(gcc, SIL) run of the same vector, and :meth:`TickUut.verify` checks that reference against the
models that exist: the encoder extension, :class:`climbgen.codegen.models.gpi.GpiModel` and the
L298N mapping, taking the trajectory's reference from the record.  Every target must then print the
host's bytes exactly.
"""

from __future__ import annotations

import json
import math
import random
from pathlib import Path
from typing import Any, Sequence

from climbgen.codegen.models.check import CheckModel
from climbgen.codegen.models.fault import FaultModel
from climbgen.codegen.models.gpi import GpiModel
from climbgen.codegen.models.tick import axis_tick, check_start, start_rest

from .c_text import driver_text
from .uut import Probe, Uut, plan_from_design
from .vectors import Case, Event, Record, Step, int32

EV_INIT = 0      # args: counter per axis (0..65535)   -> climbgen_init
EV_MOVE = 2      # args: axis, target, duration, dwell -> climbgen_move (result printed)
EV_TICKS = 3     # no args                             -> cg.ticks (printed)
FIELDS = ("compare", "in1", "in2", "enable", "writes", "pos", "ref_q4", "desired_q4", "cmd_q14",
          "acc1", "acc2", "fault", "reaction")
#: climbgen_lookahead() calls per axis the PIL main loop makes at most between two ticks (then
#: one climbgen_service() slice, which also looks ahead first while a ring is not full): one
#: sample per axis, the one the tick took
LOOKAHEAD_CALLS_PER_AXIS = 1
MODULES = (("enc_update", "encoder"), ("traj_step", "trajectory"), ("gpi_step", "controller"),
           ("l298n_map", "output"))


def has_tick(tree: Path) -> bool:
    """The tree has a complete control tick (climbgen.c and every core source it needs)."""
    try:
        core = json.loads((tree / "design.json").read_text())["firmware"]["core_sources"]
    except (OSError, KeyError, ValueError):
        return False
    return all((tree / s).is_file() for s in core)


class TickUut(Uut):
    """``climbgen_tick`` of the generated tree, with the PIL HAL."""

    name = "tick"
    title = "control tick climbgen_tick (encoder, trajectory, controller, L298N)"
    has_model = False

    @property
    def inputs(self) -> list[str]:
        return [f"counter_{a}" for a in self.axes]

    @property
    def outputs(self) -> list[str]:
        return [f"{f}_{a}" for a in self.axes for f in FIELDS] + ["probe_mismatch"]

    @property
    def probes(self) -> list[Probe]:
        """In execution order: each module alone, per axis, then the whole tick."""
        out = []
        for a in self.axes:
            for fn, module in MODULES:
                name = f"gpi_step_{a}" if fn == "gpi_step" else f"{fn}[{a}]"
                out.append(Probe(name, module, a))
        return out + [Probe("climbgen_tick", "tick"), Probe("climbgen_lookahead", "lookahead"),
                      Probe("climbgen_service", "service")]

    @property
    def max_args(self) -> int:  # type: ignore[override]
        return max(4, len(self.axes))

    def sources(self, tree: Path) -> list[Path]:
        return [tree / s for s in self.design["firmware"]["core_sources"]]

    def driver(self) -> dict[str, str]:
        c = driver_text("tick_driver.c", axes=self.axes, n=len(self.axes), nf=len(FIELDS),
                        EV_INIT=EV_INIT, EV_MOVE=EV_MOVE, EV_TICKS=EV_TICKS,
                        LOOKAHEAD_CALLS_PER_AXIS=LOOKAHEAD_CALLS_PER_AXIS)
        return {"pil_uut.h": self.header(), "pil_uut.c": c}

    def model(self) -> None:  # type: ignore[override]
        return None

    # -- partial model check of the reference ------------------------------------------
    def verify(self, records: Sequence[Record], cases: Sequence[Case]) -> str:
        """Check a reference record against the encoder, controller and L298N models (the
        trajectory's outputs are taken from the record).  Returns '' or the first problem."""
        fw = self.design["firmware"]
        top, brake = int(self.design["pwm_top"]), fw["zero_brake"]
        cfg = {ax["name"]: ax for ax in fw["axes"]}
        plans = [plan_from_design(self.design["axes"][a]) for a in self.axes]
        fault_cfg = self.design["faults"]["axes"]
        nf = len(FIELDS)
        n_axes = len(self.axes)

        def fresh() -> tuple[list[int], list[GpiModel], list[FaultModel], list[CheckModel],
                             list[int], list[int]]:
            """The model state after climbgen_init(): encoder positions, controllers,
            detectors, power-up checks, last commands, last desired references."""
            gpis = [GpiModel(p) for p in plans]
            for g in gpis:
                start_rest(g, brake)
            return ([0] * n_axes, gpis, _start(fault_cfg, n_axes), _checks(fault_cfg, gpis),
                    [0] * n_axes, [0] * n_axes)

        for ci, (rec, case) in enumerate(zip(records, cases)):
            k = 0
            last = [0] * n_axes
            enc_pos, gpis, faults, checks, cmds, desired = fresh()
            ticks = 0
            for item in case.items:
                n = len(self.outputs) if isinstance(item, Step) else 1
                vals = rec.values[k:k + n]
                k += n
                if isinstance(item, Event):
                    if item.kind == EV_INIT:
                        last = [int(c) for c in item.args]
                        enc_pos, gpis, faults, checks, cmds, desired = fresh()
                        ticks = 0
                    elif item.kind == EV_TICKS and vals != [int32(ticks)]:
                        return f"case {ci} '{case.name}': ticks = {vals}, counted {ticks}"
                    continue
                ticks += 1
                for i, a in enumerate(self.axes):
                    f = dict(zip(FIELDS, vals[nf * i:nf * (i + 1)]))
                    step = (item.inputs[i] - last[i]) & 0xFFFF
                    last[i] = item.inputs[i] & 0xFFFF
                    if cfg[a]["invert_encoder"]:
                        step = (-step) & 0xFFFF
                    enc_pos[i] = int32(enc_pos[i] + step - (0x10000 if step & 0x8000 else 0))
                    # detectors and reactions (climbgen.codegen.models.tick); the trajectory's outputs
                    # are the record's
                    r = axis_tick(faults[i], gpis[i], enc_pos[i], cmds[i], 0,
                                  lambda f=f: (f["ref_q4"], f["desired_q4"]), top, checks[i],
                                  desired[i])
                    desired[i] = f["desired_q4"]
                    cmd = r.cmd
                    pins = r.pins or l298n(cmd, top, int(cfg[a]["min_compare"]), brake,
                                           cfg[a]["invert_motor"])
                    cmds[i] = cmd
                    want = {"pos": enc_pos[i], "cmd_q14": cmd, "acc1": gpis[i].state.acc1,
                            "acc2": gpis[i].state.acc2, "writes": 3 if r.written else 0,
                            "fault": faults[i].code, "reaction": faults[i].reaction,
                            **dict(zip(("compare", "in1", "in2", "enable"), pins))}
                    for key, v in want.items():
                        if f[key] != v:
                            return (f"case {ci} '{case.name}': {key}_{a} = {f[key]}, "
                                    f"model {v}")
                if vals[-1] != 0:
                    return f"case {ci} '{case.name}': the module probes disagree with the tick"
        return ""

    # -- vectors -------------------------------------------------------------------------
    def cases(self, seed: int, closed_loop: bool = False) -> list[Case]:
        return tick_cases(self, seed, closed_loop)

    def cost_cases(self, closed_loop: bool = False) -> list[Case]:
        return tick_cost_cases(self, closed_loop)


def _start(fault_cfg: list[dict[str, Any]], n: int) -> list[FaultModel]:
    """The detectors as climbgen_init() starts them (fault_start)."""
    faults = [FaultModel(fault_cfg[i], 0, 0) for i in range(n)]
    for f in faults:
        f.start(0, 0)
    return faults


def _checks(fault_cfg: list[dict[str, Any]], gpis: list[GpiModel]) -> list[CheckModel]:
    """The power-up checks as climbgen_init() starts them (climbgen_check_start)."""
    checks = [CheckModel(fault_cfg[i]["check"], 0) for i in range(len(gpis))]
    for c, g in zip(checks, gpis):
        check_start(c, g, 0)
    return checks


def l298n(cmd: int, top: int, lo: int, zero_brake: int, invert: int) -> tuple[int, int, int, int]:
    """(compare, in1, in2, enable) of l298n_map (l298n.h): round(|cmd| (top - lo) / 2^14)."""
    if cmd == 0:
        return (top, 0, 0, 1) if zero_brake else (0, 0, 0, 0)
    mag = min(abs(cmd), 1 << 14)
    lo = min(lo, top)
    compare = lo + ((mag * (top - lo) + 8192) >> 14)
    fwd = (cmd > 0) != bool(invert)
    return compare, int(fwd), int(not fwd), 1


# ---------------------------------------------------------------------------- tick vectors
def _counter_case(name: str, purpose: str, c0: list[int], deltas: list[list[int]],
                  moves: Sequence[tuple[int, int, tuple[int, int, int, int]]] = ()) -> Case:
    """Open loop: counters start at c0 and move by deltas[k][axis] per tick; moves[(k, args)]
    are issued before tick k."""
    case = Case(name, purpose, [Event(EV_INIT, tuple(c & 0xFFFF for c in c0))])
    c = list(c0)
    by_tick: dict[int, list[tuple[int, int, int, int]]] = {}
    for k, _, args in moves:
        by_tick.setdefault(k, []).append(args)
    for k, d in enumerate(deltas):
        for args in by_tick.get(k, []):
            case.items.append(Event(EV_MOVE, args))
        c = [(x + dx) & 0xFFFF for x, dx in zip(c, d)]
        case.items.append(Step(tuple(c)))
    case.items.append(Event(EV_TICKS))
    return case


def cosim_tick_case(u: TickUut, name: str, moves: list[tuple[int, int, int, int]],
                    n: int, c0: list[int]) -> Case:
    """Closed loop: the generated tick, built for the host (ctypes, sim/harness.py), drives the
    nonlinear plant (sim/plant.py); the counters it saw and the moves become the vector.  The
    tree's host library comes from the firmware build cache (climbgen.sim.buildcache, keyed by
    the tree's files): built once per distinct tree, as for ``climbgen sim``."""
    from climbgen.codegen.output import OutputError
    from climbgen.sim import buildcache
    from climbgen.sim.harness import BuildError, HostFirmware
    from climbgen.sim.plant import BridgeInput

    from .cases import plant_for
    from .targets import PilError

    if u.tree is None:
        raise ValueError("the tick's co-simulation vector needs the generated tree")
    try:
        lib = buildcache.host_library(buildcache.tree_files(u.tree))
    except (BuildError, OutputError, OSError) as exc:
        raise PilError(f"tick co-simulation: the host build failed: {exc}") from None
    fw = HostFirmware(lib)
    plant = plant_for(u.design, c0)
    top = int(u.design["pwm_top"])
    counters = [plant.counter16(a) for a in u.axes]
    case = Case(name, "co-simulation: the tick (host build) against the nonlinear plant, "
                f"moves {moves}, replayed open loop", [Event(EV_INIT, tuple(counters))])
    fw.start(counters)
    for args in moves:
        fw.move(*args)
        case.items.append(Event(EV_MOVE, args))
    for _ in range(n):
        counters = [plant.counter16(a) for a in u.axes]
        case.items.append(Step(tuple(counters)))
        outs = fw.tick(counters)
        plant.step({a: BridgeInput(duty=o.compare / top, in1=bool(o.in1), in2=bool(o.in2),
                                   enable=bool(o.enable)) for a, o in zip(u.axes, outs)})
    case.items.append(Event(EV_TICKS))
    return case


def tick_cases(u: TickUut, seed: int, closed_loop: bool) -> list[Case]:
    """Full tick vector: closed-loop co-simulation, counter wraps, speed limits, the motion queue,
    long idle, seeded random counters and moves."""
    n = len(u.axes)
    cpr = [int(u.design["axes"][a]["counts_per_rev"]) for a in u.axes]
    rng = random.Random(seed * 7919 + 3)
    out: list[Case] = []
    if closed_loop:
        turn = [c // 6 for c in cpr]              # pi/3, the paper's move
        moves = [(i, turn[i], 800, 200) for i in range(n)] + [(i, 0, 1, 0) for i in range(n)]
        out.append(cosim_tick_case(u, "cosim_case2_and_back", moves, 2200, [0] * n))
    up = [[8 + i for i in range(n)]] * 300
    out.append(_counter_case("counter_wrap_up", "16-bit counters through 65535 -> 0 while a "
                             "move runs", [65535 - 1200] * n, up,
                             [(0, 0, (i, 2400, 300, 0)) for i in range(n)]))
    out.append(_counter_case("counter_wrap_down", "16-bit counters through 0 -> 65535",
                             [1200] * n, [[-(8 + i) for i in range(n)]] * 300,
                             [(0, 0, (i, -2400, 300, 0)) for i in range(n)]))
    jumps = [[32767] * n, [-32767] * n, [32768] * n, [1] * n, [-1] * n, [0] * n] * 10
    out.append(_counter_case("counter_max_steps", "counter steps of +-32767 and 32768 "
                             "(the largest the extension resolves, and its ambiguous limit)",
                             [0] * n, jumps))
    queue = [(0, 0, (i, 100 * (k + 1), 50, 10)) for i in range(n) for k in range(6)]
    queue += [(0, 0, (0, 5, 0, 0)), (0, 0, (n, 5, 10, 0)), (0, 0, (255, 5, 10, 0)),
              (0, 0, (0, 2**31 - 1, 2**31 - 1, 0))]
    out.append(_counter_case("motion_queue", "six moves per axis (queue overflow), zero "
                             "duration, axis out of range, extreme target", [0] * n,
                             [[0] * n] * 400, queue))
    out.append(_counter_case("long_idle", "a move, then 2 s holding with the wheel still",
                             [30000] * n, [[1] * n] * 200 + [[0] * n] * 2000,
                             [(0, 0, (i, 200, 200, 0)) for i in range(n)]))
    # the model-based check and the reactions: a move whose encoder stays frozen (PLAUSIBILITY,
    # open-loop hold), then counts on (the open-loop hold escapes to the closed-loop hold, whose
    # check finds the encoder running away from the command: open loop again)
    frozen = [[0] * n] * 400 + [[1] * n] * 200 + [[3] * n] * 200
    out.append(_counter_case("plausibility_and_reactions", "a move with a frozen encoder, then "
                             "one that counts on: PLAUSIBILITY, open-loop hold, escape, hold",
                             [100] * n, frozen, [(0, 0, (i, 600, 800, 0)) for i in range(n)]))
    rdeltas = [[rng.randint(-40, 40) for _ in range(n)] for _ in range(1000)]
    rmoves = [(k, 0, (rng.randrange(n), rng.randint(-5000, 5000), rng.randint(1, 400),
                      rng.randint(0, 100))) for k in range(0, 1000, 50)]
    out.append(_counter_case("random", f"seed {seed}: random counter steps and moves",
                             [rng.randrange(65536) for _ in range(n)], rdeltas, rmoves))
    return out


def tick_cost_cases(u: TickUut, closed_loop: bool) -> list[Case]:
    """Cost vector of the tick: a closed-loop move (or an open-loop one) and random counters."""
    n = len(u.axes)
    cpr = [int(u.design["axes"][a]["counts_per_rev"]) for a in u.axes]
    rng = random.Random(11)
    moves = [(i, cpr[i] // 6, 200, 0) for i in range(n)]
    out: list[Case] = []
    if closed_loop:
        out.append(cosim_tick_case(u, "cosim_move", moves, 250, [0] * n))
    else:
        out.append(_counter_case("move", "open-loop move", [0] * n, [[1] * n] * 250,
                                 [(0, 0, m) for m in moves]))
    out.append(_counter_case("random", "random counter steps", [0] * n,
                             [[rng.randint(-40, 40) for _ in range(n)] for _ in range(50)]))
    out.append(_counter_case("idle", "no move queued, the wheels still", [0] * n, [[0] * n] * 10))
    out.append(full_queue_case(u))
    return out


#: ticks per move of :func:`full_queue_case`
FULL_QUEUE_MOVE_TICKS = 12


def full_queue_case(u: TickUut) -> Case:
    """Every axis gets a full queue in the same tick, and all axes start each move in the same
    tick (the worst case of the tick); the counters follow the targets (2 counts per move, one
    count every 6 ticks), so no detector trips."""
    n = len(u.axes)
    qlen = int(u.design["trajectory"]["queue_length"])
    moves = [(0, 0, (i, 2 * (j + 1), FULL_QUEUE_MOVE_TICKS, 0)) for j in range(qlen)
             for i in range(n)]
    steps = 2 * FULL_QUEUE_MOVE_TICKS + 6          # the first two moves (the rest only queued)
    deltas = [[1 if (k % 6 == 5 and k < 2 * FULL_QUEUE_MOVE_TICKS) else 0] * n
              for k in range(steps)]
    return _counter_case("full_queue_start", "full queue on every axis, every move starting in "
                         "the same tick on all axes", [0] * n, deltas, moves)


def case3_cost_case(u: TickUut) -> Case:
    """The paper's case 3 (three moves of pi/3 up, three down, 0.8 s each, 0.4 s rest), closed
    loop against the plant: the mean tick during it (`make bench`, AVR only: a whole case-3
    instruction trace of QEMU would take gigabytes)."""
    from climbgen.sim import scenarios

    n = len(u.axes)
    cpr = [int(u.design["axes"][a]["counts_per_rev"]) for a in u.axes]
    ts = float(u.design["ts"])
    sc = scenarios.BUILTIN["case3"]
    moves = [(i, int(round(m.target_rad * cpr[i] / (2 * math.pi))),
              int(round(m.duration_s / ts)), int(round(m.dwell_s / ts)))
             for m in sc.moves for i in range(n)]
    return cosim_tick_case(u, "case3", moves, int(round(sc.duration_s / ts)), [0] * n)
