"""Run cppcheck (with its MISRA C:2012 addon) and gcc -fanalyzer over a generated tree.

Every generated C file is analysed in the build configurations it is really compiled in
(:func:`configurations`): the core modules with each port (the AVR port is also what the
Arduino library's ``src/`` holds, as copies of the same files), each Cortex-M family, and the
QEMU semihosting build.  A finding is normalised to ``(tool, rule, file)`` with ``tool`` one of
``cppcheck`` / ``misra`` / ``gcc-analyzer`` and ``file`` relative to the tree, so it can be
compared with :data:`climbgen.codegen.deviations.DEVIATIONS`.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from climbgen.codegen import render


def addon_python() -> str:
    """The interpreter for cppcheck's MISRA addon (one run per source file and configuration):
    the python3 installed beside cppcheck (Debian's cppcheck depends on it), else the one
    running the tests.  Never a wrapper found on PATH, such as a pyenv shim: its bash start
    costs about 0.2 s per addon run, a third of the static analysis."""
    cppcheck = shutil.which("cppcheck")
    beside = Path(cppcheck).resolve().parent / "python3" if cppcheck else None
    return str(beside) if beside is not None and beside.is_file() else sys.executable


CPPCHECK = ["cppcheck", "--enable=all", "--error-exitcode=1", "--suppress=missingIncludeSystem",
            "-q", "--template={file}:{line}:{severity}:{id}:{message}",
            f"--addon-python={addon_python()}"]
ANALYZER_WARN = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion",
                 "-Wsign-conversion", "-Wshadow", "-Wdouble-promotion"]
AVR_LIBC_INCLUDE = Path("/usr/lib/avr/include")
#: where analyse() writes a scenario table (case3) for the avr-scenario configuration
SCENARIO_DIR = "emulate-scenario"
CPPCHECK_CFG = Path(__file__).resolve().parent / "cppcheck"
#: What avr-gcc -mmcu=atmega328p predefines and the generated C tests (``__AVR__`` selects the
#: AVR branches: the inline-assembly Horner of trajectory.c, gpi_controller.c's shifts,
#: climbgen_util.h); cppcheck defines none of them.  test_static_check_on.py compares them with
#: ``avr-gcc -dM -E``.
AVR_GCC_MACROS = ("__GNUC__=5", "__AVR__=1", "__AVR_ARCH__=5", "__AVR_HAVE_MUL__=1",
                  "__AVR_HAVE_MOVW__=1", "__AVR_MEGA__=1", "__AVR_ENHANCED__=1")
#: What the host's gcc (x86-64) predefines and the generated C tests (climbgen_util.h's
#: ``__GNUC__``, trajectory.h's 64-bit Horner): cppcheck's host run gets them, so it reads the
#: host build's code only.  Without a -D cppcheck explores every #if combination it finds (the
#: AVR, Cortex-M and power-up-check paths, each analysed in its own configuration) and costs
#: three times as much, for the same union of findings (test_static_analysis.py compares them
#: with ``gcc -dM -E``).
HOST_GCC_MACROS = ("__GNUC__=12", "__x86_64__=1")


@dataclass(frozen=True)
class Config:
    """One build configuration: sources, include directories, defines (relative to the tree)."""

    name: str
    sources: tuple[str, ...]
    includes: tuple[str, ...]
    defines: tuple[str, ...] = ()
    analyzer: str | None = "gcc"        # compiler for -fanalyzer (None: not analysed)
    analyzer_flags: tuple[str, ...] = ()
    language: str = "c"
    platform: str = "native"            # cppcheck --platform: native (x86-64), unix32, avr8
    predefined: tuple[str, ...] = ()    # what the compiler defines itself: for cppcheck only

    @property
    def library(self) -> Path:
        """What the system headers define for this platform (tests/cppcheck/*.cfg)."""
        return CPPCHECK_CFG / ("avr8.cfg" if self.platform == "avr8" else "int32.cfg")


@dataclass(frozen=True, order=True)
class Finding:
    tool: str
    rule: str
    file: str
    line: int
    message: str = ""

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.tool, self.rule, self.file)


def predefined_mismatches(compiler: list[str], macros: tuple[str, ...]) -> list[str]:
    """The ``NAME=VALUE`` of ``macros`` that the compiler (its argv, e.g. ``[gcc]`` or
    ``[avr-gcc, "-mmcu=atmega328p"]``) does not predefine so (``__GNUC__``: the compiler's
    version, only its presence is checked)."""
    out = subprocess.run([*compiler, "-dM", "-E", "-x", "c", "-"], input="", capture_output=True,
                         text=True, check=True, timeout=60).stdout
    defined = dict(re.findall(r"^#define (\w+) (.*)$", out, re.M))
    bad = []
    for macro in macros:
        name, value = macro.split("=")
        if name not in defined:
            bad.append(f"{name}: not predefined")
        elif name != "__GNUC__" and defined[name] != value:
            bad.append(f"{name}: {defined[name]}, not {value}")
    return bad


def need_analysers() -> None:
    """cppcheck, gcc, arm-none-eabi-gcc and avr-libc's headers: skip without a tool locally
    (without the headers the AVR configurations are not -fanalyzer'd), fail in CI."""
    import pytest

    from conftest import IN_CI, need_tool

    for tool in ("cppcheck", "gcc", "arm-none-eabi-gcc"):
        need_tool(tool)
    if not AVR_LIBC_INCLUDE.is_dir() and IN_CI:
        pytest.fail(f"avr-libc headers ({AVR_LIBC_INCLUDE}) are required in CI")


def configurations(data: dict[str, Any]) -> list[Config]:
    """Every configuration a generated C file is compiled in (see the module docstring)."""
    fw = data["firmware"]
    core = tuple(fw["core_sources"])
    cm = fw["ports"]["cortex_m"]
    out = [Config("host", core + ("ports/host/hal_host.c", "ports/host/host_batch.c",
                                  "ports/host/main.c"),
                  (".", "ports/host"), predefined=HOST_GCC_MACROS)]
    out.append(Config("avr", core + ("ports/avr/hal_avr.c", "ports/avr/main.c"),
                      (".", "ports/avr"),
                      (f"F_CPU={fw['ports']['avr']['f_cpu_hz']}UL",
                       f"__AVR_{_avr_device(fw['ports']['avr']['mcu'])}__"),
                      analyzer="gcc" if AVR_LIBC_INCLUDE.is_dir() else None,
                      # avr-libc's headers on the host compiler: ISR's "signal" attribute is
                      # AVR-only, and GCC 12 warns on every register access at a fixed small
                      # address unless told that no page is unmapped (min-pagesize=0)
                      analyzer_flags=("-isystem", str(AVR_LIBC_INCLUDE), "-Wno-attributes",
                                      "--param=min-pagesize=0"),
                      platform="avr8"))
    for t in cm["targets"]:
        out.append(Config(t["name"], core + tuple(f"ports/cortex-m/{f}" for f in
                                                  ("hal_stm32.c", "startup.c", "main.c")),
                          (".", "ports/cortex-m"), (f"CLIMBGEN_STM32_{t['family']}",),
                          analyzer="arm-none-eabi-gcc",
                          analyzer_flags=(f"-mcpu={t['cpu']}", "-mthumb"), platform="unix32"))
    out.append(Config("qemu", core + ("ports/host/hal_host.c", "ports/host/main.c",
                                      "ports/cortex-m/startup.c"),
                      (".", "ports/host", "ports/cortex-m"), ("CLIMBGEN_SEMIHOSTING",),
                      analyzer="arm-none-eabi-gcc",
                      analyzer_flags=(f"-mcpu={cm['qemu'][0]['cpu']}", "-mthumb"),
                      platform="unix32"))
    # the identification experiments (main.c with -DCLIMBGEN_EXPERIMENT, make EXPERIMENT=...)
    experiment = ("CLIMBGEN_EXPERIMENT=EXP_STEPS", "CLIMBGEN_EXPERIMENT_AXIS=0")
    avr = out[1]
    out.append(Config("avr-experiment", avr.sources, avr.includes, avr.defines + experiment,
                      analyzer=avr.analyzer, analyzer_flags=avr.analyzer_flags, platform="avr8"))
    # the emulated board's image (main.c with a scenario table, make avr SCENARIO=...; the
    # header climbgen emulate writes is put into the tree by analyse(): SCENARIO_DIR)
    out.append(Config("avr-scenario", avr.sources, avr.includes + (SCENARIO_DIR,),
                      avr.defines + ("CLIMBGEN_SCENARIO",), analyzer=avr.analyzer,
                      analyzer_flags=avr.analyzer_flags, platform="avr8"))
    # the AVR build as avr-gcc sees it (its predefined macros): cppcheck only, the host
    # compiler of the analyzer cannot take AVR inline assembly
    out.append(Config("avr-gcc", avr.sources, avr.includes, avr.defines + AVR_GCC_MACROS,
                      analyzer=None, platform="avr8"))
    cm1 = next(c for c in out if c.defines == ("CLIMBGEN_STM32_F1",))
    out.append(Config(f"{cm1.name}-experiment", cm1.sources, cm1.includes,
                      cm1.defines + experiment, analyzer=cm1.analyzer,
                      analyzer_flags=cm1.analyzer_flags, platform="unix32"))
    for sketch in sorted(path for _, path, _ in render.TEMPLATES if path.endswith(".ino")):
        out.append(Config(f"arduino-sketch-{Path(sketch).stem}", (sketch,),
                          (".", "ports/avr"), (f"F_CPU={fw['ports']['avr']['f_cpu_hz']}UL",),
                          analyzer=None, language="c++", platform="avr8"))
    return out


def _write_scenario(tree: Path) -> None:
    """The scenario table of case3 for the avr-scenario configuration (sim/emulate/build.py)."""
    from climbgen.codegen import config
    from climbgen.sim import scenarios
    from climbgen.sim.emulate import build

    header = tree / SCENARIO_DIR / "climbgen_scenario.h"
    header.parent.mkdir(exist_ok=True)
    header.write_text(build.scenario_header(scenarios.BUILTIN["case3"], config.paper_robot(),
                                            1000))


def _avr_device(mcu: str) -> str:
    """avr-libc's device macro for -mmcu (atmega328p -> ATmega328P)."""
    return {"atmega328p": "ATmega328P"}.get(mcu, mcu)


def normalise(path: str, tree: Path) -> str:
    """A reported path relative to the tree."""
    p = Path(path)
    return (p.resolve().relative_to(tree.resolve()) if p.is_absolute() else p).as_posix()


_CPPCHECK_LINE = re.compile(r"^(?P<file>[^:\n]+):(?P<line>\d+):(?P<sev>\w+):(?P<id>[\w.\-]+):"
                            r"(?P<msg>.*)$", re.M)


def run_cppcheck(tree: Path, cfg: Config, misra: bool = True) -> list[Finding]:
    """cppcheck --enable=all (+ --addon=misra) on one configuration."""
    cmd = [*CPPCHECK, *(["--addon=misra"] if misra else [])]
    if cfg.language == "c++":
        cmd += ["--language=c++"]
        cmd = [c for c in cmd if c != "--addon=misra"]       # MISRA C does not apply to C++
    else:
        cmd += ["--std=c99"]
    cmd += [f"--platform={cfg.platform}", f"--library={cfg.library}"]
    cmd += [f"-I{i}" for i in cfg.includes] + [f"-D{d}" for d in cfg.defines + cfg.predefined]
    cmd += list(cfg.sources)
    with tempfile.TemporaryDirectory() as build_dir:
        proc = subprocess.run([*cmd, f"--cppcheck-build-dir={build_dir}"], cwd=tree,
                              capture_output=True, text=True, timeout=300)
    found = []
    for m in _CPPCHECK_LINE.finditer(proc.stderr):
        rule = m.group("id")
        tool = "misra" if rule.startswith("misra-") else "cppcheck"
        found.append(Finding(tool, rule, normalise(m.group("file"), tree), int(m.group("line")),
                             m.group("msg").strip()))
    # (cppcheck's exit code ignores unusedFunction, so only "1 without findings" is odd)
    if proc.returncode not in (0, 1) or (proc.returncode == 1 and not found):
        raise RuntimeError(f"cppcheck ({cfg.name}) exit {proc.returncode} with "
                           f"{len(found)} parsed findings:\n{proc.stderr[-3000:]}")
    return found


_GCC_LINE = re.compile(r"^(?P<file>[^:\n]+):(?P<line>\d+):\d+: (?:warning|error): "
                       r"(?P<msg>.*?) \[(?P<id>-W[\w\-=]+)\]$", re.M)


def _analyzer_cmd(tree: Path, cfg: Config) -> list[str]:
    """The analyzer's compiler with the configuration's warnings, target flags and -I/-D."""
    assert cfg.analyzer is not None
    return [cfg.analyzer, *ANALYZER_WARN, *cfg.analyzer_flags,
            *(f"-I{tree / i}" for i in cfg.includes), *(f"-D{d}" for d in cfg.defines)]


def translation_unit(tree: Path, cfg: Config, source: str) -> str:
    """What ``-fanalyzer`` reads of ``source`` in ``cfg``: the compiler, its target flags and
    the preprocessed text (sha256).  gcc analyses each translation unit on its own, so two
    configurations with the same key get the same findings for it."""
    proc = subprocess.run([*_analyzer_cmd(tree, cfg), "-E", str(tree / source)],
                          capture_output=True, text=True, timeout=60)
    if proc.returncode != 0:
        raise RuntimeError(f"{cfg.analyzer} -E {source} ({cfg.name}) failed:\n"
                           f"{proc.stderr[-3000:]}")
    digest = hashlib.sha256(proc.stdout.encode()).hexdigest()
    return "\0".join((cfg.analyzer or "", *cfg.analyzer_flags, digest))


def run_analyzer(tree: Path, cfg: Config) -> list[Finding]:
    """``<cc> -fanalyzer`` (with the project's warning set) on one configuration."""
    assert cfg.analyzer is not None
    with tempfile.TemporaryDirectory() as out:
        cmd = [*_analyzer_cmd(tree, cfg), "-fanalyzer", "-O2",
               "-S", *(str(tree / s) for s in cfg.sources)]      # no assembler: AVR asm on the host
        proc = subprocess.run(cmd, cwd=out, capture_output=True, text=True, timeout=300)
    found = [Finding("gcc-analyzer", m.group("id"), normalise(m.group("file"), tree),
                     int(m.group("line")), m.group("msg"))
             for m in _GCC_LINE.finditer(proc.stderr)]
    if proc.returncode != 0 and not found:
        raise RuntimeError(f"{cfg.analyzer} -fanalyzer ({cfg.name}) failed:\n{proc.stderr[-3000:]}")
    return found


def analyse(tree: Path, data: dict[str, Any], tools: set[str] | None = None,
            jobs: int = 2) -> tuple[list[Finding], list[str]]:
    """All findings of every configuration (sorted, unique), and the list of what ran.

    gcc -fanalyzer reads each distinct translation unit once (:func:`translation_unit`): a
    source that preprocesses to the same text for the same compiler and target flags in
    several configurations (the core modules of avr, avr-experiment and avr-scenario) is
    analysed in the first and its findings stand for all of them."""
    tools = tools or {"cppcheck", "gcc-analyzer"}
    _write_scenario(tree)
    cfgs = configurations(data)
    tasks = []
    if "cppcheck" in tools:
        for cfg in cfgs:
            tasks.append((f"cppcheck{'' if cfg.language == 'c++' else ' + misra'} [{cfg.name}]",
                          lambda cfg=cfg: run_cppcheck(tree, cfg)))
    if "gcc-analyzer" in tools:
        analysed = [c for c in cfgs if c.analyzer and shutil.which(c.analyzer)]
        units = [(c, s) for c in analysed for s in c.sources]
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            keys = list(pool.map(lambda u: translation_unit(tree, *u), units))
        first: set[str] = set()
        for cfg in analysed:
            own = []
            for (c, src), key in zip(units, keys):
                if c is cfg and key not in first:
                    first.add(key)
                    own.append(src)
            shared = len(cfg.sources) - len(own)
            label = (f"{cfg.analyzer} -fanalyzer"
                     f"{f' ({shared} translation units as analysed before)' if shared else ''}"
                     f" [{cfg.name}]")
            if own:
                tasks.append((label, lambda cfg=replace(cfg, sources=tuple(own)):
                              run_analyzer(tree, cfg)))
            else:
                tasks.append((label, lambda: []))
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        results = list(pool.map(lambda t: t[1](), tasks))
    found = sorted({f for r in results for f in r})
    return found, [t[0] for t in tasks]
