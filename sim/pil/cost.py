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

``climbgen cost --report DIR`` measures the generated tree DIR and writes ``DIR/COST.md``
beside REPORT.md; :func:`bench` is the ``make bench`` hook (keys into build/bench.json).
Nothing here asserts a goal: :data:`GOALS` are printed with the margin or the miss and its causes.
"""
from __future__ import annotations

import subprocess
import tempfile
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, Sequence

if TYPE_CHECKING:
    from climbgen.codegen.config import RobotSpec

from . import targets, vectors
from .cost_report import (CLOCK_HZ, CLOCK_NOTE, COST_TARGETS, GOALS, CostReport, ModuleSize,
                          ProbeCost, period_keys)
from .profile import split, symbols, tool
from .run import load_design, reference, units
from .targets import PilError, Program, Target
from .tick import TickUut, case3_cost_case
from .uut import Uut

__all__ = ["CLOCK_HZ", "CLOCK_NOTE", "COST_TARGETS", "GOALS", "CostReport", "ModuleSize",
           "ProbeCost", "bench", "collect", "measure", "module_sizes", "write_report"]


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
    cases = u.cost_cases(closed_loop=True)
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
                         vectors.c_source(data, f"{u.name} cost vector"), wdir, quiet=True,
                         line_tables=True)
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
        addrs, names, _ = symbols(t, prog.elf)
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
        pf, pcl, pl, _ = split(profile[k], len(vals), prog, t, over, generated)
        wf, wcl, wl, _ = split(worst[k], 1, prog, t, over, generated)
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
        text = subprocess.run([tool(t, "size"), "-A", str(obj)], capture_output=True,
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
    extra: dict[str, float] = {}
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
            extra.update(case_keys(got, vecs[u.name].cases))
            state[(u.name, name)] = sb
            mods = [s.stem for s in u.sources(tree) if s.stem not in seen_modules]
            seen_modules.update(mods)
            sizes += module_sizes(t, prog, mods)
            for pc in got:
                used.update(f for f, _ in pc.by_function if f.startswith("__"))
            symsize.update(symbols(t, prog.elf)[2])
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
    return CostReport(design, probes, sizes, state, helpers, tools, skipped, notes, extra)


#: cases of the tick's cost vector with their own keys ``<t>_tick_<measure>_<case>_{max,mean}``
CASE_KEYS = ("idle", "full_queue_start", "case3")


def case_keys(got: Sequence[ProbeCost], cases: Sequence[vectors.Case]) -> dict[str, float]:
    """Worst and mean tick of the cases named in :data:`CASE_KEYS`; ``<t>_tick_<measure>_idle``
    is the worst tick of the idle case (no move queued); ``<t>_period_<measure>_<case>_*`` the
    same for the tick plus the main loop's service calls after it."""
    out: dict[str, float] = {}
    at = 0
    for case in cases:
        if case.name in CASE_KEYS:
            out.update(period_keys(list(got), f"_{case.name}", slice(at, at + case.steps)))
        at += case.steps
    for pc in got:
        if pc.probe.module != "tick":
            continue
        at = 0
        for case in cases:
            vals = pc.values[at:at + case.steps]
            at += case.steps
            if case.name in CASE_KEYS and vals:
                base = f"{pc.target}_tick_{pc.measure}_{case.name}"
                out[f"{base}_max"] = max(vals)
                out[f"{base}_mean"] = round(sum(vals) / len(vals), 2)
        idle = f"{pc.target}_tick_{pc.measure}_idle_max"
        if idle in out:
            out[f"{pc.target}_tick_{pc.measure}_idle"] = out[idle]
    return out


def case3_keys(tree: Path, work: Path) -> dict[str, float]:
    """ATmega328P cycles of the tick during the paper's case 3 (closed loop, 7.8 s):
    ``avr_tick_cycles_case3_{max,mean}``; empty without simavr."""

    t = targets.TARGETS["avr"]
    if t.missing():
        return {}
    design = load_design(tree)
    u = next(x for x in units(design, tree) if isinstance(x, TickUut))
    cases = [case3_cost_case(u)]
    vec = CostVector(cases, reference(u, cases, tree, work / "case3-reference"))
    got, _, _ = measure(u, t, tree, work / "case3", vec)
    return case_keys(got, cases)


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
    from climbgen.codegen.output import write_files
    from climbgen.codegen.render import with_banner

    rep = collect(tree, work)
    path = tree / "COST.md"
    write_files({path: with_banner("COST.md", "md", rep.markdown(), rep.design)})
    print(rep.table())
    return path


#: the second robot of the bench (no target: regressions show): ts = 2 ms, 4096 counts/rev
SECOND_ROBOT_PREFIX = "ts2ms_cpr4096_"


def second_robot() -> "RobotSpec":
    """The paper's two axes at ts = 2 ms with 4096-count encoders."""
    from climbgen.codegen import config

    axes = {"left": {"A": 159.0, "B": 11.0, "counts_per_rev": 4096},
            "right": {"A": 260.0, "B": 13.0, "counts_per_rev": 4096}}
    return config.from_mapping({"ts": 0.002, "axes": axes})


def bench() -> dict[str, float]:
    """``make bench`` hook: cost of the paper robot's generated code (--pole -50), and the same
    keys with :data:`SECOND_ROBOT_PREFIX` for :func:`second_robot`."""
    from climbgen.codegen import config, output, pipeline, render

    out: dict[str, float] = {}
    for prefix, spec in (("", config.paper_robot()), (SECOND_ROBOT_PREFIX, second_robot())):
        with tempfile.TemporaryDirectory(prefix="pil-cost-") as tmp:
            tree = Path(tmp) / "fw"
            output.write_tree(tree, render.render(pipeline.build(spec)))
            rep = collect(tree, Path(tmp) / "work")
            keys = rep.keys()
            keys.update(case3_keys(tree, Path(tmp) / "work"))
        if "avr_tick_cycles_case3_mean" in keys:
            # the avr_tick_cycles_mean is the mean during case 3; the cost vector's
            # mean stays available under its own name
            keys["avr_tick_cycles_mean_cost_vector"] = keys["avr_tick_cycles_mean"]
            keys["avr_tick_cycles_mean"] = keys["avr_tick_cycles_case3_mean"]
            keys["avr_tick_cycles_max"] = max(keys["avr_tick_cycles_max"],
                                              keys["avr_tick_cycles_case3_max"])
        print(rep.table())
        out.update({prefix + k: v for k, v in keys.items()})
    return out
