"""The PIL targets: how to compile, link and run one program per CPU.

======== ============================================ =========================================
target   compiler, flags                              runs on
======== ============================================ =========================================
host     gcc -O2                                      the build machine
m3       arm-none-eabi-gcc -mcpu=cortex-m3 -Os        qemu-system-arm -M mps2-an385 -semihosting
m0plus   arm-none-eabi-gcc -mcpu=cortex-m0plus -Os    qemu-system-arm -M microbit -semihosting
avr      avr-gcc -mmcu=atmega328p -Os                 libsimavr (support/simavr_runner.c), 16 MHz
======== ============================================ =========================================

Every source (generated and support) is compiled with the project's strict warning set into its
own object (``-g -ffunction-sections -fdata-sections -fstack-usage``; ``-g`` adds line tables for
the cost split and does not change the code), so that sizes and stack depth can be read per
module; the link drops what is unused.  Emulators always run under ``timeout``.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from codegen.firmware_data import WARN_FLAGS  # noqa: E402

SUPPORT = Path(__file__).resolve().parent / "support"
STRICT = list(WARN_FLAGS)   # the one warning set (codegen/firmware_data.py)
#: Simulated clock of the ATmega328P, Hz.
AVR_HZ = 16_000_000
RUN_TIMEOUT_S = 120


class PilError(RuntimeError):
    """A PIL program could not be built or did not run to completion."""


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
        if self.runner == "simavr" and not Path("/usr/include/simavr/sim_avr.h").is_file():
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


def _run(cmd: list[str], timeout: float = RUN_TIMEOUT_S, **kw: object) -> subprocess.CompletedProcess:
    return subprocess.run(["timeout", "--kill-after=5", str(int(timeout)), *cmd],
                          capture_output=True, **kw)  # type: ignore[call-overload]


def _compile(t: Target, src: Path, obj: Path, include: list[Path], defines: list[str]) -> None:
    flags = [*t.cc, *STRICT, t.opt, "-g", "-ffunction-sections", "-fdata-sections", "-fstack-usage",
             *(f"-I{i}" for i in include), *defines]
    if t.runner == "simavr":
        flags.append("-DPIL_IN_FLASH=__attribute__((__progmem__))")
        flags.append("-DPIL_UNBUFFERED")   # 2 KiB of RAM: no line buffer
    r = _run([*flags, "-c", str(src), "-o", str(obj)], text=True)
    if r.returncode != 0:
        raise PilError(f"{t.name}: compiling {src.name} failed:\n{r.stderr}")


def build(t: Target, generated: list[Path], tree: Path, driver: dict[str, str],
          vector_c: str, work: Path, quiet: bool = False) -> Program:
    """Compile the generated sources, the driver, the vector and the support code; link.

    quiet: build the runner with PIL_QUIET (cost runs: no per-step text, only the hash).
    """
    missing = t.missing()
    if missing:
        raise PilError(f"{t.name}: missing {', '.join(missing)}")
    work.mkdir(parents=True, exist_ok=True)
    for name, text in driver.items():
        (work / name).write_text(text)
    (work / "pil_vector.c").write_text(vector_c)
    include = [work, SUPPORT, tree]
    defines = ["-DPIL_QUIET"] if quiet else []
    port = {"host": "pil_port_host.c", "qemu": "pil_port_arm.c", "simavr": "pil_port_avr.c"}
    sources: dict[str, Path] = {src.stem: src for src in generated}
    sources.update({"pil_uut": work / "pil_uut.c", "pil_vector": work / "pil_vector.c",
                    "pil_runner": SUPPORT / "pil_runner.c",
                    "pil_port": SUPPORT / port[t.runner]})
    if t.runner == "qemu":
        sources["arm_startup"] = SUPPORT / "arm_startup.c"
    objects: dict[str, Path] = {}
    for mod, src in sources.items():
        obj = work / f"{mod}.o"
        _compile(t, src, obj, include, defines)
        objects[mod] = obj
    elf = work / "pil.elf"
    r = _run([*t.cc, t.opt, "-Wl,--gc-sections", *t.link, *map(str, objects.values()),
              "-o", str(elf)], text=True)
    if r.returncode != 0:
        raise PilError(f"{t.name}: link failed:\n{r.stderr}")
    if t.flash_limit:
        out = _run([t.size_tool, str(elf)], text=True).stdout.splitlines()
        text, data, bss = (int(x) for x in out[1].split()[:3])
        if data + bss > t.ram_limit - t.stack_reserve:
            raise PilError(f"{t.name}: program needs {data + bss} B of static RAM (of "
                           f"{t.ram_limit}, {t.stack_reserve} kept for the stack)")
        if text + data > t.flash_limit:
            raise DoesNotFit(f"{t.name}: program needs {text + data} B flash (of "
                             f"{t.flash_limit})")
    return Program(t, elf, objects)


def _one_insn_per_block() -> list[str]:
    """QEMU's flag for one instruction per translation block (renamed in QEMU 8.1)."""
    r = subprocess.run(["qemu-system-arm", "--version"], capture_output=True, text=True)
    m = re.search(r"version (\d+)\.(\d+)", r.stdout)
    if m and (int(m.group(1)), int(m.group(2))) >= (8, 1):
        return ["-accel", "tcg,one-insn-per-tb=on"]
    return ["-singlestep"]


def simavr_runner(work: Path) -> Path:
    """Build (once per work dir) the libsimavr runner."""
    exe = work / "pil_simavr"
    srcs = [SUPPORT / "simavr_runner.c", SUPPORT / "simavr_board.c", SUPPORT / "simavr_board.h"]
    if exe.is_file() and all(exe.stat().st_mtime >= s.stat().st_mtime for s in srcs):
        return exe
    work.mkdir(parents=True, exist_ok=True)
    r = _run(["gcc", "-O2", "-Wall", "-Wextra", "-Werror", "-I/usr/include/simavr",
              *(str(s) for s in srcs[:2]), "-lsimavr", "-o", str(exe)], text=True)
    if r.returncode != 0:
        raise PilError(f"building the simavr runner failed:\n{r.stderr}")
    return exe


def run(prog: Program, work: Path, marks: bool = False, trace: Path | None = None,
        profile: Path | None = None) -> RunResult:
    """Run a program to completion and collect its output.

    marks: (AVR) record the GPIOR0 writes with their cycle numbers.
    profile: (AVR) write the per-address cycle profile of the open probes to this file.
    trace: (QEMU) write the one-instruction-per-line execution trace to this file.
    """
    t = prog.target
    t0 = time.perf_counter()
    if t.runner == "host":
        r = _run([str(prog.elf)])
        text, err = r.stdout.decode("ascii", "replace"), r.stderr.decode(errors="replace")
        got: list[tuple[int, int]] = []
    elif t.runner == "qemu":
        cmd = ["qemu-system-arm", "-M", t.machine, "-nographic", "-monitor", "none",
               "-serial", "none", "-semihosting", "-kernel", str(prog.elf)]
        if trace is not None:
            cmd[1:1] = [*_one_insn_per_block(), "-d", "exec,nochain", "-D", str(trace)]
        r = _run(cmd)
        text, err = r.stdout.decode("ascii", "replace"), r.stderr.decode(errors="replace")
        got = []
    else:
        exe = simavr_runner(work)
        out, mk = work / "uart.txt", work / "marks.txt"
        cmd = [str(exe), "-u", str(out), "-f", str(AVR_HZ)]
        if marks:
            cmd += ["-m", str(mk)]
        if profile is not None:
            cmd += ["-p", str(profile)]
        r = _run([*cmd, str(prog.elf)])
        text = out.read_bytes().decode("ascii", "replace") if out.is_file() else ""
        err = r.stderr.decode(errors="replace")
        got = []
        if marks and mk.is_file():
            for line in mk.read_text().splitlines():
                a, b = line.split()
                got.append((int(a), int(b)))
    res = RunResult(t.name, r.returncode, text, got, time.perf_counter() - t0, err)
    if r.returncode in (124, 137):
        raise PilError(f"{t.name}: timed out ({err.strip()[-300:]})")
    return res


def which_targets(names: list[str] | None = None) -> list[Target]:
    """The named targets (all by default), in table order."""
    if not names:
        return list(TARGETS.values())
    unknown = [n for n in names if n not in TARGETS]
    if unknown:
        raise KeyError(f"unknown PIL targets {unknown}; known: {list(TARGETS)}")
    return [TARGETS[n] for n in names]
