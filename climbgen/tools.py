"""The measuring and checking commands: ``climbgen pil``, ``cost``, ``sizes``, ``table-variant``,
``bench``, ``longrun``, ``arduino-build``, ``build-check``, ``fuzz``, ``faultsweep``,
``docs-keys`` (the Makefile's targets).

Each parses its options, calls one function of the simulator or the targets (sim/) and prints
what it returns; a build or run that fails is :class:`climbgen.common.ToolError` (exit 1), a bad
option a ConfigError (exit 2).  The simulator's modules are imported inside each command, for
start-up speed only (generation imports none of them).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import click

from climbgen.codegen.config import ConfigError

from .common import ToolError

#: a directory option (a generated tree, a build or output directory)
_DIR = click.Path(path_type=Path, file_okay=False)


def _names(value: str, option: str, allowed: tuple[str, ...] | list[str]) -> list[str]:
    """A comma-separated list of names, each one of ``allowed`` (ConfigError naming the first
    that is not)."""
    names = [n for n in value.split(",") if n]
    for n in names:
        if n not in allowed:
            raise ConfigError(option, n, f"one of {', '.join(allowed)}", "command line")
    return names


def _echo_err(text: str) -> None:
    click.echo(text, err=True)


@click.command("pil")
@click.option("--tree", type=_DIR, required=True, help="Generated firmware directory.")
@click.option("--work", type=_DIR, default=None,
              help="Build directory (default: a temporary one).")
@click.option("--targets", "target_names", default="",
              help="Comma-separated subset of host,m3,m0plus,avr (default: all).")
@click.option("--units", "unit_names", default="",
              help="Comma-separated subset of the units under test (default: all).")
@click.option("--seed", type=int, default=None,
              help="Seed of the random input sequences (default: the PIL's fixed seed).")
@click.option("--allow-missing", is_flag=True,
              help="A missing toolchain skips that target instead of failing.")
def pil_cmd(tree: Path, work: Path | None, target_names: str, unit_names: str,
            seed: int | None, allow_missing: bool) -> None:
    """Processor-in-the-loop: the generated C of TREE on its CPUs, back to back with the model.

    Runs every unit under test of the tree on the host, Cortex-M3/M0+ (QEMU) and the
    ATmega328P (simavr) and prints one line per (unit, target).  Exit status 0 only if every
    output of every target matched (docs/pil.md; `make pil`).
    """
    from climbgen.sim.pil import targets
    from climbgen.sim.pil.run import DEFAULT_SEED, back_to_back, table

    names = _names(target_names, "--targets", list(targets.TARGETS))
    with tempfile.TemporaryDirectory(prefix="pil-") as tmp:
        results = back_to_back(tree, work or Path(tmp), names or None,
                               DEFAULT_SEED if seed is None else seed,
                               [n for n in unit_names.split(",") if n] or None)
    click.echo(table(results))
    bad = [r for r in results if not r.ok and not (r.skipped and allow_missing)]
    if bad:
        raise ToolError(f"pil: {len(bad)} of {len(results)} runs FAILED")
    click.echo(f"PIL: all {len(results)} runs bit-identical with their reference (the model; "
               "for the tick the host build, checked against the encoder, controller and L298N "
               "models)")


@click.command("cost")
@click.option("--report", type=_DIR, default=None, metavar="DIR",
              help="Measure the generated tree DIR and write DIR/COST.md.")
@click.option("--tree", type=_DIR, default=None, metavar="DIR",
              help="Measure DIR and print the table.")
@click.option("--work", type=_DIR, default=None, help="Build directory (default: temporary).")
def cost_cmd(report: Path | None, tree: Path | None, work: Path | None) -> None:
    """Cycles, instructions, flash and RAM of the generated C on its CPUs (`make cost`).

    Exact counts on simavr (ATmega328P) and QEMU (Cortex-M3/M0+), with the CPU load at the
    design's Ts (docs/pil.md).  Give exactly one of --report and --tree.
    """
    from climbgen.sim.pil.cost import collect, write_report
    from climbgen.sim.pil.targets import PilError

    if (report is None) == (tree is None):
        raise ConfigError("--report/--tree", None, "give exactly one of them", "command line")
    with tempfile.TemporaryDirectory(prefix="pil-cost-") as tmp:
        try:
            if report is not None:
                click.echo(f"wrote {write_report(report, work or Path(tmp))}")
            else:
                assert tree is not None
                click.echo(collect(tree, work or Path(tmp)).table())
        except PilError as exc:
            raise ToolError(f"cost: {exc}") from None


@click.command("sizes")
@click.option("--tree", type=_DIR, default=None,
              help="Generated firmware directory (default: the paper robot, generated into a "
                   "temporary directory).")
@click.option("--write", is_flag=True, help="Also write TREE/SIZES.md (a generated file).")
def sizes_cmd(tree: Path | None, write: bool) -> None:
    """Flash and RAM per module and per port, built with the cross compilers (markdown)."""
    from climbgen.codegen import config, output, pipeline, render
    from climbgen.sim import bench_sizes

    if write and tree is None:
        raise ConfigError("--write", True, "needs --tree (the tree SIZES.md belongs to)",
                          "command line")
    try:
        if tree is None:
            with tempfile.TemporaryDirectory(prefix="climbgen-tree-") as tmp:
                tree_dir = Path(tmp) / "firmware"
                output.write_tree(tree_dir, render.render(pipeline.build(config.paper_robot())))
                sizes = bench_sizes.measure(tree_dir)
        else:
            sizes = bench_sizes.measure(tree)
            if write:
                _echo_err(f"wrote {bench_sizes.write(tree, sizes)}")
    except (RuntimeError, OSError) as exc:
        raise ToolError(f"sizes: {exc}") from None
    click.echo(bench_sizes.markdown(sizes), nl=False)


@click.command("table-variant")
@click.option("--tree", type=_DIR, required=True, help="A generated tree.")
def table_variant_cmd(tree: Path) -> None:
    """The trajectory's table variant against the generated one: same outputs, their cost."""
    from climbgen.sim.pil.table_variant import compare
    from climbgen.sim.pil.targets import PilError

    with tempfile.TemporaryDirectory(prefix="pil-table-") as tmp:
        try:
            click.echo(compare(tree, Path(tmp)))
        except PilError as exc:
            raise ToolError(f"table-variant: {exc}") from None


@click.command("bench")
@click.option("--out", type=click.Path(path_type=Path, dir_okay=False),
              default=Path("build/bench.json"), show_default=True,
              help="The JSON file of every measured number.")
@click.option("--only", default=None, metavar="NAME[,NAME]",
              help="Run only these benchmarks (generate, sim_case2, margins, identify, cosim, "
                   "batch, tune, sizes, arduino, pil_cost, emulate); their keys are updated "
                   "in an existing --out.")
def bench_cmd(out: Path, only: str | None) -> None:
    """Measured numbers (timings, sizes, cycles): printed and written to --out (`make bench`).

    Nothing is asserted: each benchmark measures and prints.
    """
    from climbgen.sim import bench

    names = [name for name, _, _ in bench.BENCHES]
    chosen = None if only is None else _names(only, "--only", names)
    bench.run(chosen, out, log=click.echo)


@click.command("longrun")
@click.option("--hours", type=click.FloatRange(min=0.0, min_open=True), default=1.0,
              show_default=True, help="Simulated climb against the nonlinear plant, h.")
@click.option("--goal-log2", type=click.FloatRange(1.0, 40.0), default=28.0, show_default=True,
              help="Carry the position past 2^N counts (28: 4096 counter wraps, theta* in Q4 "
                   "wraps int32).")
@click.option("--out", type=_DIR, default=Path("build/longrun"), show_default=True,
              help="Directory for longrun.json and the build.")
def longrun_cmd(hours: float, goal_log2: float, out: Path) -> None:
    """The long run: hours of climbing, then a transit past 2^N counts (docs/faults.md).

    Exit status 0 only if the error trace far away matches the one near zero within one count
    and no fault latched (`make longrun`).
    """
    from climbgen.sim import longrun

    if not longrun.campaign(out, hours, goal_log2, log=click.echo):
        raise ToolError("longrun: the error trace differs far away or a fault latched")


@click.command("arduino-build")
@click.argument("library", type=_DIR)
@click.option("--work", type=_DIR, default=None,
              help="Scratch directory (default: LIBRARY/../arduino-build).")
@click.option("--fqbn", default=None, help="Board (default arduino:avr:uno).")
def arduino_build_cmd(library: Path, work: Path | None, fqbn: str | None) -> None:
    """Build every example sketch of an Arduino library with arduino-builder (`make arduino`).

    LIBRARY is what climbgen --arduino DIR wrote, or a generated tree; prints the IDE's flash
    and RAM lines per sketch, and its RAM budget (static RAM, deepest stack measured on simavr,
    free) where libsimavr is installed.
    """
    from climbgen.sim import arduino, avr_stack

    board = fqbn or arduino.DEFAULT_FQBN
    exe = arduino.builder()
    if exe is None:
        raise ToolError("arduino-build: arduino-builder / arduino-core-avr not installed "
                        "(make toolchains)")
    scratch = work if work is not None else library.resolve().parent / "arduino-build"
    try:
        sizes = arduino.build_library(library, scratch, board, exe)
    except arduino.ArduinoBuildError as err:
        raise ToolError(f"arduino-build: {err}") from None
    budgets: dict[str, avr_stack.RamBudget] = {}
    if avr_stack.available():
        try:
            budgets = arduino.ram_budgets(sizes, scratch.resolve() / "libraries" /
                                          arduino.LIBRARY_NAME, scratch)
        except (avr_stack.StackMeasureError, arduino.ArduinoBuildError) as err:
            raise ToolError(f"arduino-build: {err}") from None
    for s in sizes:
        click.echo(f"{s.sketch} ({board}):")
        for line in s.lines:
            click.echo(f"  {line}")
        if s.sketch in budgets:
            click.echo(f"  {budgets[s.sketch].line()}")
    if not budgets:
        click.echo("libsimavr not installed: no stack measurement (make toolchains)", err=True)


@click.command("build-check")
@click.argument("firmware", type=_DIR)
@click.argument("objects", type=_DIR)
def build_check_cmd(firmware: Path, objects: Path) -> None:
    """Compile FIRMWARE's sources for every installed target into OBJECTS (`make run`).

    Prints one line per target; exit status 1 if one failed.
    """
    from climbgen.sim import build_check

    if build_check.build(firmware, objects):
        raise ToolError("build-check: a target failed to build (above)")


@click.command("fuzz")
@click.option("--out", type=_DIR, default=Path("build/fuzz"), show_default=True,
              help="Directory for the build, the corpora (kept between runs) and crashes.")
@click.option("--time", "seconds", type=click.IntRange(1, 86400), default=60,
              show_default=True, help="Seconds per libFuzzer target (-max_total_time).")
@click.option("--ticks", type=click.IntRange(1, 10**10), default=10_000_000, show_default=True,
              help="Ticks per random seed of fz_random.")
@click.option("--tree", type=_DIR, default=None,
              help="Generated tree to fuzz (default: the paper robot's, without and with the "
                   "power-up check, generated into --out).")
def fuzz_cmd(out: Path, seconds: int, ticks: int, tree: Path | None) -> None:
    """Sanitized random ticks and libFuzzer on the control tick and the encoder (`make fuzz`).

    Builds with clang (UBSan + ASan), runs fz_random with three seeds, then each libFuzzer
    target for --time seconds, on each tree: without --tree the paper robot's as generated and
    with the power-up check (fault_check = true) (docs/verification.md).  Exit status 0 only if
    nothing failed.
    """
    from climbgen.sim.fuzz import build

    missing = build.missing_tools()
    if missing:
        raise ToolError(f"fuzz: {', '.join(missing)} not found")
    out = out.resolve()
    trees = ([(tree.resolve(), "")] if tree is not None
             else [(build.generate(out), ""), (build.generate(out, check=True), "check")])
    failed = [tag or "firmware" for fuzz_tree, tag in trees
              if not build.campaign(fuzz_tree, out, seconds, ticks, log=click.echo,
                                    err=_echo_err, tag=tag)]
    if failed:
        raise ToolError(f"fuzz: a run failed on {', '.join(failed)} (its sanitizer report is "
                        "above)")


@click.command("faultsweep")
@click.option("--runs", type=click.IntRange(1, 100000), default=200, show_default=True,
              help="Runs of case3 with a random plant (half of them with an encoder fault).")
@click.option("--seed", type=int, default=12, show_default=True, help="Random seed.")
@click.option("--out", type=_DIR, default=Path("build/faultsweep"), show_default=True,
              help="Directory for faultsweep.json and work/ (the builds).")
def faultsweep_cmd(runs: int, seed: int, out: Path) -> None:
    """The plausibility check's Monte-Carlo sweep (`make faultsweep`, docs/faults.md).

    Random A, B (+-30 %), friction and payload; with and without a frozen or reversed encoder.
    Exit status 1 if any run trips falsely or misses its fault.
    """
    import json

    from climbgen.codegen.output import write_files
    from climbgen.sim import faultsweep

    out.mkdir(parents=True, exist_ok=True)
    result = faultsweep.sweep(runs, seed, out / "work", progress=True)
    write_files({out / "faultsweep.json": json.dumps(result, indent=2, sort_keys=True) + "\n"})
    s = result["summary"]
    click.echo(f"faultsweep: {s['runs']} runs of case3 (seed {seed}), {s['runs_with_fault']} "
               f"with a fault: false trips {s['false_trips']}, detected {s['detected']}, missed "
               f"{s['missed']}, within 50 ms {s['detected_within_50ms']}, travel <= 0.1 rad "
               f"{s['travel_within_0.1rad']}")
    click.echo(f"  latency (s) {s['latency_s']}")
    click.echo(f"  travel (rad) {s['travel_rad']}")
    click.echo(f"  by mode {s['by_mode']}")
    click.echo(f"  histogram {s['latency_histogram']}")
    click.echo(f"  -> {out / 'faultsweep.json'}")
    if s["false_trips"] != 0 or s["missed"] != 0:
        raise ToolError("faultsweep: a false trip or a missed fault (see above)")


@click.command("docs-keys")
@click.argument("files", nargs=-1, required=True,
                type=click.Path(path_type=Path, dir_okay=False, exists=True))
def docs_keys_cmd(files: tuple[Path, ...]) -> None:
    """Rewrite the configuration tables of FILES (Markdown) from the key table (`make docs-keys`).

    Only the text between the table markers changes; files already up to date are not written.
    """
    from climbgen.codegen import config_keys
    from climbgen.codegen.output import write_files

    changed = {}
    for path in files:
        text = path.read_text(encoding="utf-8")
        new = config_keys.refresh(text)
        if new != text:
            changed[path] = new
    write_files(changed, option="docs-keys")
    for path in changed:
        click.echo(f"docs-keys: {path} updated")


#: Added to the ``climbgen`` group by climbgen.cli, in this order.
COMMANDS = (pil_cmd, cost_cmd, sizes_cmd, table_variant_cmd, bench_cmd, longrun_cmd,
            arduino_build_cmd, build_check_cmd, fuzz_cmd, faultsweep_cmd, docs_keys_cmd)
