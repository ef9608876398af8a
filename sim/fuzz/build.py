"""Build and run the fuzz and sanitizer drivers of ``sim/fuzz`` (tests and ``make fuzz``).

Three programs, all on the generated core modules and the host port's HAL (``hal_host.c``):

* ``fz_random``: the seeded random driver (:file:`fz_random.c`), gcc (or clang) with
  ``-fsanitize=undefined,address -fno-sanitize-recover=all``; tests/test_fuzz.py runs 10^6 ticks;
* ``fuzz_tick``, ``fuzz_encoder``: libFuzzer targets (clang ``-fsanitize=fuzzer,undefined,address``)
  of the control tick (:file:`fz_tick.c`) and of the encoder module (:file:`fz_encoder.c`).

Every tick is checked by :file:`fz_check.h` against the bounds of ``climbgen_config.h``; the only
design-specific input besides the generated tree is ``fz_axes.h`` (the axis names), written here.

Command line (``make fuzz``)::

    climbgen fuzz --out build/fuzz [--time 60] [--ticks 10000000] [--tree DIR]

generates the paper robot's firmware twice (unless ``--tree`` names one): as ``make golden``
writes it (``<out>/firmware``) and with the power-up wiring check compiled in
(``fault_check = true``, ``<out>/firmware-check``: the check's pushes, verdicts and restarts
through the same checker).  For each tree it builds the three programs, runs ``fz_random``
with three seeds, then each libFuzzer target for ``--time`` seconds (``-max_total_time``) on a
corpus kept in ``<out>/corpus-<target>`` (``corpus-check-<target>`` for the check's tree;
crashes land in ``<out>/``), and prints the throughput.  Exit status 0 only if nothing failed.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any, Callable

from climbgen.codegen import config, output, pipeline, render

FUZZ_DIR = Path(__file__).resolve().parent
WARN = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wshadow", "-Werror"]
SANITIZE = ["-fsanitize=undefined,address", "-fno-sanitize-recover=all",
            "-fno-omit-frame-pointer", "-g", "-O1"]
LIBFUZZER = ["-fsanitize=fuzzer,undefined,address", "-fno-sanitize-recover=all", "-g", "-O1",
             "-DFZ_LIBFUZZER"]
HARNESSES = {"tick": "fz_tick.c", "encoder": "fz_encoder.c"}


def axes_header(data: dict[str, Any]) -> str:
    """``fz_axes.h``: the X-macro list of the design's axes (macro token, C name)."""
    items = " ".join(f"X({name.upper()}, {name})" for name in data["axis_order"])
    return ("/* fz_axes.h: written by sim/fuzz/build.py from design.json. */\n"
            f"#define FZ_AXES(X) {items}\n")


def _design(tree: Path) -> dict[str, Any]:
    return json.loads((tree / "design.json").read_text())


def _sources(tree: Path, data: dict[str, Any]) -> list[str]:
    return [str(tree / s) for s in data["firmware"]["core_sources"]] + [
        str(tree / "ports" / "host" / "hal_host.c")]


def _compile(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")


def _prepare(tree: Path, work: Path) -> tuple[dict[str, Any], list[str]]:
    data = _design(tree)
    work.mkdir(parents=True, exist_ok=True)
    (work / "fz_axes.h").write_text(axes_header(data))
    inc = [f"-I{work}", f"-I{tree}", f"-I{tree / 'ports' / 'host'}", f"-I{FUZZ_DIR}"]
    return data, inc


def _flags(flags: list[str], debug: bool) -> list[str]:
    """``flags`` with ``-g`` only if ``debug``: debug information names the file and line of
    each frame of a sanitizer's report and checks nothing (the code is the same without it);
    it is a third of a build's CPU (tests build without it, ``make fuzz`` with it)."""
    return [f for f in flags if debug or f != "-g"]


def build_random(tree: Path, work: Path, cc: str = "gcc", debug: bool = True) -> Path:
    """The sanitized random driver ``fz_random`` (tick + both byte-program interpreters);
    ``debug``: with ``-g`` (:func:`_flags`)."""
    data, inc = _prepare(tree, work)
    exe = work / f"fz_random-{Path(cc).name}"
    _compile([cc, *WARN, *_flags(SANITIZE, debug), *inc, *_sources(tree, data),
              *(str(FUZZ_DIR / f) for f in ("fz_random.c", "fz_tick.c", "fz_encoder.c")),
              "-o", str(exe)])
    return exe


def build_fuzzer(tree: Path, work: Path, harness: str, cc: str = "clang",
                 debug: bool = True) -> Path:
    """A libFuzzer target: ``harness`` is "tick" (whole tick) or "encoder" (encoder.c only);
    ``debug``: with ``-g`` (:func:`_flags`)."""
    data, inc = _prepare(tree, work)
    srcs = _sources(tree, data) if harness == "tick" else [str(tree / "encoder.c")]
    exe = work / f"fuzz_{harness}"
    _compile([cc, *WARN, *_flags(LIBFUZZER, debug), *inc, *srcs, str(FUZZ_DIR / HARNESSES[harness]),
              "-o", str(exe)])
    return exe


def run_random(exe: Path, seed: int, ticks: int, bytes_runs: int = 300,
               scale: float = 1.0, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run the random driver; the caller checks returncode and parses the output."""
    return subprocess.run([str(exe), "--seed", str(seed), "--ticks", str(ticks),
                           "--bytes", str(bytes_runs), "--scale", repr(scale)],
                          capture_output=True, text=True, timeout=timeout)


def parse_random(stdout: str) -> dict[str, Any]:
    """Peaks {(axis, signal): (peak, bound)}, faults {axis: (latched, ticks in fault, bits)},
    check {axis: (ticks of the power-up check pushing, OR of 1 << each verdict that ended
    one)}, ticks and ticks per second of a driver run."""
    peaks = {}
    for m in re.finditer(r"^peak (\S+) (\S+) (\d+) (\d+)$", stdout, re.M):
        peaks[(m.group(1), m.group(2))] = (int(m.group(3)), int(m.group(4)))
    t = re.search(r"^ticks (\d+) seconds (\S+) ticks_per_s (\S+)$", stdout, re.M)
    e = re.search(r"^traj_err_max (\S+)$", stdout, re.M)
    ev = {m.group(1): (int(m.group(2)), int(m.group(3)))
          for m in re.finditer(r"^evaluated (\S+) (\d+) (\d+)$", stdout, re.M)}
    faults = {m.group(1): (int(m.group(2)), int(m.group(3)), int(m.group(4)))
              for m in re.finditer(r"^faults (\S+) (\d+) (\d+) (\d+)$", stdout, re.M)}
    check = {m.group(1): (int(m.group(2)), int(m.group(3)))
             for m in re.finditer(r"^check (\S+) (\d+) (\d+)$", stdout, re.M)}
    return {"peaks": peaks, "faults": faults, "check": check,
            "ticks": int(t.group(1)) if t else 0,
            "ticks_per_s": float(t.group(3)) if t else 0.0,
            "traj_err_max": float(e.group(1)) if e else None, "evaluated": ev}


def run_fuzzer(exe: Path, corpus: Path, artifacts: Path, seconds: int | None = None,
               runs: int | None = None, timeout: float = 900,
               seed: int | None = None) -> tuple[int, str, dict[str, int]]:
    """Run a libFuzzer target for ``seconds`` s of wall time or ``runs`` inputs (with ``seed``
    the same inputs every time); returns (status, stderr, {"runs", "exec_s", "cov"})."""
    corpus.mkdir(parents=True, exist_ok=True)
    cmd = [str(exe), str(corpus), f"-artifact_prefix={artifacts}/", "-print_final_stats=1"]
    if seconds is not None:
        cmd.append(f"-max_total_time={seconds}")
    if runs is not None:
        cmd.append(f"-runs={runs}")
    if seed is not None:
        cmd.append(f"-seed={seed}")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    stats: dict[str, int] = {}
    for key, pat in (("runs", r"stat::number_of_executed_units:\s+(\d+)"),
                     ("exec_s", r"stat::average_exec_per_sec:\s+(\d+)"),
                     ("cov", r"cov: (\d+)")):
        found = re.findall(pat, proc.stderr)
        if found:
            stats[key] = int(found[-1])
    return proc.returncode, proc.stderr, stats


def generate(out: Path, check: bool = False) -> Path:
    """The paper robot's firmware in ``out/firmware``, or with the power-up check
    (``fault_check = true``) in ``out/firmware-check`` (the trees fuzzed without ``--tree``)."""
    spec = config.paper_robot(fault_check=True) if check else config.paper_robot()
    tree = out / ("firmware-check" if check else "firmware")
    output.write_tree(tree, render.render(pipeline.build(spec)), force=True)
    return tree


def missing_tools() -> list[str]:
    """The compilers ``climbgen fuzz`` needs that are not installed."""
    return [tool for tool in ("gcc", "clang") if shutil.which(tool) is None]


def campaign(tree: Path, out: Path, seconds: int, ticks: int,
             log: Callable[[str], None], err: Callable[[str], None], tag: str = "") -> bool:
    """``make fuzz`` on one tree: ``fz_random`` with three seeds of ``ticks`` ticks, then each
    libFuzzer target for ``seconds`` s on its corpus in ``out`` (``tag``, e.g. "check", keeps
    the tree's programs and corpora apart and starts its lines); ``log`` gets one line per
    run, ``err`` a failed run's sanitizer output.  True if nothing failed."""
    work = out / (f"bin-{tag}" if tag else "bin")
    pre = f"{tag}: " if tag else ""
    ok = True
    exe = build_random(tree, work)
    for seed in (1, 2, 3):
        t0 = time.monotonic()
        proc = run_random(exe, seed, ticks, bytes_runs=1000)
        res = parse_random(proc.stdout)
        checks = "".join(f", {axis} check {n} ticks, verdicts {v:#x}"
                         for axis, (n, v) in res["check"].items() if n)
        log(f"{pre}fz_random seed {seed}: {res['ticks']} ticks, {res['ticks_per_s']:.0f} "
            f"ticks/s (UBSan+ASan), {time.monotonic() - t0:.1f} s{checks}, "
            f"status {proc.returncode}")
        if proc.returncode != 0:
            err(proc.stderr)
            ok = False
    for name in HARNESSES:
        fz = build_fuzzer(tree, work, name)
        corpus = out / (f"corpus-{tag}-{name}" if tag else f"corpus-{name}")
        status, stderr, stats = run_fuzzer(fz, corpus, out, seconds=seconds,
                                           timeout=seconds + 300)
        log(f"{pre}fuzz_{name}: {stats.get('runs', 0)} inputs in {seconds} s, "
            f"{stats.get('exec_s', 0)} exec/s, coverage {stats.get('cov', 0)}, "
            f"status {status}")
        if status != 0:
            err(stderr[-4000:])
            ok = False
    return ok
