"""Build what the emulation runs: the scenario table, the AVR image and the runner.

* :func:`scenario_header`: ``climbgen_scenario.h``, the scenario's moves per axis in counts and
  ticks, rounded exactly as :func:`climbgen.sim.cosim.run` rounds them;
* :func:`build_image`: ``make avr SCENARIO=<dir>`` in the generated tree (the generated Makefile,
  the flags of the image a user flashes);
* :func:`build_runner`: ``emulate_runner.c`` + the shared simavr support, against the tree's
  headers (the layout of ``climbgen_t`` comes from there), built by the harness
  (:func:`climbgen.sim.pil.targets.simavr_tool`).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
from pathlib import Path

from climbgen.codegen import config, output, render
from climbgen.codegen.output import OutputError

from .. import buildcache
from ..pil import targets
from ..scenarios import Scenario

HERE = Path(__file__).resolve().parent
RUNNER_SOURCES = (HERE / "emulate_runner.c", targets.SUPPORT / "simavr_board.c")
#: one byte per axis counts the moves in the table
MAX_MOVES_PER_AXIS = 255


class EmulateError(OutputError):
    """A tool is missing, a build failed or the runner failed; carries the tool's output."""


def missing_tools() -> list[str]:
    """The tools the emulation needs that this machine lacks (empty: all there)."""
    need = [t for t in ("avr-gcc", "avr-objcopy", "gcc", "make") if shutil.which(t) is None]
    if not (targets.SIMAVR_INCLUDE / "sim_avr.h").is_file():
        need.append("libsimavr-dev")
    return need


def moves_table(scenario: Scenario, spec: config.RobotSpec) -> list[list[tuple[int, int, int,
                                                                                 int]]]:
    """Per axis (firmware order): (start tick, target counts from the origin, duration ticks,
    dwell ticks) of each move, as the co-simulation rounds them."""
    ts = spec.ts_s
    out = []
    for ax in spec.axes:
        kc = ax.counts_per_rev / (2 * math.pi)
        rows = []
        for m in scenario.moves_for(ax.name):
            start = 0 if m.start_s is None else int(round(m.start_s / ts))
            rows.append((start, int(round(m.target_rad * kc)),
                         max(1, int(round(m.duration_s / ts))), int(round(m.dwell_s / ts))))
        if len(rows) > MAX_MOVES_PER_AXIS:
            raise config.ConfigError("moves", len(rows), f"at most {MAX_MOVES_PER_AXIS} moves "
                                     f"per axis on the emulated board (axis {ax.name})",
                                     scenario.description)
        out.append(rows)
    return out


def scenario_header(scenario: Scenario, spec: config.RobotSpec, preroll_ticks: int) -> str:
    """The text of ``climbgen_scenario.h`` (main.c built with SCENARIO= includes it)."""
    table = moves_table(scenario, spec)
    first, entries = [], []
    for rows in table:
        first.append(len(entries))
        entries += rows
    lines = [f"/* climbgen_scenario.h: the moves of scenario {scenario.name}, written by",
             " * climbgen emulate (sim/emulate/build.py) for ports/avr/main.c built with",
             " * make avr SCENARIO=<this directory>.  Do not edit. */",
             "#ifndef CLIMBGEN_SCENARIO_H", "#define CLIMBGEN_SCENARIO_H",
             "#include <stdint.h>", "",
             f"#define CLIMBGEN_SCENARIO_PREROLL_TICKS UINT32_C({preroll_ticks})", "",
             "typedef struct {",
             "    uint32_t start_tick;     /* not queued before this tick (after the preroll) */",
             "    int32_t delta_counts;    /* target, counts from the position at the origin */",
             "    uint32_t duration_ticks;",
             "    uint32_t dwell_ticks;",
             "} climbgen_scenario_move_t;", "",
             "/* the moves of every axis in turn: axis i has COUNT[i] from index FIRST[i] */",
             "#define CLIMBGEN_SCENARIO_MOVES { \\"]
    for start, delta, dur, dwell in entries or [(0, 0, 1, 0)]:
        lines.append(f"    {{ {start}UL, {delta}L, {dur}UL, {dwell}UL }}, \\")
    lines += ["}",
              "#define CLIMBGEN_SCENARIO_FIRST { " + ", ".join(f"{f}U" for f in first) + " }",
              "#define CLIMBGEN_SCENARIO_COUNT { "
              + ", ".join(f"{len(r)}U" for r in table) + " }", "",
              "#endif", ""]
    return "\n".join(lines)


def tree_for(data: dict, workdir: Path) -> tuple[Path, str]:
    """The generated tree of the design data in ``workdir`` (written once per generated text:
    named by the build cache's key of the rendered files, sim/buildcache.py).  Returns the
    tree's directory and the key."""
    files = render.render(data)
    key = buildcache.key(files)
    fw = workdir / f"firmware-{key}"
    if not (fw / "Makefile").is_file():
        output.write_tree(fw, files, force=True)
    return fw, key


def make_args(tree: Path, build: Path, scenario_dir: Path | None) -> list[str]:
    """BUILD= and SCENARIO= for ``make -C tree``, relative to the tree: the Makefile never sees
    the (maybe spaced) directory above them."""
    args = [f"BUILD={os.path.relpath(build, tree)}"]
    if scenario_dir is not None:
        args.append(f"SCENARIO={os.path.relpath(scenario_dir, tree)}")
    return args


def _run(cmd: list[str], what: str) -> None:
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise EmulateError(f"{what} failed (exit {r.returncode}):\n"
                           f"{targets.first_errors(r.stdout + r.stderr)}")


def build_image(tree: Path, scenario_dir: Path | None, build: Path) -> Path:
    """``make -C tree avr BUILD=build [SCENARIO=scenario_dir]``; returns the ELF.

    The ELF is rebuilt every time (the Makefile cannot see the scenario header change)."""
    elf = build / "avr" / "climbgen.elf"
    elf.unlink(missing_ok=True)
    _run(["make", "-s", "-C", str(tree), "avr", *make_args(tree, build, scenario_dir)],
         f"make avr in {tree}")
    return elf


def build_runner(tree: Path, exe: Path) -> Path:
    """Compile the runner against the tree's headers (once per tree)."""
    # TRAJ_HORNER64=0: climbgen_t as the ATmega328P has it (48-bit trajectory coefficients;
    # the host would pick int64 ones); the tree's climbgen.h is a dependency like the sources
    try:
        return targets.simavr_tool(exe, RUNNER_SOURCES, include=[tree],
                                   defines=["-DTRAJ_HORNER64=0"],
                                   libs=["-lsimavr", "-lsimavrparts", "-lutil", "-lpthread",
                                         "-lm"], depends=[tree / "climbgen.h"])
    except targets.PilError as exc:
        raise EmulateError(f"building the emulation runner: {exc}") from None
