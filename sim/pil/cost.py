"""Cost of the generated code on the target CPUs: cycles, instructions, flash, RAM, stack.

* ATmega328P: **exact cycles** per call.  The driver writes a probe id to GPIOR0 before and
  after each call (``PIL_MARK``); the libsimavr runner stamps ``avr->cycle`` at each write and
  profiles every executed address while a probe is open, so the cost splits exactly by function,
  source line and instruction class, and the deepest stack of the call is measured too.
* Cortex-M3 / M0+: **exact executed instructions** per call, from QEMU's one-instruction-per-
  block execution trace (``-singlestep -d exec,nochain``): the instructions between two entries
  of the never-inlined ``pil_port_mark``.  QEMU has no cycle model; the CPU load below assumes
  one cycle per instruction (a lower bound) at :data:`CLOCK_HZ`.
* Flash / RAM per generated module from ``size -A`` of its object (AVR: ``.rodata`` is RAM
  too), stack frames from ``-fstack-usage``, caller-owned state from the program itself.

The empty probe 0 (two marks back to back) is measured in the same run and subtracted, so a
figure is the call as the caller sees it: argument set-up, call, body, return.  Every cost run
also checks the result hash against the model, so the measured code computed the right numbers.

``python -m sim.pil.cost --report DIR`` measures the generated tree DIR and writes ``DIR/COST.md``
beside REPORT.md; :func:`bench` is the ``make bench`` hook (keys into build/bench.json).
Nothing here asserts a goal: :data:`GOALS` are printed with the margin or the miss and its causes.
"""

from __future__ import annotations

import argparse
import bisect
import re
import subprocess
import sys
import tempfile
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from . import targets, vectors
from .run import load_design, reference
from .targets import AVR_HZ, PilError, Program, Target
from .uut import Probe, Uut, units

#: Clock assumed for the CPU load at Ts, Hz (AVR: the simulated clock; ARM: typical parts).
CLOCK_HZ: dict[str, float] = {"avr": float(AVR_HZ), "m3": 72e6, "m0plus": 48e6}
CLOCK_NOTE = {"avr": "16 MHz, exact cycles", "m3": "72 MHz (STM32F103 class), 1 instruction/cycle",
              "m0plus": "48 MHz (STM32G0 / SAMD21 class), 1 instruction/cycle"}
COST_TARGETS = ("avr", "m3", "m0plus")
#: (bench key, limit, what): compared and printed, never asserted.
GOALS: tuple[tuple[str, float, str], ...] = (
    ("avr_controller_cycles_per_axis", 1000, "controller step alone, per axis, ATmega328P cycles"),
    ("avr_tick_cycles", 4000, "whole two-axis tick, ATmega328P cycles"),
    ("m3_tick_instructions", 400, "whole two-axis tick, Cortex-M3 executed instructions"),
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
            worst, mean = self.tick_cost(t), self.tick_cost(t, "mean")
            if worst is not None and mean is not None:
                f = CLOCK_HZ[t] * ts / 100.0
                lines.append(f"{t:8s} one period: worst {worst:g} ({worst / f:.2f} % of Ts), mean "
                             f"{mean:g} ({mean / f:.2f} %), Ts = {ts * 1e3:g} ms at {CLOCK_NOTE[t]}")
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
              f"Measured on the generated code of this directory by `python -m sim.pil.cost "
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
            worst, mean = self.tick_cost(t), self.tick_cost(t, "mean")
            if worst is None or mean is None:
                continue
            what = "tick" if any(p.probe.module == "tick" and p.target == t for p in self.probes) \
                else "controller step of every axis"
            unit = "cycles" if t == "avr" else "instructions"
            f = CLOCK_HZ[t] * ts / 100.0
            md.append(f"| {t} | {CLOCK_NOTE[t]} | {what} | {worst:g} {unit} | {worst / f:.2f} % | "
                      f"{mean:g} | {mean / f:.2f} % |")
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


# ---------------------------------------------------------------------------- binary tools
def _tool(t: Target, name: str) -> str:
    return {"avr": "avr-", "m3": "arm-none-eabi-", "m0plus": "arm-none-eabi-"}[t.name] + name


_BINUTILS_CACHE: dict[tuple[str, str, float], str] = {}


def _binutil(t: Target, tool: str, args: list[str], elf: Path) -> str:
    """stdout of a binutils tool on an ELF (cached per file version)."""
    key = (tool + " ".join(args), str(elf), elf.stat().st_mtime)
    if key not in _BINUTILS_CACHE:
        _BINUTILS_CACHE[key] = subprocess.run([_tool(t, tool), *args, str(elf)],
                                              capture_output=True, text=True, check=True).stdout
    return _BINUTILS_CACHE[key]


def _symbols(t: Target, elf: Path) -> tuple[list[int], list[str], dict[str, int]]:
    """Function start addresses (sorted), their names, and sizes by name."""
    out = _binutil(t, "nm", ["-n", "-S"], elf)
    addrs: list[int] = []
    names: list[str] = []
    sizes: dict[str, int] = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "Tt":
            addr = int(parts[0], 16) & ~1
            addrs.append(addr)
            names.append(parts[3])
            sizes[parts[3]] = int(parts[1], 16)
        elif len(parts) == 3 and parts[1] in "Tt" and not parts[2].startswith("."):
            addrs.append(int(parts[0], 16) & ~1)
            names.append(parts[2])
    return addrs, names, sizes


def _func(addrs: list[int], names: list[str], pc: int) -> str:
    i = bisect.bisect_right(addrs, pc) - 1
    return names[i] if i >= 0 else "?"


_MNEMONICS_CACHE: dict[tuple[str, float], tuple[dict[int, str], set[int]]] = {}


def _mnemonics(t: Target, elf: Path) -> tuple[dict[int, str], set[int]]:
    """:func:`_parse_mnemonics`, cached per file version."""
    key = (str(elf), elf.stat().st_mtime)
    if key not in _MNEMONICS_CACHE:
        _MNEMONICS_CACHE[key] = _parse_mnemonics(t, elf)
    return _MNEMONICS_CACHE[key]


def _parse_mnemonics(t: Target, elf: Path) -> tuple[dict[int, str], set[int]]:
    """Mnemonic at every address, and the addresses of the loop control (``dec``/``brne``) of
    bit-by-bit shift loops (AVR: a 32-bit shift by a constant that is not a whole number of bytes
    compiles, at -Os, into a loop of one-bit shifts; its counter belongs to the shift)."""
    out = _binutil(t, "objdump", ["-d"], elf)
    pat = re.compile(r"^\s*([0-9a-f]+):\s+(?:[0-9a-f]{2,8}\s)+\s*([a-z][a-z0-9.]*)(.*)$")
    rows: list[tuple[int, str, str]] = []
    for line in out.splitlines():
        g = pat.match(line)
        if g:
            rows.append((int(g.group(1), 16), g.group(2), g.group(3)))
    mn = {pc: m for pc, m, _ in rows}
    loops: set[int] = set()
    if t.name == "avr":
        shifts = dict(_AVR_CLASSES)["shift/rotate"]
        index = {pc: i for i, (pc, _, _) in enumerate(rows)}
        for i, (pc, m, rest) in enumerate(rows):
            tgt = re.search(r";\s*0x([0-9a-f]+)", rest)
            if m != "brne" or not tgt or int(tgt.group(1), 16) >= pc:
                continue
            j = index.get(int(tgt.group(1), 16))
            body = rows[j:i] if j is not None else []
            if body and body[-1][1] == "dec" and all(b[1] in shifts for b in body[:-1]):
                loops.update((body[-1][0], pc))
    return mn, loops


def _lines(t: Target, elf: Path, pcs: Iterable[int]) -> dict[int, tuple[str, str]]:
    """Per address: (file:line, where) with ``where`` the innermost function and, for code
    inlined from a helper, the line of its call site (``gpi_asr, called at line 129``)."""
    pcs = sorted(set(pcs))
    if not pcs:
        return {}
    out = subprocess.run([_tool(t, "addr2line"), "-a", "-f", "-i", "-e", str(elf),
                          *(hex(p) for p in pcs)], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    frames: dict[int, list[tuple[str, str]]] = {}
    cur: list[tuple[str, str]] = []
    k = 0
    while k < len(out):
        if out[k].startswith("0x"):
            cur = frames.setdefault(int(out[k], 16), [])
            k += 1
            continue
        cur.append((out[k], out[k + 1].split(" (discriminator")[0]))
        k += 2
    res = {}
    for pc, fr in frames.items():
        func, loc = fr[0]
        if loc.startswith("??") or loc.endswith(":0") or loc.endswith(":?"):
            continue
        where = func if len(fr) == 1 else f"{func}, called at line {fr[-1][1].rsplit(':', 1)[1]}"
        res[pc] = (loc, where)
    return res


_FUNC_DEF = re.compile(r"^[A-Za-z_][\w \t*]*?\b(\w+)\s*\([^;]*$")
_AVR_CLASSES = (
    ("multiply", ("mul", "muls", "mulsu", "fmul", "fmuls", "fmulsu")),
    ("shift/rotate", ("lsl", "lsr", "asr", "ror", "rol", "swap")),
    ("add/sub/logic/compare", ("add", "adc", "adiw", "sub", "subi", "sbc", "sbci", "sbiw", "and",
                               "andi", "or", "ori", "eor", "com", "neg", "inc", "dec", "tst",
                               "clr", "ser", "cp", "cpc", "cpi", "cpse", "sbrc", "sbrs", "bst",
                               "bld", "sbr", "cbr")),
    ("load/store/move", ("ld", "ldd", "lds", "st", "std", "sts", "mov", "movw", "ldi", "push",
                         "pop", "in", "out", "lpm")),
)
_ARM_CLASSES = (
    ("multiply", ("mul", "muls", "mla", "mls", "smull", "umull", "smlal", "umlal", "smulbb")),
    ("shift/rotate", ("lsl", "lsls", "lsr", "lsrs", "asr", "asrs", "ror", "rors")),
    ("add/sub/logic/compare", ("add", "adds", "adc", "adcs", "sub", "subs", "sbc", "sbcs", "rsb",
                               "rsbs", "and", "ands", "orr", "orrs", "eor", "eors", "bic",
                               "bics", "mvn", "mvns", "cmp", "cmn", "tst", "teq", "neg",
                               "negs", "sxth", "sxtb", "uxth", "uxtb", "ssat", "usat", "clz")),
    ("load/store/move", ("ldr", "ldrd", "ldrh", "ldrsh", "ldrb", "ldrsb", "ldm", "ldmia", "str",
                         "strd", "strh", "strb", "stm", "stmia", "push", "pop", "mov", "movs",
                         "movw", "movt")),
)
_COND = ("eq", "ne", "cs", "cc", "hs", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt",
         "gt", "le", "al")


def _classify(target: str, mnemonic: str, func: str, in_shift_loop: bool = False) -> str:
    if in_shift_loop:
        return "shift/rotate"
    if func.startswith(("__mul", "__umul", "__usmul", "__aeabi_lmul", "__muldi")):
        return "multiply"
    if func.startswith(("__ashl", "__ashr", "__lshr", "__aeabi_l")):
        return "shift/rotate"
    if func.startswith(("__div", "__udiv", "__aeabi_i", "__aeabi_ui", "__mod", "__umod")):
        return "divide"
    mn = mnemonic.split(".")[0]
    classes = _AVR_CLASSES if target == "avr" else _ARM_CLASSES
    cands = [mn] + ([mn[:-2]] if len(mn) > 3 and mn[-2:] in _COND else [])
    for cand in cands:
        for name, members in classes:
            if cand in members:
                return name
    return "branch/call/return"


# ---------------------------------------------------------------------------- measurement
def _profile(pc_cost: dict[int, int], calls: int, prog: Program, t: Target,
             overhead: float, generated: set[str]) -> tuple[list, list, list, list[str]]:
    """Per-call split of a probe's profile by function, instruction class and source line."""
    addrs, names, _ = _symbols(t, prog.elf)
    mn, loops = _mnemonics(t, prog.elf)
    loc = _lines(t, prog.elf, pc_cost)
    by_func: dict[str, float] = defaultdict(float)
    by_class: dict[str, float] = defaultdict(float)
    by_line: dict[tuple[str, str], float] = defaultdict(float)
    helpers: set[str] = set()
    for pc, c in pc_cost.items():
        f = _func(addrs, names, pc)
        per = c / calls
        key = "call set-up/return" if f.startswith("pil_") else f
        by_func[key] += per
        if f.startswith("__"):
            helpers.add(f)
        if not f.startswith("pil_"):
            by_class[_classify(t.name, mn.get(pc, "?"), f, pc in loops)] += per
        if pc in loc and Path(loc[pc][0].rsplit(":", 1)[0]).stem in generated:
            by_line[loc[pc]] += per
    by_func["call set-up/return"] -= overhead
    by_class["call set-up/return"] = by_func["call set-up/return"]
    src_cache: dict[str, list[str]] = {}

    def rows_of(path: str) -> list[str]:
        if path not in src_cache:
            try:
                src_cache[path] = Path(path).read_text().splitlines()
            except OSError:
                src_cache[path] = []
        return src_cache[path]

    def describe(location: str, where: str) -> str:
        """'<function>: <code>', naming an inlined helper by the definition around the line."""
        path, _, line = location.rpartition(":")
        rows = rows_of(path)
        n = int(line) if line.isdigit() else 0
        code = rows[n - 1].strip() if 0 < n <= len(rows) else ""
        enclosing = ""
        for k in range(min(n, len(rows)) - 1, -1, -1):
            m = _FUNC_DEF.match(rows[k])
            if m:
                enclosing = m.group(1)
                break
        func = where.split(",")[0]
        if enclosing and enclosing != func:
            where = f"{enclosing}, inlined into {where}"
        return f"{where}: {code}"

    lines = sorted(((f"{Path(k.rsplit(':', 1)[0]).name}:{k.rsplit(':', 1)[1]}", v,
                     describe(k, fn)) for (k, fn), v in by_line.items()),
                   key=lambda x: (-x[1], x[0]))
    return (sorted(by_func.items(), key=lambda x: (-x[1], x[0])),
            sorted(by_class.items(), key=lambda x: (-x[1], x[0])), lines, sorted(helpers))


def _check_hash(cases: Sequence[vectors.Case], records: Sequence[vectors.Record], text: str,
                t: Target, u: Uut) -> None:
    exp = vectors.assemble(records, cases)
    want = f"H {exp.hash:08x}"
    if want not in text.splitlines():
        raise PilError(f"{t.name}: cost run of {u.name} computed different numbers "
                       f"(printed {text.strip()!r}, expected {want!r})")


def _pairs(ids: list[int], stamps: list[int], nprobes: int, t: str) -> dict[int, list[int]]:
    if len(ids) % 2 or any(ids[i] != 2 * (i // 2 % nprobes) + 1 + (i % 2)
                           for i in range(len(ids))):
        raise PilError(f"{t}: unexpected mark sequence {ids[:12]}...")
    per: dict[int, list[int]] = defaultdict(list)
    for i in range(0, len(ids), 2):
        per[(ids[i] - 1) // 2].append(stamps[i + 1] - stamps[i])
    return per


@dataclass
class CostVector:
    """The cost vector of a unit and its reference (computed once, used on every target)."""

    cases: list[vectors.Case]
    records: list[vectors.Record]


def cost_vector(u: Uut, tree: Path, work: Path) -> CostVector:
    """The unit's cost vector and the reference its result hash must match."""
    cases = u.cost_cases(work / "cost" / u.name / "cosim")
    return CostVector(cases, reference(u, cases, tree, work / "cost-reference"))


def measure(u: Uut, t: Target, tree: Path, work: Path,
            vec: CostVector | None = None) -> tuple[list[ProbeCost], Program, int]:
    """Per-call cost of every probe of ``u`` on ``t``; also the program and the state bytes."""
    vec = vec or cost_vector(u, tree, work)
    cases = vec.cases
    nin = len(u.inputs)
    data = vectors.encode(cases, nin)
    wdir = work / "cost" / u.name / t.name
    prog = targets.build(t, u.sources(tree), tree, u.driver(),
                         vectors.c_source(data, f"{u.name} cost vector"), wdir, quiet=True)
    nprobes = len(u.probes) + 1
    generated = {s.stem for s in u.sources(tree)}
    profile: dict[int, dict[int, int]] = defaultdict(lambda: defaultdict(int))
    worst: dict[int, dict[int, int]] = defaultdict(dict)     # each probe's most expensive call
    stacks: dict[int, int] = {}
    if t.runner == "simavr":
        res = targets.run(prog, wdir, marks=True, profile=wdir / "profile.txt")
        ids = [m[0] for m in res.marks]
        stamps = [m[1] for m in res.marks]
        for line in (wdir / "profile.txt").read_text().splitlines():
            parts = line.split()
            if parts[0] == "stack":
                stacks[int(parts[1])] = int(parts[2])
            elif parts[0] == "worst":
                worst[int(parts[1])][int(parts[2])] = int(parts[3])
            else:
                profile[int(parts[0])][int(parts[1])] += int(parts[2])
        measure_name = "cycles"
    else:
        trace = wdir / "trace.log"
        res = targets.run(prog, wdir, trace=trace)
        addrs, names, _ = _symbols(t, prog.elf)
        mark = addrs[names.index("pil_port_mark")]
        ids, stamps = [], []
        open_probe = -1
        call: dict[int, int] = defaultdict(int)
        with trace.open("rb") as fh:
            for i, line in enumerate(fh):
                parts = line.split(b"/")
                if len(parts) < 2:
                    continue
                pc = int(parts[1], 16)
                if pc == mark:
                    if open_probe >= 0 and sum(call.values()) > sum(worst[open_probe].values()):
                        worst[open_probe] = dict(call)
                    call.clear()
                    k = len(ids)
                    mid = 2 * (k // 2 % nprobes) + 1 + (k % 2)
                    ids.append(mid)
                    stamps.append(i)
                    open_probe = (mid - 1) // 2 if mid % 2 else -1
                if open_probe >= 0:
                    profile[open_probe][pc] += 1
                    call[pc] += 1
        trace.unlink()
        measure_name = "instructions"
    if res.status != 0:
        raise PilError(f"{t.name}: cost run exited with {res.status}: {res.stderr[-300:]}")
    _check_hash(cases, vec.records, res.text, t, u)
    per = _pairs(ids, stamps, nprobes, t.name)
    calib = per[0]
    if len(set(calib)) != 1:
        raise PilError(f"{t.name}: mark overhead not constant: {sorted(set(calib))}")
    over = calib[0]
    out = []
    for k, probe in enumerate(u.probes, start=1):
        vals = [v - over for v in per[k]]
        pf, pcl, pl, _ = _profile(profile[k], len(vals), prog, t, over, generated)
        wf, wcl, wl, _ = _profile(worst[k], 1, prog, t, over, generated)
        out.append(ProbeCost(u.name, probe, t.name, measure_name, vals, pf, pcl, pl,
                             stacks.get(k), wcl, wl, wf))
    state = 0
    for line in res.text.splitlines():
        if line.startswith("Z "):
            state = int(line[2:], 16)
    return out, prog, state


def module_sizes(t: Target, prog: Program, modules: Iterable[str]) -> list[ModuleSize]:
    """Flash / static RAM / largest frame of each generated module's object."""
    out = []
    for mod in modules:
        obj = prog.objects[mod]
        text = subprocess.run([_tool(t, "size"), "-A", str(obj)], capture_output=True,
                              text=True, check=True).stdout
        flash = ram = 0
        for line in text.splitlines():
            parts = line.split()
            if len(parts) < 2 or not parts[1].isdigit():
                continue
            name, size = parts[0], int(parts[1])
            if name.startswith((".text", ".rodata")):
                flash += size
                if name.startswith(".rodata") and t.name == "avr":
                    ram += size
            elif name.startswith(".data"):
                flash += size
                ram += size
            elif name.startswith(".bss") or name == "COMMON":
                ram += size
        su = obj.with_suffix(".su")
        frames = [int(ln.split("\t")[1]) for ln in su.read_text().splitlines()] if su.is_file() else []
        out.append(ModuleSize(t.name, mod, flash, ram, max(frames, default=0)))
    return out


def _version(cmd: str) -> str:
    try:
        r = subprocess.run([cmd, "--version"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return "not installed"
    return (r.stdout or r.stderr).splitlines()[0].strip() if (r.stdout or r.stderr) else "?"


def collect(tree: Path, work: Path, target_names: Sequence[str] = COST_TARGETS,
            unit_names: Sequence[str] | None = None) -> CostReport:
    """Measure every unit of ``tree`` on every available cost target."""
    design = load_design(tree)
    found = [u for u in units(design, tree) if not unit_names or u.name in unit_names]
    probes: list[ProbeCost] = []
    sizes: list[ModuleSize] = []
    state: dict[tuple[str, str], int] = {}
    helpers: dict[str, list[tuple[str, int]]] = {}
    skipped: dict[str, str] = {}
    tools: dict[str, str] = {}
    vecs: dict[str, CostVector] = {}
    for name in target_names:
        t = targets.TARGETS[name]
        missing = t.missing()
        if missing:
            skipped[name] = "missing " + ", ".join(missing)
            continue
        tools[name] = _version(t.cc[0])
        seen_modules: set[str] = set()
        used: set[str] = set()
        symsize: dict[str, int] = {}
        for u in found:
            if u.name not in vecs:
                vecs[u.name] = cost_vector(u, tree, work)
            got, prog, sb = measure(u, t, tree, work, vecs[u.name])
            probes += got
            state[(u.name, name)] = sb
            mods = [s.stem for s in u.sources(tree) if s.stem not in seen_modules]
            seen_modules.update(mods)
            sizes += module_sizes(t, prog, mods)
            for pc in got:
                used.update(f for f, _ in pc.by_function if f.startswith("__"))
            symsize.update(_symbols(t, prog.elf)[2])
        helpers[name] = [(h, symsize.get(h, 0)) for h in sorted(used)]
    if "avr" in tools:
        tools["simavr"] = ("libsimavr " + _pkg_version("libsimavr2")).strip()
    if "m3" in tools or "m0plus" in tools:
        tools["qemu"] = _version("qemu-system-arm")
    notes = []
    traj = tree / "trajectory.c"
    if any(u.name == "tick" for u in found) and traj.is_file() and "STAND-IN" in traj.read_text():
        notes.append("trajectory.c in this tree is a TEST STAND-IN (tests/fwbuild.py, int64 "
                     "arithmetic), not the generated module: the tick and trajectory figures "
                     "show the PIL works, not what the real tick costs.")
    return CostReport(design, probes, sizes, state, helpers, tools, skipped, notes)


def _pkg_version(pkg: str) -> str:
    try:
        r = subprocess.run(["dpkg-query", "-W", "-f=${Version}", pkg], capture_output=True,
                           text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return ""
    return r.stdout.strip() if r.returncode == 0 else ""


# ---------------------------------------------------------------------------- entry points
def write_report(tree: Path, work: Path) -> Path:
    """Measure ``tree`` and write ``tree/COST.md`` (with a climbgen banner: regenerating the
    tree removes it, since the figures describe the code that was measured)."""
    from codegen.render import with_banner

    rep = collect(tree, work)
    path = tree / "COST.md"
    path.write_text(with_banner("COST.md", "md", rep.markdown(), rep.design))
    print(rep.table())
    return path


def bench() -> dict[str, float]:
    """``make bench`` hook: cost of the paper robot's generated code (--pole -50)."""
    from codegen import config, output, pipeline, render

    with tempfile.TemporaryDirectory(prefix="pil-cost-") as tmp:
        tree = Path(tmp) / "fw"
        output.write_tree(tree, render.render(pipeline.build(config.paper_robot())))
        rep = collect(tree, Path(tmp) / "work")
    print(rep.table())
    return rep.keys()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.pil.cost", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    g = parser.add_mutually_exclusive_group(required=True)
    g.add_argument("--report", type=Path, metavar="DIR",
                   help="measure the generated tree DIR and write DIR/COST.md")
    g.add_argument("--tree", type=Path, metavar="DIR", help="measure DIR and print the table")
    parser.add_argument("--work", type=Path, default=None, help="build directory (default: temp)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="pil-cost-") as tmp:
        work = args.work or Path(tmp)
        try:
            if args.report:
                print(f"wrote {write_report(args.report, work)}")
            else:
                print(collect(args.tree, work).table())
        except PilError as exc:
            print(f"sim.pil.cost: {exc}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
