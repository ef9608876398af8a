"""``make bench``: measured numbers, printed as a table and written to build/bench.json.

Every benchmark is a function returning {key: number}; they run in order and their results are
merged.  Nothing here asserts a target: it measures and prints.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

from climbgen.codegen.output import write_files

Result = dict[str, float | dict[str, int]]
Bench = Callable[[], Result]


def _cli_run(args: list[str], cache: Path | None = None) -> tuple[float, float]:
    """(wall, CPU) seconds of one ``climbgen ARGS`` in a new process (CPU: user + system of it
    and its children, the honest number on a loaded machine); ``cache`` is its
    ``CLIMBGEN_CACHE_DIR`` (compiled templates, derivation results), default the user's."""
    env = dict(os.environ)
    if cache is not None:
        env["CLIMBGEN_CACHE_DIR"] = str(cache)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "climbgen", *args], check=True, capture_output=True,
                   env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _cli_wall(args: list[str], cache: Path | None = None) -> float:
    return _cli_run(args, cache)[0]


def bench_generate(runs: int = 5) -> Result:
    """Wall time of ``climbgen --pole -50 --out DIR`` in a new process (a cold interpreter):
    ``generate_uncached_s`` with an empty cache (the first run after installing), then
    ``generate_cold_s`` (the median of ``runs``) with the cache that first run left (compiled
    templates, derivation results).  The cache is the bench's own, never the user's."""
    measured = []
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "cache"
        uncached = _cli_wall(["--pole", "-50", "--out", str(Path(tmp) / "first")], cache=cache)
        for i in range(runs):
            measured.append(_cli_run(["--pole", "-50", "--out", str(Path(tmp) / f"fw{i}")],
                                     cache=cache))
    walls = [w for w, _ in measured]
    return {"generate_cold_s": statistics.median(walls), "generate_cold_s_min": min(walls),
            "generate_cold_cpu_s": statistics.median(c for _, c in measured),
            "generate_uncached_s": uncached}


def bench_sim_case2() -> Result:
    """Wall time of ``climbgen sim --scenario case2 --out DIR`` end to end in a new process:
    ``sim_case2_cold_s`` with an empty cache directory (nothing compiled, derived or built
    before) and a new DIR, ``sim_case2_warm_s`` when the same command ran before (the design's
    host library is in the build cache: nothing derived, rendered or compiled).  ``*_cpu_s``:
    user + system time of the process and its children (the compiler), the figure that does
    not depend on the other load of the machine."""
    with tempfile.TemporaryDirectory() as tmp:
        args = ["sim", "--scenario", "case2", "--out", str(Path(tmp) / "sim")]
        cold = _cli_run(args, cache=Path(tmp) / "cache")
        warm = _cli_run(args, cache=Path(tmp) / "cache")
    return {"sim_case2_cold_s": cold[0], "sim_case2_warm_s": warm[0],
            "sim_case2_cold_cpu_s": cold[1], "sim_case2_warm_cpu_s": warm[1]}


def bench_identify(runs: int = 3) -> Result:
    """``climbgen identify`` of the sample logs that ship in the package (codegen/samples:
    ramp.csv and steps.csv, 5.6 s and 5.1 s at 1 kHz) in a new process, the median of ``runs``:
    ``identify_samples_s`` wall, ``identify_samples_cpu_s`` user + system (imports included)."""
    samples = Path(__file__).resolve().parent.parent / "codegen" / "samples"
    args = ["identify", str(samples / "ramp.csv"), str(samples / "steps.csv"), "--json"]
    measured = [_cli_run(args) for _ in range(runs)]
    return {"identify_samples_s": statistics.median(w for w, _ in measured),
            "identify_samples_cpu_s": statistics.median(c for _, c in measured)}


def bench_margins(runs: int = 5) -> Result:
    """In-process time of the margins, A/B ranges and noise of every axis of the paper robot."""
    from climbgen.codegen import config, discrete, fixedpoint, pipeline

    spec = config.paper_robot()
    prepared = []
    for ax in spec.axes:
        ctrl = discrete.discretize(ax, spec.ts_s, spec.discretization)
        plant = discrete.zoh_plant(ax, spec.ts_s)
        plan, _ = pipeline.choose_plan(ax, ctrl, plant, spec.ts_s)
        loops = pipeline.loops(plant, ctrl, fixedpoint.quantized_realization(plan), spec.ts_s)
        prepared.append((ax, plant, loops))
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        for ax, plant, loops in prepared:
            pipeline.robustness_data(ax, spec, plant, loops["quantized"], loops["float"])
        times.append(time.perf_counter() - t0)
    return {"margins_all_axes_s_min": min(times), "margins_all_axes_s_median":
            statistics.median(times)}


def bench_tune() -> Result:
    """Wall time of ``climbgen tune --scenario case3`` on the paper robot, and its run count."""
    with tempfile.TemporaryDirectory() as tmp:
        wall = _cli_wall(["tune", "--scenario", "case3", "--out", str(Path(tmp) / "tune")])
        runs = json.loads((Path(tmp) / "tune" / "tune.json").read_text())["runs"]
    return {"tune_case3_s": wall, "tune_case3_runs": runs}


def bench_cosim() -> Result:
    """Wall time of the four built-in scenarios (firmware already built), ticks per second."""
    from climbgen.codegen import config
    from climbgen.sim import cosim, scenarios

    spec = config.paper_robot()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        cosim.run(scenarios.BUILTIN["case2"], spec, work)          # generate + build once
        ticks = 0
        t0 = time.perf_counter()
        for sc in scenarios.BUILTIN.values():
            cosim.run(sc, spec, work)
            ticks += int(round((sc.duration_s + cosim.PREROLL_S) / spec.ts_s))
        wall = time.perf_counter() - t0
    return {"cosim_four_scenarios_s": wall, "cosim_ticks_per_s": ticks / wall}


def bench_batch(n: int = 1000) -> Result:
    """case3 for ``n`` identical robots in one batch (sim/batch.py) against the single-robot
    loop (sim/cosim.py), same firmware, same run; and ``n`` drawn robots (the default spread
    of climbgen robust, one process), whose plants leave lock step."""
    from climbgen.codegen import config
    from climbgen.sim import batch, cosim, robust, scenarios

    spec = config.paper_robot()
    sc = scenarios.BUILTIN["case3"]
    ticks = int(round((sc.duration_s + cosim.PREROLL_S) / spec.ts_s))
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp)
        lib = cosim.firmware_for(spec, sc.feedforward, cache)          # build once
        t0 = time.perf_counter()
        cosim.run(sc, spec, cache)
        single = ticks / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        batch.run([sc] * n, spec, cache, library=lib)
        rate = n * ticks / (time.perf_counter() - t0)
        spread = robust.parse_spread(robust.DEFAULT_SPREAD)
        drawn = [robust.draw(spread, spec, sc, 0, i).scenario for i in range(n)]
        t0 = time.perf_counter()
        batch.run(drawn, spec, cache, library=lib)
        drawn_rate = n * ticks / (time.perf_counter() - t0)
    return {"batch_robots": n, "batch_robot_ticks_per_s": rate,
            "batch_single_robot_ticks_per_s": single, "batch_speedup": rate / single,
            "batch_drawn_robot_ticks_per_s": drawn_rate}


def bench_sizes() -> Result:
    """Flash and RAM (bytes) of the whole two-axis firmware image per port (needs toolchains)."""
    from climbgen.codegen import config, output, pipeline, render
    from climbgen.sim import bench_sizes as sizes

    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "fw"
        output.write_tree(tree, render.render(pipeline.build(config.paper_robot())))
        measured = sizes.measure(tree)
    flash: dict[str, int] = {}
    ram: dict[str, int] = {}
    for port, (f, r) in measured["ports"].items():
        # "avr: atmega328p (Arduino Uno)" -> "avr-atmega328p"
        family, _, rest = port.partition(":")
        label = f"{family.strip()}-{rest.split()[0]}" if rest.strip() else family.strip()
        flash[label] = f
        ram[label] = r
    return {"flash_bytes": flash, "ram_bytes": ram}


def bench_arduino() -> Result:
    """Flash and RAM (bytes) of every Arduino example as arduino-builder reports them for
    arduino:avr:uno (the IDE's numbers); empty without arduino-builder / arduino-core-avr."""
    from climbgen.codegen import config, output, pipeline, render
    from climbgen.sim import arduino

    exe = arduino.builder()
    if exe is None:
        return {}
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "fw"
        output.write_tree(tree, render.render(pipeline.build(config.paper_robot())))
        sizes = arduino.build_library(tree, Path(tmp) / "work", exe=exe)
    return {"arduino_flash_bytes": {s.sketch: s.flash for s in sizes},
            "arduino_ram_bytes": {s.sketch: s.ram for s in sizes}}


def bench_pil_cost() -> Result:
    """Cycles (ATmega328P), instructions (Cortex-M3/M0+), flash and RAM of the generated code."""
    from climbgen.sim.pil import cost

    return dict(cost.bench())


def bench_emulate() -> Result:
    """Emulated MHz of the whole AVR image against the plant (case3, sim/emulate; needs
    avr-gcc and libsimavr): emulated cycles per wall second (``emulate_mhz``) and per CPU
    second of the runner (``emulate_mhz_cpu``), and the wall time."""
    from climbgen.codegen import config
    from climbgen.sim import scenarios
    from climbgen.sim.emulate import run

    with tempfile.TemporaryDirectory() as tmp:
        res = run.run(scenarios.BUILTIN["case3"], config.paper_robot(), Path(tmp))
    ev = res.evidence
    return {"emulate_mhz": float(ev["emulate_mhz"]), "emulate_case3_wall_s": float(ev["wall_s"]),
            # the runner's own CPU time: the figure without the other load of the machine
            "emulate_mhz_cpu": round(float(ev["emulated_cycles"]) / float(ev["runner_cpu_s"])
                                     / 1e6, 2),
            "emulate_case3_tick_overruns": float(ev["tick_overruns"])}


BENCHES: list[tuple[str, Bench, str]] = [
    ("generate", bench_generate, "climbgen --pole -50 cold wall time (target <= 1.2 s)"),
    ("sim_case2", bench_sim_case2, "climbgen sim --scenario case2 end to end (targets: cold "
     "<= 3 s, warm <= 1.5 s)"),
    ("margins", bench_margins, "margins + A/B ranges + noise, both axes (target well < 0.2 s)"),
    ("identify", bench_identify, "climbgen identify of the sample ramp and step logs "
     "(codegen/samples), a new process"),
    ("cosim", bench_cosim, "the four built-in scenarios, closed loop (target < 5 s)"),
    ("batch", bench_batch, "case3, 1000 robots per batch vs the single-robot loop (targets "
     ">= 1e6 robot-ticks/s, speedup >= 50); 1000 drawn robots"),
    ("tune", bench_tune, "climbgen tune --scenario case3, paper robot (target <= 60 s)"),
    ("sizes", bench_sizes, "whole two-axis firmware image per port"),
    ("arduino", bench_arduino, "Arduino examples, arduino-builder arduino:avr:uno (IDE sizes)"),
    ("pil_cost", bench_pil_cost, "cost on the target CPUs (sim/pil/cost.py; goals printed, "
     "not asserted)"),
    ("emulate", bench_emulate, "case3 on the emulated ATmega328P (target: <= 60 s wall)"),
]



def run(only: list[str] | None, out: Path, log: Callable[[str], None] = print) -> Result:
    """Run the benchmarks named in ``only`` (None: all) in order, ``log`` their numbers and
    write ``out`` (JSON, sorted keys); a partial run updates its keys in an existing ``out``."""
    results: Result = {}
    for name, fn, what in BENCHES:
        if only is not None and name not in only:
            continue
        got = fn()
        results.update(got)
        log(f"== {name}: {what}")
        for key, value in got.items():
            if isinstance(value, dict):
                for sub, v in value.items():
                    log(f"   {key + '[' + sub + ']':40s} {v:12.4g}")
            else:
                log(f"   {key:40s} {value:12.4g}")
    if only is not None and out.is_file():
        # a partial run updates its keys in the earlier results, the others stay
        results = {**json.loads(out.read_text()), **results}
    write_files({out: json.dumps(results, indent=2, sort_keys=True) + "\n"})
    log(f"wrote {out}")
    return results
