"""The cross-run harness: how to compile, link and run a C program on each CPU.

Everything in the project that runs C on a target goes through here: PIL
(:mod:`climbgen.sim.pil.run`), the cost measurement (:mod:`climbgen.sim.pil.cost`), the whole-image
emulation's runner (:mod:`climbgen.sim.emulate.build`) and the tests.  :func:`build_elf` +
:func:`run_elf` (or :func:`run_c`, both at once) build and run any sources; :func:`build` is the PIL
program (generated sources + driver + vector + runner) built with them; :func:`simavr_tool` builds
the host-side libsimavr programs (support/simavr_runner.c, sim/emulate/emulate_runner.c).

======== ============================================ =========================================
target   compiler, flags                              runs on
======== ============================================ =========================================
host     gcc -O2                                      the build machine
m3       arm-none-eabi-gcc -mcpu=cortex-m3 -Os        qemu-system-arm -M mps2-an385 -semihosting
m0plus   arm-none-eabi-gcc -mcpu=cortex-m0plus -Os    qemu-system-arm -M microbit -semihosting
avr      avr-gcc -mmcu=atmega328p -Os                 libsimavr (support/simavr_runner.c), 16 MHz
======== ============================================ =========================================

Every source (generated and support) is compiled with the project's strict warning set into its
own object (``-ffunction-sections -fdata-sections -fstack-usage``), so that sizes and stack depth
can be read per module; the link drops what is unused.  The cost runs add ``-g``
(:data:`LINE_TABLES`, ``build(..., line_tables=True)``): their split by source line needs the
line tables, which do not change the code; nothing else reads them, so the other builds, a
fifth cheaper on the host, leave them out.  A PIL program without line tables is built once
per process for the same bytes (target, defines, sources, driver, vector, headers, support:
:func:`build`), e.g. a unit's host reference and its host run.  Emulators always run under
``timeout``.  A plain
program (:func:`build_elf` with ``stdio``) gets the target's C runtime from support/: on
Cortex-M ``arm_startup.c`` (vector table, reset, semihosting stdout, exit status), on the
ATmega328P ``avr_stdio.c`` (stdout on USART0, ``exit()`` stops simavr with its status).  A failed
build raises :class:`BuildError`: one line naming the step, then the compiler's first errors.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

from climbgen.codegen.firmware_data import WARN_FLAGS  # noqa: E402
from climbgen.codegen.jinja_cache import cache_root
from climbgen.codegen.output import write_files

SUPPORT = Path(__file__).resolve().parent / "support"
STRICT = list(WARN_FLAGS)   # the one warning set (codegen/firmware_data.py)
#: Simulated clock of the ATmega328P, Hz.
AVR_HZ = 16_000_000
RUN_TIMEOUT_S = 120
BUILD_TIMEOUT_S = 300
#: Per-object flags of every target build (per-function sections, stack usage).
OBJECT_FLAGS = ("-ffunction-sections", "-fdata-sections", "-fstack-usage")
#: Added to :data:`OBJECT_FLAGS` where a program's cost is split by source line.
LINE_TABLES = ("-g",)
SIMAVR_INCLUDE = Path("/usr/include/simavr")
#: Lines of compiler output a BuildError keeps (from the first error on).
ERROR_LINES = 12


class PilError(RuntimeError):
    """A program could not be built or did not run to completion."""


class BuildError(PilError):
    """A compiler or linker failed; the message is one line plus its first errors."""


class DoesNotFit(PilError):
    """The linked program is larger than the target's flash (a shorter vector may fit)."""


@dataclass(frozen=True)
class Target:
    """One CPU: compiler command, linker flags, size tool, and how programs run."""

    name: str
    title: str
    cc: tuple[str, ...]
    opt: str
    size_tool: str
    runner: str                      # "host" | "qemu" | "simavr"
    machine: str = ""
    link: tuple[str, ...] = ()
    extra_tools: tuple[str, ...] = ()
    #: Flash and static RAM of the part, bytes (0: no limit); RAM keeps ``stack_reserve`` free.
    flash_limit: int = 0
    ram_limit: int = 0
    stack_reserve: int = 0

    @property
    def tools(self) -> tuple[str, ...]:
        """Executables this target needs."""
        need = (self.cc[0], self.size_tool, *self.extra_tools)
        return need + (("qemu-system-arm",) if self.runner == "qemu" else ())

    def missing(self) -> list[str]:
        """The needed tools that are not installed (the simavr headers count as a tool)."""
        out = [t for t in self.tools if shutil.which(t) is None]
        if self.runner == "simavr" and not (SIMAVR_INCLUDE / "sim_avr.h").is_file():
            out.append("libsimavr-dev (/usr/include/simavr/sim_avr.h)")
        return out


def _arm(name: str, cpu: str, title: str, machine: str, ld: str) -> Target:
    # the linker scripts place flash and RAM; ld fails if a program overflows them
    return Target(name=name, title=title,
                  cc=("arm-none-eabi-gcc", f"-mcpu={cpu}", "-mthumb"), opt="-Os",
                  size_tool="arm-none-eabi-size", runner="qemu", machine=machine,
                  link=("--specs=nano.specs", "--specs=rdimon.specs", "-nostartfiles",
                        f"-L{SUPPORT}", f"-T{SUPPORT / ld}"))


TARGETS: dict[str, Target] = {
    "host": Target("host", "host (gcc)", ("gcc",), "-O2", "size", "host"),
    "m3": _arm("m3", "cortex-m3", "Cortex-M3 (QEMU mps2-an385)", "mps2-an385", "arm_mps2.ld"),
    "m0plus": _arm("m0plus", "cortex-m0plus", "Cortex-M0+ (QEMU microbit, Cortex-M0 core)",
                   "microbit", "arm_microbit.ld"),
    "avr": Target("avr", "ATmega328P (simavr, 16 MHz)", ("avr-gcc", "-mmcu=atmega328p"), "-Os",
                  "avr-size", "simavr", extra_tools=("gcc",), flash_limit=32768, ram_limit=2048,
                  # the deepest measured call is climbgen_service, 164 B with its libgcc helpers
                  # (stack_bytes_avr_tick_climbgen_service), plus the runner's frames: 400 B
                  # keeps more than twice that free (the look-ahead ring took 128 B of static RAM)
                  stack_reserve=400),
}


@dataclass
class Program:
    """A linked PIL program and the objects it was made of (module name -> object)."""

    target: Target
    elf: Path
    objects: dict[str, Path]


@dataclass
class RunResult:
    """What one run printed, its exit status, and (AVR) the GPIOR0 marks (id, cycle)."""

    target: str
    status: int
    text: str
    marks: list[tuple[int, int]] = field(default_factory=list)
    seconds: float = 0.0
    stderr: str = ""
    #: (AVR) simulated cycles when the run stopped
    cycles: int = 0


def _run(cmd: list[str], timeout: float = RUN_TIMEOUT_S, **kw: object) -> subprocess.CompletedProcess:
    return subprocess.run(["timeout", "--kill-after=5", str(int(timeout)), *cmd],
                          capture_output=True, **kw)  # type: ignore[call-overload]


def first_errors(output: str, n: int = ERROR_LINES) -> str:
    """The compiler's output from its first error (or its start) on, at most ``n`` lines."""
    lines = [ln for ln in output.splitlines() if ln.strip()]
    first = next((i for i, ln in enumerate(lines)
                  if re.search(r"\berror\b|undefined reference|Error ", ln)), 0)
    # keep the "In function ..." line that names where the first error is
    first = max(0, first - 1) if first and "In function" in lines[first - 1] else first
    shown = lines[first:first + n]
    more = len(lines) - first - len(shown)
    return "\n".join(shown) + (f"\n... ({more} more lines)" if more > 0 else "")


def _tool(cmd: list[str], what: str, timeout: float = BUILD_TIMEOUT_S) -> None:
    r = _run(cmd, timeout, text=True)
    if r.returncode != 0:
        why = "timed out" if r.returncode in (124, 137) else f"failed (exit {r.returncode})"
        raise BuildError(f"{what} {why}:\n{first_errors(r.stdout + r.stderr)}")


def compile_c(t: Target, src: Path, obj: Path, include: Sequence[Path] = (),
              defines: Sequence[str] = (), warn: Sequence[str] = STRICT,
              extra: Sequence[str] = (), opt: str | None = None,
              line_tables: bool = False) -> Path:
    """Compile one source into ``obj`` with the target's compiler, ``warn`` (default: the
    project's strict set), ``opt`` (default: the target's) and :data:`OBJECT_FLAGS` (and
    :data:`LINE_TABLES` with ``line_tables``)."""
    debug = LINE_TABLES if line_tables else ()
    _tool([*t.cc, *warn, opt or t.opt, *debug, *OBJECT_FLAGS, *extra, *(f"-I{i}" for i in include),
           *defines, "-c", str(src), "-o", str(obj)], f"{t.name}: compiling {src.name}")
    return obj


def link(t: Target, objects: Sequence[Path], elf: Path, extra: Sequence[str] = (),
         opt: str | None = None) -> Path:
    """Link ``objects`` into ``elf`` (unused sections dropped; Cortex-M: the target's linker
    script and semihosting C library)."""
    _tool([*t.cc, opt or t.opt, *extra, "-Wl,--gc-sections", *t.link, *map(str, objects),
           "-o", str(elf)], f"{t.name}: linking {elf.name}")
    return elf


def runtime(t: Target) -> dict[str, Path]:
    """The support sources a plain C program needs on ``t`` around ``main()`` (see the module
    docstring): module name -> source."""
    return {"host": {}, "qemu": {"arm_startup": SUPPORT / "arm_startup.c"},
            "simavr": {"avr_stdio": SUPPORT / "avr_stdio.c"}}[t.runner]


def _modules(sources: Mapping[str, Path] | Sequence[Path]) -> dict[str, Path]:
    if isinstance(sources, Mapping):
        return dict(sources)
    out: dict[str, Path] = {}
    for src in sources:
        name = Path(src).stem
        while name in out:
            name += "_"
        out[name] = Path(src)
    return out


def build_elf(t: Target, sources: Mapping[str, Path] | Sequence[Path], work: Path,
              include: Sequence[Path] = (), defines: Sequence[str] = (),
              warn: Sequence[str] = STRICT, extra: Sequence[str] = (), opt: str | None = None,
              stdio: bool = True, name: str = "program.elf",
              line_tables: bool = False) -> Program:
    """Compile every source into its own object under ``work`` and link ``work/name``.

    sources: paths, or module name -> path (the object's name, e.g. for the cost split).
    stdio: add the target's :func:`runtime` (a plain program; PIL programs bring their port).
    extra: flags for the compiler and the linker (e.g. sanitizers).
    line_tables: compile with :data:`LINE_TABLES` (a program whose cost is split by line).
    """
    missing = t.missing()
    if missing:
        raise PilError(f"{t.name}: missing {', '.join(missing)}")
    work.mkdir(parents=True, exist_ok=True)
    mods = _modules(sources)
    if stdio:
        mods.update(runtime(t))
    include = [*include, *([] if SUPPORT in include else [SUPPORT])]
    objects = {mod: compile_c(t, src, work / f"{mod}.o", include, defines, warn, extra, opt,
                              line_tables) for mod, src in mods.items()}
    elf = link(t, list(objects.values()), work / name, extra, opt)
    return Program(t, elf, objects)


def _check_fits(t: Target, elf: Path) -> None:
    out = _run([t.size_tool, str(elf)], text=True).stdout.splitlines()
    text, data, bss = (int(x) for x in out[1].split()[:3])
    if data + bss > t.ram_limit - t.stack_reserve:
        raise PilError(f"{t.name}: program needs {data + bss} B of static RAM (of "
                       f"{t.ram_limit}, {t.stack_reserve} kept for the stack)")
    if text + data > t.flash_limit:
        raise DoesNotFit(f"{t.name}: program needs {text + data} B flash (of "
                         f"{t.flash_limit})")


def build(t: Target, generated: list[Path], tree: Path, driver: dict[str, str],
          vector_c: str, work: Path, quiet: bool = False,
          line_tables: bool = False) -> Program:
    """The PIL program: the generated sources, the driver, the vector and the support code.

    quiet: build the runner with PIL_QUIET (cost runs: no per-step text, only the hash).
    line_tables: with :data:`LINE_TABLES` (cost runs: the split by source line).
    """
    missing = t.missing()
    if missing:
        raise PilError(f"{t.name}: missing {', '.join(missing)}")
    write_files({**{work / name: text for name, text in driver.items()},
                 work / "pil_vector.c": vector_c}, option="PIL work directory")
    defines = ["-DPIL_QUIET"] if quiet else []
    if t.runner == "simavr":
        defines.append("-DPIL_IN_FLASH=__attribute__((__progmem__))")
        defines.append("-DPIL_UNBUFFERED")   # 2 KiB of RAM: no line buffer
    port = {"host": "pil_port_host.c", "qemu": "pil_port_arm.c", "simavr": "pil_port_avr.c"}
    sources: dict[str, Path] = {src.stem: src for src in generated}
    sources.update({"pil_uut": work / "pil_uut.c", "pil_vector": work / "pil_vector.c",
                    "pil_runner": SUPPORT / "pil_runner.c",
                    "pil_port": SUPPORT / port[t.runner]})
    if t.runner == "qemu":
        sources.update(runtime(t))
    # a cost run's line tables name its paths: built every time; any other program once
    key = None if line_tables else _program_key(t, sources, [work / n for n in driver], tree,
                                                defines)
    prog = None if key is None else _built_before(key)
    if prog is None:
        prog = build_elf(t, sources, work, [work, SUPPORT, tree], defines, stdio=False,
                         name="pil.elf", line_tables=line_tables)
        if t.flash_limit:
            _check_fits(t, prog.elf)
        if key is not None:
            _PROGRAMS[key] = (prog, _digest(prog.elf))
    return prog


#: The PIL programs this process built: key (:func:`_program_key`) -> (program, its ELF's hash).
_PROGRAMS: dict[str, tuple[Program, str]] = {}


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _program_key(t: Target, sources: Mapping[str, Path], driver: Sequence[Path], tree: Path,
                 defines: Sequence[str]) -> str:
    """What a PIL program without line tables is made of, wherever its files are: the target
    and its compiler, the defines, every source (module name and bytes), the driver's files,
    the tree's headers and the support files."""
    h = hashlib.sha256(repr((t, shutil.which(t.cc[0]), list(defines))).encode())
    files = [*sorted(sources.items()), *((f"driver {p.name}", p) for p in driver),
             *((f"include {p.name}", p) for p in sorted(tree.glob("*.h"))),
             *((f"support {p.name}", p) for p in sorted(SUPPORT.iterdir()) if p.is_file())]
    for name, path in files:
        h.update(f"\0{name}\0".encode() + path.read_bytes())
    return h.hexdigest()


def _built_before(key: str) -> Program | None:
    """The program of ``key`` if this process built it and its files are still in place: the
    same bytes make the same program, so the same vector on the same sources is built once
    (a unit's host reference and its host run, the tests' shared trees)."""
    if key not in _PROGRAMS:
        return None
    prog, digest = _PROGRAMS[key]
    if (all(o.is_file() for o in prog.objects.values()) and prog.elf.is_file()
            and _digest(prog.elf) == digest):
        return prog
    del _PROGRAMS[key]
    return None


def _one_insn_per_block() -> list[str]:
    """QEMU's flag for one instruction per translation block (renamed in QEMU 8.1)."""
    r = subprocess.run(["qemu-system-arm", "--version"], capture_output=True, text=True)
    m = re.search(r"version (\d+)\.(\d+)", r.stdout)
    if m and (int(m.group(1)), int(m.group(2))) >= (8, 1):
        return ["-accel", "tcg,one-insn-per-tb=on"]
    return ["-singlestep"]


def simavr_tool(exe: Path, sources: Sequence[Path], include: Sequence[Path] = (),
                defines: Sequence[str] = (), libs: Sequence[str] = ("-lsimavr",),
                depends: Sequence[Path] = ()) -> Path:
    """Build a host program on libsimavr (gcc -O2, warnings as errors) unless ``exe`` is newer
    than every source, every file of ``depends`` and support/simavr_board.h."""
    deps = [*sources, *depends, SUPPORT / "simavr_board.h"]
    if exe.is_file() and all(exe.stat().st_mtime >= s.stat().st_mtime for s in deps):
        return exe
    exe.parent.mkdir(parents=True, exist_ok=True)
    _tool(["gcc", "-O2", "-Wall", "-Wextra", "-Werror", *defines, f"-I{SIMAVR_INCLUDE}",
           *(f"-I{i}" for i in (*include, SUPPORT)), *map(str, sources), *libs, "-o", str(exe)],
          f"building {exe.name} (libsimavr)")
    return exe


def cached_simavr_tool(name: str, sources: Sequence[Path], work: Path) -> Path:
    """A libsimavr program of support sources only (:func:`simavr_tool`), built once per
    distinct text of its sources, support/simavr_board.h, this module, libsimavr's sim_avr.h
    and the host compiler's version into the climbgen cache (``<cache>/simavr/<name>-<hash>``,
    see climbgen.sim.buildcache), then shared by every run and process.  Built in a private
    directory and renamed into place (no process sees half a program); built in ``work``
    instead if the cache cannot be written."""
    h = hashlib.sha256(subprocess.run(["gcc", "--version"], capture_output=True,
                                      text=True).stdout.encode())
    # the flags (this file) and libsimavr's header (the layout of avr_t) count too
    for src in (*sources, SUPPORT / "simavr_board.h", Path(__file__),
                SIMAVR_INCLUDE / "sim_avr.h"):
        h.update(b"\0" + src.name.encode() + b"\0" + src.read_bytes())
    exe = cache_root() / "simavr" / f"{name}-{h.hexdigest()[:16]}"
    if exe.is_file():
        return exe
    try:
        exe.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=exe.parent))
    except OSError:
        return simavr_tool(work / name, sources)
    try:
        os.replace(simavr_tool(tmp / name, sources), exe)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return exe


def simavr_runner(work: Path) -> Path:
    """The libsimavr runner of every AVR program (support/simavr_runner.c), built once
    (:func:`cached_simavr_tool`)."""
    return cached_simavr_tool("pil_simavr", [SUPPORT / "simavr_runner.c",
                                             SUPPORT / "simavr_board.c"], work)


def run(prog: Program, work: Path, marks: bool = False, trace: Path | None = None,
        profile: Path | None = None) -> RunResult:
    """Run a program to completion and collect its output (see :func:`run_elf`)."""
    return run_elf(prog.target, prog.elf, work, marks=marks, trace=trace, profile=profile)


def run_elf(t: Target, elf: Path, work: Path, marks: bool = False, trace: Path | None = None,
            profile: Path | None = None, max_cycles: int | None = None,
            until_blank_line: bool = False, timeout: float = RUN_TIMEOUT_S) -> RunResult:
    """Run ``elf`` on ``t`` (host, QEMU or libsimavr) and collect what it printed.

    marks: (AVR) record the GPIOR0 writes with their cycle numbers.
    profile: (AVR) write the per-address cycle profile of the open probes to this file.
    trace: (QEMU) write the one-instruction-per-line execution trace to this file.
    max_cycles: (AVR) stop after this many cycles (then status 124, not an exception).
    until_blank_line: (AVR) stop, status 0, after the first empty line on USART0.
    Raises :class:`PilError` on a timeout, else returns whatever status the program had.
    """
    t0 = time.perf_counter()
    cycles = 0
    got: list[tuple[int, int]] = []
    if t.runner == "host":
        r = _run([str(elf)], timeout)
        text, err = r.stdout.decode("ascii", "replace"), r.stderr.decode(errors="replace")
    elif t.runner == "qemu":
        cmd = ["qemu-system-arm", "-M", t.machine, "-nographic", "-monitor", "none",
               "-serial", "none", "-semihosting", "-kernel", str(elf)]
        if trace is not None:
            cmd[1:1] = [*_one_insn_per_block(), "-d", "exec,nochain", "-D", str(trace)]
        r = _run(cmd, timeout)
        text, err = r.stdout.decode("ascii", "replace"), r.stderr.decode(errors="replace")
    else:
        exe = simavr_runner(work)
        out, mk = work / "uart.txt", work / "marks.txt"
        cmd = [str(exe), "-u", str(out), "-f", str(AVR_HZ)]
        if marks:
            cmd += ["-m", str(mk)]
        if profile is not None:
            cmd += ["-p", str(profile)]
        if max_cycles is not None:
            cmd += ["-c", str(max_cycles)]
        if until_blank_line:
            cmd.append("-e")
        r = _run([*cmd, str(elf)], timeout)
        text = out.read_bytes().decode("ascii", "replace") if out.is_file() else ""
        err = r.stderr.decode(errors="replace")
        m = re.search(r"pil_simavr: (\d+) cycles", err)
        cycles = int(m.group(1)) if m else 0
        if marks and mk.is_file():
            for line in mk.read_text().splitlines():
                a, b = line.split()
                got.append((int(a), int(b)))
    res = RunResult(t.name, r.returncode, text, got, time.perf_counter() - t0, err, cycles)
    # 124: out of time (or, on AVR, of cycles: returned as the status when max_cycles is set)
    if r.returncode in (124, 137) and not (t.runner == "simavr" and max_cycles is not None):
        raise PilError(f"{t.name}: timed out ({err.strip()[-300:]})")
    return res


def run_c(t: Target, sources: Sequence[Path], work: Path, include: Sequence[Path] = (),
          defines: Sequence[str] = (), warn: Sequence[str] = STRICT, extra: Sequence[str] = (),
          opt: str | None = None, timeout: float = RUN_TIMEOUT_S) -> str:
    """Build ``sources`` as a plain program (:func:`build_elf`), run it, return what it printed
    (stdout; QEMU: semihosting stdout; AVR: USART0).  Raises :class:`PilError` unless it exits
    with status 0."""
    prog = build_elf(t, sources, work, include, defines, warn, extra, opt)
    res = run_elf(t, prog.elf, work, timeout=timeout)
    if res.status != 0:
        raise PilError(f"{t.name}: {prog.elf.name} exited with status {res.status}"
                       f"{': ' + res.stderr.strip()[-300:] if res.stderr.strip() else ''}")
    return res.text


def which_targets(names: list[str] | None = None) -> list[Target]:
    """The named targets (all by default), in table order."""
    if not names:
        return list(TARGETS.values())
    unknown = [n for n in names if n not in TARGETS]
    if unknown:
        raise KeyError(f"unknown PIL targets {unknown}; known: {list(TARGETS)}")
    return [TARGETS[n] for n in names]
