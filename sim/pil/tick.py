"""The whole control tick as a PIL unit: ``climbgen_tick`` through a replaying PIL HAL.

The driver written here is also the HAL of the program: ``hal_encoder_counter(axis)`` returns
the counter value of the current step of the vector, ``hal_pwm_write`` / ``hal_dir_write`` /
``hal_enable`` record what the tick wrote.  Per step the target prints, per axis, the bridge
outputs (compare, in1, in2, enable), the number of HAL writes, and the tick's internal state
(position, reference, desired position, command, controller accumulators), then ``ticks``.

Probes: the whole tick and, per axis, each module's function called alone just before it, on a
copy of the module's state and chained like the tick chains them (``enc_update`` ->
``traj_step`` -> ``gpi_step_<axis>`` -> ``l298n_map``): the same computation as inside the
tick, costed alone.  The last output field counts the disagreements of those calls with what
the tick then computed (always 0).

Reference: the trajectory module has no Python model, so the expected outputs are the host
(gcc, SIL) run of the same vector, and :meth:`TickUut.verify` checks that reference against the
models that exist: the encoder extension, :class:`climbgen.codegen.model.GpiModel` and the L298N
mapping, taking the trajectory's reference from the record.  Every target must then print the
host's bytes exactly.
"""

from __future__ import annotations

import json
import math
import random
from pathlib import Path
from typing import Any, Sequence

from climbgen.codegen.fault_model import FaultModel
from climbgen.codegen.model import GpiModel

from .uut import Probe, Uut, plan_from_design
from .vectors import Case, Event, Record, Step, int32

EV_INIT = 0      # args: counter per axis (0..65535)   -> climbgen_init
EV_MOVE = 2      # args: axis, target, duration, dwell -> climbgen_move (result printed)
EV_TICKS = 3     # no args                             -> cg.ticks (printed)
FIELDS = ("compare", "in1", "in2", "enable", "writes", "pos", "ref_q4", "desired_q4", "cmd_q14",
          "acc1", "acc2")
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
        n = len(self.axes)
        nf = len(FIELDS)
        steps = []
        for i, a in enumerate(self.axes):
            base = 3 + 8 * i
            steps.append(f"""    /* axis {a}: each module alone, on a copy of its state, chained like the tick */
    pil_scratch.enc = pil_cg.axis[{i}].enc;
    pil_traj_keep(&pil_cg.axis[{i}].traj);
    pil_scratch.gpi = pil_cg.axis[{i}].gpi;
    PIL_MARK({base}U);
    pil_probe[{i}].pos = enc_update(&enc_cfg[{i}], &pil_scratch.enc, pil_counter[{i}]);
    PIL_MARK({base + 1}U);
    PIL_MARK({base + 2}U);
    pil_probe[{i}].ref_q4 = traj_step(&traj_cfg[{i}], &pil_cg.axis[{i}].traj, &pil_probe[{i}].desired_q4);
    PIL_MARK({base + 3}U);
    pil_traj_restore(&pil_cg.axis[{i}].traj);
    PIL_MARK({base + 4}U);
    pil_probe[{i}].cmd_q14 = gpi_step_{a}(&pil_scratch.gpi, pil_probe[{i}].ref_q4, pil_probe[{i}].pos);
    PIL_MARK({base + 5}U);
    PIL_MARK({base + 6}U);
    l298n_map(&l298n_cfg[{i}], pil_probe[{i}].cmd_q14, &pil_probe_out[{i}]);
    PIL_MARK({base + 7}U);
    pil_probe[{i}].gpi = pil_scratch.gpi;
""")
        # an axis in fault (latched in this tick or before) skips controller and output: the
        # chained module probes only describe a healthy axis
        checks = "".join(f"""    if (climbgen_fault(&pil_cg, {i}U) == 0U) {{{{
        bad += (pil_probe[{i}].pos != ax[{i}].pos) + (pil_probe[{i}].ref_q4 != ax[{i}].ref_q4)
            + (pil_probe[{i}].desired_q4 != ax[{i}].desired_q4)
            + (pil_probe[{i}].cmd_q14 != ax[{i}].cmd_q14)
            + (pil_probe[{i}].gpi.acc1 != ax[{i}].gpi.acc1)
            + (pil_probe[{i}].gpi.acc2 != ax[{i}].gpi.acc2)
            + (pil_probe_out[{i}].compare != pil_compare[{i}])
            + (pil_probe_out[{i}].in1 != pil_in1[{i}])
            + (pil_probe_out[{i}].in2 != pil_in2[{i}])
            + (pil_probe_out[{i}].enable != pil_enable[{i}]);
    }}}}
""" for i in range(n))
        outs = "".join(
            f"    out[{nf * i + 0}] = pil_compare[{i}];\n"
            f"    out[{nf * i + 1}] = pil_in1[{i}];\n"
            f"    out[{nf * i + 2}] = pil_in2[{i}];\n"
            f"    out[{nf * i + 3}] = pil_enable[{i}];\n"
            f"    out[{nf * i + 4}] = pil_writes[{i}];\n"
            f"    out[{nf * i + 5}] = ax[{i}].pos;\n"
            f"    out[{nf * i + 6}] = ax[{i}].ref_q4;\n"
            f"    out[{nf * i + 7}] = ax[{i}].desired_q4;\n"
            f"    out[{nf * i + 8}] = ax[{i}].cmd_q14;\n"
            f"    out[{nf * i + 9}] = ax[{i}].gpi.acc1;\n"
            f"    out[{nf * i + 10}] = ax[{i}].gpi.acc2;\n" for i in range(n))
        c = f"""/* PIL driver and PIL HAL for the control tick: written by sim/pil/tick.py (test support,
 * not generated firmware).  The HAL replays the vector's counter values and records the
 * bridge writes; probes 1.. are each module alone on a state copy, the last the whole tick. */
#include "pil.h"
#include "climbgen.h"
#include "hal.h"

CLIMBGEN_STATIC_ASSERT(CLIMBGEN_NUM_AXES == {n}, pil_driver_matches_tree);

static climbgen_t pil_cg;
/* one axis's module states, copied for the module probes (a whole second climbgen_t would not
 * fit the ATmega328P's RAM beside the first); the trajectory probe runs on the real state and
 * the fields traj_step writes (the consumer side: it never writes the queue, the coefficient
 * buffers or the preparation; of the look-ahead ring only la_head and la_seen) are restored
 * afterwards */
static struct {{
    enc_state_t enc;
    gpi_state_t gpi;
}} pil_scratch;
static struct {{
    int32_t start, target, v, v_step;
    uint32_t dwell, dwell_left;
    uint16_t k, n;
    uint8_t head, ready, cur, mode, ff, la_head[2], la_seen[2];
}} pil_traj_saved;

static void pil_traj_keep(const traj_state_t *t)
{{
    pil_traj_saved.start = t->start;
    pil_traj_saved.target = t->target;
    pil_traj_saved.v = t->v;
    pil_traj_saved.v_step = t->v_step;
    pil_traj_saved.dwell = t->dwell;
    pil_traj_saved.dwell_left = t->dwell_left;
    pil_traj_saved.k = t->k;
    pil_traj_saved.n = t->n;
    pil_traj_saved.head = t->head;
    pil_traj_saved.ready = t->ready;
    pil_traj_saved.cur = t->cur;
    pil_traj_saved.mode = t->mode;
    pil_traj_saved.ff = t->ff;
    pil_traj_saved.la_head[0] = t->poly[0].la_head;
    pil_traj_saved.la_head[1] = t->poly[1].la_head;
    pil_traj_saved.la_seen[0] = t->poly[0].la_seen;
    pil_traj_saved.la_seen[1] = t->poly[1].la_seen;
}}

static void pil_traj_restore(traj_state_t *t)
{{
    t->start = pil_traj_saved.start;
    t->target = pil_traj_saved.target;
    t->v = pil_traj_saved.v;
    t->v_step = pil_traj_saved.v_step;
    t->dwell = pil_traj_saved.dwell;
    t->dwell_left = pil_traj_saved.dwell_left;
    t->k = pil_traj_saved.k;
    t->n = pil_traj_saved.n;
    t->head = pil_traj_saved.head;
    t->ready = pil_traj_saved.ready;
    t->cur = pil_traj_saved.cur;
    t->mode = pil_traj_saved.mode;
    t->ff = pil_traj_saved.ff;
    t->poly[0].la_head = pil_traj_saved.la_head[0];
    t->poly[1].la_head = pil_traj_saved.la_head[1];
    t->poly[0].la_seen = pil_traj_saved.la_seen[0];
    t->poly[1].la_seen = pil_traj_saved.la_seen[1];
}}
static struct {{
    int32_t pos;
    int32_t ref_q4;
    int32_t desired_q4;
    int16_t cmd_q14;
    gpi_state_t gpi;
}} pil_probe[CLIMBGEN_NUM_AXES];
static l298n_out_t pil_probe_out[CLIMBGEN_NUM_AXES];
static uint16_t pil_counter[CLIMBGEN_NUM_AXES];
static uint16_t pil_compare[CLIMBGEN_NUM_AXES];
static uint8_t pil_in1[CLIMBGEN_NUM_AXES];
static uint8_t pil_in2[CLIMBGEN_NUM_AXES];
static uint8_t pil_enable[CLIMBGEN_NUM_AXES];
static uint8_t pil_writes[CLIMBGEN_NUM_AXES];

/* ---- hal.h, replaying and recording ---- */
uint16_t hal_encoder_counter(uint8_t axis)
{{
    return (axis < (uint8_t)CLIMBGEN_NUM_AXES) ? pil_counter[axis] : 0U;
}}

uint16_t hal_encoder_errors(uint8_t axis)
{{
    (void)axis;                 /* counter mode: a hardware counter has no transition errors */
    return 0U;
}}

void hal_pwm_write(uint8_t axis, uint16_t compare)
{{
    if (axis < (uint8_t)CLIMBGEN_NUM_AXES) {{
        pil_compare[axis] = compare;
        pil_writes[axis] = (uint8_t)(pil_writes[axis] + 1U);
    }}
}}

void hal_dir_write(uint8_t axis, uint8_t in1, uint8_t in2)
{{
    if (axis < (uint8_t)CLIMBGEN_NUM_AXES) {{
        pil_in1[axis] = in1;
        pil_in2[axis] = in2;
        pil_writes[axis] = (uint8_t)(pil_writes[axis] + 1U);
    }}
}}

void hal_enable(uint8_t axis, uint8_t on)
{{
    if (axis < (uint8_t)CLIMBGEN_NUM_AXES) {{
        pil_enable[axis] = on;
        pil_writes[axis] = (uint8_t)(pil_writes[axis] + 1U);
    }}
}}

/* ---- the unit under test ---- */
static int32_t pil_u32_as_int32(uint32_t v)
{{
    return v <= UINT32_C(0x7FFFFFFF) ? (int32_t)v : -(int32_t)(~v) - 1;
}}

uint16_t pil_uut_state_bytes(void)
{{
    return (uint16_t)sizeof pil_cg;
}}

int32_t pil_uut_event(uint8_t kind, uint8_t nargs, const int32_t *a, uint8_t *ok)
{{
    uint8_t i;
    if (kind == {EV_INIT}U && nargs == {n}U) {{
        for (i = 0U; i < {n}U; ++i) {{
            if (a[i] < 0 || a[i] > 65535) {{
                *ok = 0U;
                return 0;
            }}
            pil_counter[i] = (uint16_t)a[i];
            pil_writes[i] = 0U;
        }}
        climbgen_init(&pil_cg);
        return 0;
    }}
    if (kind == {EV_MOVE}U && nargs == 4U && a[0] >= 0 && a[0] <= 255) {{
        int32_t queued = climbgen_move(&pil_cg, (uint8_t)a[0], a[1], (uint32_t)a[2], (uint32_t)a[3]);
        while (climbgen_service(&pil_cg) != 0U) {{
            /* a move queued between ticks is prepared before the next one */
        }}
        return queued;
    }}
    if (kind == {EV_TICKS}U && nargs == 0U) {{
        return pil_u32_as_int32(pil_cg.ticks);
    }}
    *ok = 0U;
    return 0;
}}

void pil_uut_step(const int32_t *in, int32_t *out)
{{
    const climbgen_axis_t *ax = pil_cg.axis;
    int32_t bad = 0;
    uint8_t i;

    for (i = 0U; i < {n}U; ++i) {{
        pil_counter[i] = (uint16_t)((uint32_t)in[i] & 0xFFFFU);
        pil_writes[i] = 0U;
    }}
    PIL_MARK(1U);
    PIL_MARK(2U);
{"".join(steps)}    PIL_MARK({3 + 8 * n}U);
    climbgen_tick(&pil_cg);
    PIL_MARK({4 + 8 * n}U);
    /* the main loop between two ticks: the look-ahead of every moving axis (at most
     * {LOOKAHEAD_CALLS_PER_AXIS} calls per axis, one sample (theta* and theta_ref) per call; the probe is their
     * sum), then one climbgen_service() slice (the next moves' preparation) */
    PIL_MARK({5 + 8 * n}U);
    for (i = 0U; (i < {LOOKAHEAD_CALLS_PER_AXIS * n}U) && (climbgen_lookahead(&pil_cg) != 0U); ++i) {{
    }}
    PIL_MARK({6 + 8 * n}U);
    PIL_MARK({7 + 8 * n}U);
    (void)climbgen_service(&pil_cg);
    PIL_MARK({8 + 8 * n}U);
{checks}{outs}    out[{nf * n}] = bad;
}}
"""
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
        braked = (top, 0, 0, 1)
        nf = len(FIELDS)
        for ci, (rec, case) in enumerate(zip(records, cases)):
            k = 0
            enc_pos = [0] * len(self.axes)
            last = [0] * len(self.axes)
            gpis = [GpiModel(p) for p in plans]
            faults = [FaultModel(fault_cfg[i], 0, 0) for i in range(len(self.axes))]
            cmds = [0] * len(self.axes)
            ticks = 0
            for item in case.items:
                n = len(self.outputs) if isinstance(item, Step) else 1
                vals = rec.values[k:k + n]
                k += n
                if isinstance(item, Event):
                    if item.kind == EV_INIT:
                        last = [int(c) for c in item.args]
                        enc_pos = [0] * len(self.axes)
                        gpis = [GpiModel(p) for p in plans]
                        faults = [FaultModel(fault_cfg[i], 0, 0) for i in range(len(self.axes))]
                        cmds = [0] * len(self.axes)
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
                    # a latched fault (fault.c, modelled by FaultModel) brakes the axis
                    if faults[i].code == 0 and faults[i].update(
                            enc_pos[i], f["desired_q4"], cmds[i], 0) == 0:
                        cmd = gpis[i].step(f["ref_q4"], enc_pos[i])
                        pins = l298n(cmd, top, int(cfg[a]["min_compare"]), brake,
                                     cfg[a]["invert_motor"])
                    else:
                        cmd = 0
                        pins = braked
                    cmds[i] = cmd
                    want = {"pos": enc_pos[i], "cmd_q14": cmd, "acc1": gpis[i].state.acc1,
                            "acc2": gpis[i].state.acc2, "writes": 3,
                            **dict(zip(("compare", "in1", "in2", "enable"), pins))}
                    for key, v in want.items():
                        if f[key] != v:
                            return (f"case {ci} '{case.name}': {key}_{a} = {f[key]}, "
                                    f"model {v}")
                if vals[-1] != 0:
                    return f"case {ci} '{case.name}': the module probes disagree with the tick"
        return ""

    # -- vectors -------------------------------------------------------------------------
    def cases(self, seed: int, work: Path | None = None) -> list[Case]:
        return tick_cases(self, seed, work)

    def cost_cases(self, work: Path | None = None) -> list[Case]:
        return tick_cost_cases(self, work)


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


def cosim_tick_case(u: TickUut, work: Path, name: str, moves: list[tuple[int, int, int, int]],
                    n: int, c0: list[int]) -> Case:
    """Closed loop: the generated tick, built for the host (ctypes, sim/harness.py), drives the
    nonlinear plant (sim/plant.py); the counters it saw and the moves become the vector."""
    from climbgen.sim.harness import BuildError, HostFirmware, build_host
    from climbgen.sim.plant import BridgeInput

    from .cases import plant_for
    from .targets import PilError

    if u.tree is None:
        raise ValueError("the tick's co-simulation vector needs the generated tree")
    try:
        lib = build_host(u.tree, work / "host-harness")
    except (BuildError, OSError) as exc:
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


def tick_cases(u: TickUut, seed: int, work: Path | None) -> list[Case]:
    """Full tick vector: closed-loop co-simulation, counter wraps, speed limits, the motion queue,
    long idle, seeded random counters and moves."""
    n = len(u.axes)
    cpr = [int(u.design["axes"][a]["counts_per_rev"]) for a in u.axes]
    rng = random.Random(seed * 7919 + 3)
    out: list[Case] = []
    if work is not None:
        turn = [c // 6 for c in cpr]              # pi/3, the paper's move
        moves = [(i, turn[i], 800, 200) for i in range(n)] + [(i, 0, 1, 0) for i in range(n)]
        out.append(cosim_tick_case(u, work, "cosim_case2_and_back", moves, 2200, [0] * n))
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
    rdeltas = [[rng.randint(-40, 40) for _ in range(n)] for _ in range(1000)]
    rmoves = [(k, 0, (rng.randrange(n), rng.randint(-5000, 5000), rng.randint(1, 400),
                      rng.randint(0, 100))) for k in range(0, 1000, 50)]
    out.append(_counter_case("random", f"seed {seed}: random counter steps and moves",
                             [rng.randrange(65536) for _ in range(n)], rdeltas, rmoves))
    return out


def tick_cost_cases(u: TickUut, work: Path | None) -> list[Case]:
    """Cost vector of the tick: a closed-loop move (or an open-loop one) and random counters."""
    n = len(u.axes)
    cpr = [int(u.design["axes"][a]["counts_per_rev"]) for a in u.axes]
    rng = random.Random(11)
    moves = [(i, cpr[i] // 6, 200, 0) for i in range(n)]
    out: list[Case] = []
    if work is not None:
        out.append(cosim_tick_case(u, work, "cosim_move", moves, 250, [0] * n))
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


def case3_cost_case(u: TickUut, work: Path) -> Case:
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
    return cosim_tick_case(u, work, "case3", moves, int(round(sc.duration_s / ts)), [0] * n)
