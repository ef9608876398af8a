"""The cost figures of one generated tree and their presentations: flat keys for
build/bench.json, the text table of ``make bench``, COST.md, and the goal check with its causes.
Nothing here measures (that is :mod:`climbgen.sim.pil.cost`) and nothing asserts a goal.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

from .targets import AVR_HZ
from .uut import Probe

#: Clock assumed for the CPU load at Ts, Hz (AVR: the simulated clock; ARM: typical parts).
CLOCK_HZ: dict[str, float] = {"avr": float(AVR_HZ), "m3": 72e6, "m0plus": 48e6}
CLOCK_NOTE = {"avr": "16 MHz, exact cycles", "m3": "72 MHz (STM32F103 class), 1 instruction/cycle",
              "m0plus": "48 MHz (STM32G0 / SAMD21 class), 1 instruction/cycle"}
COST_TARGETS = ("avr", "m3", "m0plus")
#: (bench key, limit, what): compared and printed, never asserted.
#: the real-time targets of issue #10 (2 axes, the paper's robot, Ts = 1 ms)
GOALS: tuple[tuple[str, float, str], ...] = (
    ("avr_controller_cycles_per_axis", 800, "controller step alone, per axis, ATmega328P cycles"),
    ("avr_tick_cycles", 8000, "worst two-axis tick, ATmega328P cycles (50 % of Ts at 16 MHz)"),
    ("m3_tick_instructions", 1500, "worst two-axis tick, Cortex-M3 executed instructions"),
    ("m3_tick_instructions_idle", 350, "idle two-axis tick, Cortex-M3 executed instructions"),
    ("m0plus_tick_instructions", 3000, "worst two-axis tick, Cortex-M0+ executed instructions"),
)
TOP = 8


@dataclass
class ProbeCost:
    """Cost of one probed call on one target, over every call of the cost vector."""

    unit: str
    probe: Probe
    target: str
    measure: str                      # "cycles" | "instructions"
    values: list[int]
    by_function: list[tuple[str, float]] = field(default_factory=list)
    by_class: list[tuple[str, float]] = field(default_factory=list)
    by_line: list[tuple[str, float, str]] = field(default_factory=list)
    stack: int | None = None
    #: the same splits for the single most expensive call (absolute, not averaged)
    worst_by_class: list[tuple[str, float]] = field(default_factory=list)
    worst_by_line: list[tuple[str, float, str]] = field(default_factory=list)
    worst_by_function: list[tuple[str, float]] = field(default_factory=list)

    @property
    def max(self) -> int:
        return max(self.values)

    @property
    def min(self) -> int:
        return min(self.values)

    @property
    def mean(self) -> float:
        return sum(self.values) / len(self.values)


#: what one control period costs besides the tick: (key part, main-loop probes added to it).
#: "period": the tick plus the look-ahead after it (the reference evaluations that
#: climbgen_lookahead() moves out of the tick: moved, not removed; the work every period needs
#: while the axes move); "period_prep": plus the one preparation slice the PIL main loop runs
PERIODS: tuple[tuple[str, tuple[str, ...]], ...] = (("period", ("lookahead",)),
                                                    ("period_prep", ("lookahead", "service")))


def period_work(probes: list[ProbeCost], target: str, modules: tuple[str, ...] = ("lookahead",)
                ) -> tuple[str, list[int]] | None:
    """(measure, per step of the cost vector: the tick plus the main-loop probes ``modules``
    after it) on ``target``, or None when they were not measured."""
    mine = [pc for pc in probes if pc.target == target and pc.unit == "tick"]
    tick = next((pc for pc in mine if pc.probe.module == "tick"), None)
    extra = [pc for pc in mine if pc.probe.module in modules]
    if tick is None or len(extra) != len(modules) or any(len(pc.values) != len(tick.values)
                                                         for pc in extra):
        return None
    return tick.measure, [v + sum(pc.values[i] for pc in extra) for i, v in enumerate(tick.values)]


def period_keys(probes: list[ProbeCost], suffix: str = "", steps: slice = slice(None)
                ) -> dict[str, float]:
    """``<t>_<period>_<measure>{suffix}_{max,mean}`` for every entry of :data:`PERIODS`:
    :func:`period_work` over ``steps``."""
    out: dict[str, float] = {}
    for t in COST_TARGETS:
        for name, modules in PERIODS:
            got = period_work(probes, t, modules)
            if got is None or not got[1][steps]:
                continue
            measure, vals = got[0], got[1][steps]
            out[f"{t}_{name}_{measure}{suffix}_max"] = max(vals)
            out[f"{t}_{name}_{measure}{suffix}_mean"] = round(sum(vals) / len(vals), 2)
    return out


#: the rows of the load tables beside the tick: (what, main-loop probes added to the tick)
PERIOD_TEXT = (("tick + look-ahead (main loop)", ("lookahead",)),
               ("tick + look-ahead + one preparation slice", ("lookahead", "service")))


@dataclass
class ModuleSize:
    """Flash and static RAM of one generated module (object file) on one target, bytes."""

    target: str
    module: str
    flash: int
    ram: int
    stack_frame: int


@dataclass
class CostReport:
    """Everything measured for one generated tree."""

    design: dict[str, Any]
    probes: list[ProbeCost]
    sizes: list[ModuleSize]
    state_bytes: dict[tuple[str, str], int]
    helpers: dict[str, list[tuple[str, int]]]
    tools: dict[str, str]
    skipped: dict[str, str]
    notes: list[str] = field(default_factory=list)
    #: further measured keys (per-case figures of the tick: ``<t>_tick_<measure>_idle`` ...)
    extra: dict[str, float] = field(default_factory=dict)

    # ------------------------------------------------------------------ numbers
    def keys(self) -> dict[str, float]:
        """Flat {key: number} for build/bench.json."""
        out: dict[str, float] = {}
        worst: dict[tuple[str, str, str], int] = {}
        for pc in self.probes:
            # controller unit: <t>_controller_<measure>_<axis>; tick unit: <t>_tick_<measure>
            # for the whole tick, <t>_tick_<module>_<measure>_<axis> for its module probes
            unit = "" if pc.unit == pc.probe.module else f"{pc.unit}_"
            base = f"{pc.target}_{unit}{pc.probe.module}_{pc.measure}"
            tag = f"{base}_{pc.probe.axis}" if pc.probe.axis else base
            if pc.probe.module == "tick":
                out[tag] = pc.max
            out[f"{tag}_max"] = pc.max
            out[f"{tag}_mean"] = round(pc.mean, 2)
            if pc.probe.module == pc.unit == "controller":
                k = (pc.target, "controller", pc.measure)
                worst[k] = max(worst.get(k, 0), pc.max)
            if pc.stack is not None:
                name = re.sub(r"[^A-Za-z0-9_]+", "_", pc.probe.name).strip("_")
                out[f"stack_bytes_{pc.target}_{unit}{name}"] = pc.stack
        for (t, _, measure), v in worst.items():
            out[f"{t}_controller_{measure}_per_axis"] = v
        out.update(period_keys(self.probes))
        out.update(self.extra)
        ts = float(self.design["ts"])
        for t in COST_TARGETS:
            total = self.tick_cost(t)
            if total is not None:
                out[f"{t}_load_pct"] = round(100.0 * total / (CLOCK_HZ[t] * ts), 3)
                mean = self.tick_cost(t, "mean")
                assert mean is not None
                out[f"{t}_load_mean_pct"] = round(100.0 * mean / (CLOCK_HZ[t] * ts), 3)
        for t in COST_TARGETS:
            mods = [s for s in self.sizes if s.target == t]
            if not mods:
                continue
            for s in mods:
                out[f"flash_bytes_{t}_{s.module}"] = s.flash
                out[f"ram_bytes_{t}_{s.module}"] = s.ram
            # (flash_bytes / ram_bytes themselves are sim/bench_sizes' whole images per port)
            state = max((v for (u, tt), v in self.state_bytes.items() if tt == t), default=0)
            out[f"flash_bytes_{t}_generated"] = sum(s.flash for s in mods)
            out[f"ram_bytes_{t}_generated"] = sum(s.ram for s in mods) + state
        return out

    def tick_cost(self, target: str, how: str = "max") -> float | None:
        """Cost of one control period on ``target`` (``how``: 'max', the worst case, or 'mean'):
        the tick if it is measured, else the controller step of every axis."""
        mine = [p for p in self.probes if p.target == target]
        tick = [p for p in mine if p.probe.module == "tick"]
        if tick:
            return tick[0].max if how == "max" else round(tick[0].mean, 1)
        ctrl = [p for p in mine if p.probe.module == p.unit == "controller"]
        if not ctrl:
            return None
        return sum(p.max for p in ctrl) if how == "max" else round(sum(p.mean for p in ctrl), 1)

    def load_rows(self, target: str) -> list[tuple[str | None, float, float, float]]:
        """The CPU-load rows of ``target``: (what, worst, mean, cost per percent of Ts), first
        the period itself (what = None: :meth:`tick_cost`), then each :meth:`period_rows` row;
        none if the target was not measured.  Costs in cycles (AVR) or instructions."""
        worst, mean = self.tick_cost(target), self.tick_cost(target, "mean")
        if worst is None or mean is None:
            return []
        per_pct = CLOCK_HZ[target] * float(self.design["ts"]) / 100.0
        return [(None, worst, mean, per_pct)] + [(what, float(pw), pm, per_pct)
                                                 for what, pw, pm in self.period_rows(target)]

    def period_rows(self, target: str) -> list[tuple[str, int, float]]:
        """(what, worst, mean) of each :data:`PERIOD_TEXT` row measured on ``target``."""
        out = []
        for what, modules in PERIOD_TEXT:
            got = period_work(self.probes, target, modules)
            if got is not None:
                out.append((what, max(got[1]), sum(got[1]) / len(got[1])))
        return out

    def goals(self) -> list[tuple[str, float, str, float | None]]:
        """(key, limit, what, measured or None) for every goal."""
        k = self.keys()
        return [(key, lim, what, k.get(key)) for key, lim, what in GOALS]

    # ------------------------------------------------------------------ text
    def table(self) -> str:
        """Fixed-width text for ``make bench``: per-call cost, load, sizes, goals."""
        ts = float(self.design["ts"])
        lines = [f"{'target':8s} {'unit':10s} {'call':22s} {'measure':12s} {'min':>7s} "
                 f"{'mean':>9s} {'max':>7s} {'stack B':>7s}"]
        for pc in self.probes:
            st = "" if pc.stack is None else str(pc.stack)
            lines.append(f"{pc.target:8s} {pc.unit:10s} {pc.probe.name:22s} {pc.measure:12s} "
                         f"{pc.min:7d} {pc.mean:9.1f} {pc.max:7d} {st:>7s}")
        for t in COST_TARGETS:
            for what, worst, mean, f in self.load_rows(t):
                if what is None:
                    lines.append(f"{t:8s} one period: worst {worst:g} ({worst / f:.2f} % of Ts), "
                                 f"mean {mean:g} ({mean / f:.2f} %), Ts = {ts * 1e3:g} ms at "
                                 f"{CLOCK_NOTE[t]}")
                else:
                    lines.append(f"{t:8s} {what}: worst {worst:g} ({worst / f:.2f} % of Ts), mean "
                                 f"{mean:.1f} ({mean / f:.2f} %)")
            for how in ("mean", "worst"):
                split = self.module_split(t, how)
                if split:
                    lines.append(f"{t:8s} tick by module ({how}): " + ", ".join(
                        f"{m} {v:.0f}" for m, v in split))
        for s in self.sizes:
            lines.append(f"{s.target:8s} {s.module:22s} flash {s.flash:6d} B  static RAM "
                         f"{s.ram:4d} B  largest frame {s.stack_frame} B")
        for (u, t), v in sorted(self.state_bytes.items()):
            lines.append(f"{t:8s} {u + ' state (caller-owned)':22s} {v} B RAM")
        for t, reason in self.skipped.items():
            lines.append(f"{t:8s} skipped: {reason}")
        lines += [f"note: {n}" for n in self.notes]
        lines += self.goal_lines()
        return "\n".join(lines)

    def goal_lines(self) -> list[str]:
        out = []
        for key, lim, what, got in self.goals():
            if got is None:
                out.append(f"goal {what} < {lim:g}: not measured yet ({key})")
                continue
            if got < lim:
                out.append(f"goal {what} < {lim:g}: met, {got:g} ({100 * got / lim:.0f} % of it)")
                continue
            out.append(f"goal {what} < {lim:g}: MISSED by {got - lim:g} ({100 * (got - lim) / lim:.0f} %)")
            out += ["    " + w for w in self.why(key)]
        return out

    def why(self, key: str) -> list[str]:
        """What dominates the probes behind a goal key (per-call averages)."""
        target = key.split("_")[0]
        unit = "tick" if "_tick_" in key else "controller"
        lim = next(g[1] for g in GOALS if g[0] == key)
        out = []
        for pc in self.probes:
            if pc.target != target or pc.unit != unit or pc.probe.module != unit or (
                    unit == "controller" and pc.max < lim):
                continue
            out.append(f"{pc.probe.name}, worst call ({pc.max} {pc.measure}): " + ", ".join(
                f"{name} {v:.0f}" for name, v in pc.worst_by_class[:5]))
            if unit == "tick":
                for how in ("worst", "mean"):
                    out.append(f"  by module ({how}; each module called alone on the same "
                               "state): " + ", ".join(f"{m} {v:.0f}" for m, v in
                                                      self.module_split(target, how)))
            out.append("  hottest lines of the worst call: " + "; ".join(
                f"{loc} {v:.0f} ({src[:72]})" for loc, v, src in pc.worst_by_line[:3]))
        return out

    def module_split(self, target: str, how: str = "mean") -> list[tuple[str, float]]:
        """Cost per tick of each module (sum over axes of its probe; ``how``: 'mean', or 'worst':
        the module values of the tick's most expensive step), and the rest of the tick
        (climbgen.c glue, HAL calls, call overhead) as 'tick glue + HAL'."""
        mods: dict[str, float] = {}
        tick = None
        mine = [pc for pc in self.probes if pc.target == target and pc.unit == "tick"]
        tick_pc = next((pc for pc in mine if pc.probe.module == "tick"), None)
        if tick_pc is None:
            return []
        at = tick_pc.values.index(tick_pc.max)
        for pc in mine:
            v = pc.mean if how == "mean" else pc.values[at]
            if pc.probe.module == "tick":
                tick = v
            elif pc.probe.module in ("service", "lookahead"):
                continue            # the main loop's look-ahead and preparation: not the tick
            else:
                mods[pc.probe.module] = mods.get(pc.probe.module, 0.0) + v
        if tick is None:
            return []
        return [*mods.items(), ("tick glue + HAL", tick - sum(mods.values()))]

    def markdown(self) -> str:
        """COST.md: the figures, the CPU load at Ts, goals, and where the time goes."""
        d = self.design
        ts = float(d["ts"])
        md = ["# climbgen cost report (processor-in-the-loop)", "",
              f"Measured on the generated code of this directory by `climbgen cost "
              f"--report DIR` (see docs/pil.md).  Ts = {ts * 1e3:g} ms, axes: "
              f"{', '.join(d['axis_order'])}.  Cost vectors: closed-loop moves (co-simulation), "
              "saturation, clamps, random inputs; every run's result hash matched its reference "
              "(the bit-exact model; for the tick, the host build checked against the models of "
              "encoder, controller and L298N).", "",
              *[f"**Note:** {n}" for n in self.notes], *([""] if self.notes else []),
              "## Per call", "",
              "| target | unit | call | measure | min | mean | max (worst) | stack |",
              "|---|---|---|---|---|---|---|---|"]
        for pc in self.probes:
            st = "—" if pc.stack is None else f"{pc.stack} B"
            md.append(f"| {pc.target} | {pc.unit} | `{pc.probe.name}` | {pc.measure} | {pc.min} | "
                      f"{pc.mean:.1f} | {pc.max} | {st} |")
        md += ["", "Cycles: ATmega328P under simavr, exact.  Instructions: executed instructions "
               "under QEMU, exact (QEMU has no cycle model).  Figures include argument set-up, "
               "call and return; the cost of the marks themselves is subtracted.  The tick "
               "unit's module calls are each module alone, on a copy of its state, with the "
               "inputs the tick then uses.  Stack: deepest stack during the call, measured (AVR, "
               "incl. return address and libgcc helpers).",
               "", "## CPU load at Ts", "",
               "| target | clock (assumed) | one period | worst case | load | mean | load |",
               "|---|---|---|---|---|---|---|"]
        for t in COST_TARGETS:
            unit = "cycles" if t == "avr" else "instructions"
            for what, worst, mean, f in self.load_rows(t):
                mean_s = f"{mean:.1f}" if what is not None else f"{mean:g}"
                if what is None:
                    what = "tick" if any(p.probe.module == "tick" and p.target == t
                                         for p in self.probes) else "controller step of every axis"
                md.append(f"| {t} | {CLOCK_NOTE[t]} | {what} | {worst:g} {unit} | "
                          f"{worst / f:.2f} % | {mean_s} | {mean / f:.2f} % |")
        split_targets = [t for t in COST_TARGETS if self.module_split(t)]
        if split_targets:
            names = [m for m, _ in self.module_split(split_targets[0])]
            md += ["", "The tick by module (sum over the axes; mean over the cost vector, and the "
                   "tick's most expensive period):", "",
                   "| target | " + " | ".join(names) + " |",
                   "|---|" + "---|" * len(names)]
            for t in split_targets:
                for how in ("mean", "worst"):
                    vals = dict(self.module_split(t, how))
                    md.append(f"| {t} ({how}) | " + " | ".join(f"{vals[n]:.0f}" for n in names)
                              + " |")
        md += ["", "## Goals (measured, not asserted)", ""]
        md += [f"- {line}" if not line.startswith("    ") else f"  - {line.strip()}"
               for line in self.goal_lines()]
        md += ["", "## Where the time goes", ""]
        for pc in self.probes:
            md.append(f"**{pc.target} {pc.unit} `{pc.probe.name}`** (mean {pc.mean:.1f} "
                      f"{pc.measure}) — " + ", ".join(f"{n} {v:.0f}" for n, v in pc.by_class)
                      + ".  By function: "
                      + ", ".join(f"`{n}` {v:.0f}" for n, v in pc.by_function) + ".")
            md.append("")
            if pc.by_line:
                md += ["| source line | per call | code |", "|---|---|---|"]
                md += [f"| {loc} | {v:.0f} | `{_md_code(src)}` |"
                       for loc, v, src in pc.by_line[:TOP]]
                md.append("")
            if pc.max > 1.5 * pc.mean and pc.worst_by_line:
                md.append(f"Its most expensive call ({pc.max} {pc.measure}): " + ", ".join(
                    f"{n} {v:.0f}" for n, v in pc.worst_by_class) + ".  By function: " + ", ".join(
                    f"`{n}` {v:.0f}" for n, v in pc.worst_by_function) + ".")
                md += ["", "| source line | in that call | code |", "|---|---|---|"]
                md += [f"| {loc} | {v:.0f} | `{_md_code(src)}` |"
                       for loc, v, src in pc.worst_by_line[:TOP]]
                md.append("")
        md += ["## Flash and RAM per module", "",
               "| target | module | flash | static RAM | largest stack frame |", "|---|---|---|---|---|"]
        md += [f"| {s.target} | {s.module} | {s.flash} B | {s.ram} B | {s.stack_frame} B |"
               for s in self.sizes]
        md.append("")
        for (u, t), v in sorted(self.state_bytes.items()):
            md.append(f"- {t}: caller-owned state of `{u}`: {v} B RAM")
        for t, hs in sorted(self.helpers.items()):
            if hs:
                md.append(f"- {t}: libgcc helpers called: " + ", ".join(
                    f"`{n}` ({s} B)" for n, s in hs))
        md += ["", "Sizes are of the module's object (every function of its API), before "
               "the link drops what a program does not call.  On AVR, `const` data without "
               "PROGMEM (`.rodata`) is copied into RAM at start-up, so it counts as both.", "",
               "## Toolchains", ""]
        md += [f"- {t}: {v}" for t, v in sorted(self.tools.items())]
        for t, reason in sorted(self.skipped.items()):
            md.append(f"- {t}: not measured ({reason})")
        return "\n".join(md) + "\n"


def _md_code(src: str) -> str:
    """Source text for a markdown table cell (no pipes, at most 70 characters)."""
    return src[:70].replace("|", "\\|")
