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
import json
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
    """The interpreter for cppcheck's MISRA addon (:func:`run_misra`): the python3 installed
    beside cppcheck (Debian's cppcheck depends on it), else the one running the tests.  Never
    a wrapper found on PATH, such as a pyenv shim (a bash start per run)."""
    cppcheck = shutil.which("cppcheck")
    beside = Path(cppcheck).resolve().parent / "python3" if cppcheck else None
    return str(beside) if beside is not None and beside.is_file() else sys.executable


CPPCHECK = ["cppcheck", "--enable=all", "--error-exitcode=1", "--suppress=missingIncludeSystem",
            "-q", "--template={file}:{line}:{severity}:{id}:{message}"]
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


def _cppcheck_cmd(cfg: Config) -> list[str]:
    """cppcheck --enable=all on one configuration (its platform, library, -I and -D)."""
    cmd = list(CPPCHECK)
    cmd += ["--language=c++"] if cfg.language == "c++" else ["--std=c99"]
    cmd += [f"--platform={cfg.platform}", f"--library={cfg.library}"]
    cmd += [f"-I{i}" for i in cfg.includes] + [f"-D{d}" for d in cfg.defines + cfg.predefined]
    return cmd + list(cfg.sources)


def _parse_cppcheck(stderr: str, tree: Path) -> list[Finding]:
    """The findings cppcheck printed (``CPPCHECK``'s template)."""
    found = []
    for m in _CPPCHECK_LINE.finditer(stderr):
        rule = m.group("id")
        tool = "misra" if rule.startswith("misra-") else "cppcheck"
        found.append(Finding(tool, rule, normalise(m.group("file"), tree), int(m.group("line")),
                             m.group("msg").strip()))
    return found


def _run_cppcheck_dumps(tree: Path, cfg: Config, build_dir: Path,
                        interpreter: str | None = None) -> tuple[list[Finding], list[Path]]:
    """cppcheck's findings on one configuration and, for C, the dump of each source (in the
    order cppcheck checks them) that its MISRA addon reads.  By default cppcheck runs with
    ``--addon=misra`` and ``true`` as the addon's interpreter, so it writes the dumps and the
    empty ctu-info files into ``build_dir`` as for the addon, and the addon's runs are
    :func:`run_misra`'s; with ``interpreter`` cppcheck runs the addon itself."""
    cmd = _cppcheck_cmd(cfg)
    if cfg.language == "c":                             # MISRA C does not apply to C++
        cmd += ["--addon=misra", f"--addon-python={interpreter or _no_addon()}"]
    build_dir.mkdir()
    proc = subprocess.run([*cmd, f"--cppcheck-build-dir={build_dir}"], cwd=tree,
                          capture_output=True, text=True, timeout=300)
    found = _parse_cppcheck(proc.stderr, tree)
    # (cppcheck's exit code ignores unusedFunction, so only "1 without findings" is odd)
    if proc.returncode not in (0, 1) or (proc.returncode == 1 and not found):
        raise RuntimeError(f"cppcheck ({cfg.name}) exit {proc.returncode} with "
                           f"{len(found)} parsed findings:\n{proc.stderr[-3000:]}")
    if cfg.language != "c":
        return found, []
    # files.txt: "<name>::<source>" per source in the order cppcheck checks them (and
    # "<name>:<defines>:<source>"); the addon reads <name>.dump
    files = [line.split("::", 1) for line in
             (build_dir / "files.txt").read_text().splitlines() if "::" in line]
    dumps = [build_dir / f"{name}.dump" for name, _ in files]
    if sorted(s for _, s in files) != sorted(cfg.sources) or not all(d.is_file() for d in dumps):
        raise RuntimeError(f"cppcheck ({cfg.name}) wrote dumps of {files}, not of "
                           f"{cfg.sources}:\n{proc.stderr[-3000:]}")
    return found, dumps


def _no_addon() -> str:
    """An interpreter for cppcheck's addon runs that runs nothing (empty output, exit 0)."""
    true = shutil.which("true")
    if true is None:
        raise RuntimeError("no `true` on PATH")
    return true


def misra_addon() -> Path:
    """cppcheck's MISRA addon, misra.py: beside the cppcheck executable (cppcheck's own first
    choice) or in a distribution's data directory (Debian: /usr/lib/<triplet>/cppcheck)."""
    cppcheck = shutil.which("cppcheck")
    exe_dir = Path(cppcheck).resolve().parent if cppcheck else None
    places = ([exe_dir / "addons", exe_dir.parent / "share" / "cppcheck" / "addons"]
              if exe_dir else [])
    places += sorted(Path("/usr/lib").glob("*/cppcheck/addons")) + [
        Path("/usr/lib/cppcheck/addons"), Path("/usr/share/cppcheck/addons")]
    for place in places:
        if (place / "misra.py").is_file():
            return place / "misra.py"
    raise RuntimeError(f"cppcheck's misra.py is in none of {[str(p) for p in places]}")


#: an object's address (the dump's ids and references), not a token's text (str="0x10")
_DUMP_ID = re.compile(rb'=(?<!str=)"(0x[0-9a-f]+)"')
#: the sections written in address order (from sets of pointers), and what separates their
#: elements: compared as sets
_DUMP_UNORDERED = ((b"<macro-usage>", b"</macro-usage>", b"\n"),
                   (b"<variables>", b"</variables>", b"\n"),
                   (b"<valueflow>", b"</valueflow>", b"</values>\n"))


def dump_key(dump: Path) -> str:
    """What MISRA reads of a cppcheck dump, as a sha256: the dump without its configuration's
    name (``<dump cfg="...">``, the -D list), each address replaced by its number in order of
    first appearance, and the elements of the sections written in address order sorted.  Two
    dumps with the same key are the same program up to where cppcheck put its objects in
    memory, so the addon's findings and ctu-info for one are those of the other."""
    text = dump.read_bytes()
    head = text.find(b"<dump cfg=")
    if head >= 0:
        text = text[:head] + text[text.index(b">", head):]
    parts = _DUMP_ID.split(text)
    ids = parts[1::2]
    number = {address: b'="%d"' % n for n, address in enumerate(dict.fromkeys(ids))}
    parts[1::2] = map(number.__getitem__, ids)
    text = b"".join(parts)
    digest = hashlib.sha256()
    pos = 0
    for begin, end, sep in _DUMP_UNORDERED:
        a, b = text.find(begin, pos), text.find(end, pos)
        if a < 0 or b < a:
            continue                                    # (not in this dump: compared as is)
        a += len(begin)
        digest.update(text[pos:a])
        digest.update(sep.join(sorted(text[a:b].split(sep))))
        pos = b
    digest.update(text[pos:])
    return digest.hexdigest()


MISRA_BATCH = CPPCHECK_CFG / "misra_batch.py"


def run_misra(tree: Path, runs: list[list[str]]) -> list[list[dict[str, Any]]]:
    """misra.py's runs (each its arguments after ``--cli``: a dump, or ctu-info files) in one
    Python process (tests/cppcheck/misra_batch.py): each run's findings, in its order."""
    if not runs:
        return []
    proc = subprocess.run([addon_python(), str(MISRA_BATCH), str(misra_addon())],
                          input="".join(json.dumps(r) + "\n" for r in runs), cwd=tree,
                          capture_output=True, text=True, timeout=600)
    out: list[list[dict[str, Any]]] = [[]]
    for line in proc.stdout.splitlines():
        if line == "END":
            out.append([])
        elif line.startswith("{"):                      # what cppcheck reads of an addon's output
            out[-1].append(json.loads(line))
    if proc.returncode != 0 or len(out) != len(runs) + 1:
        raise RuntimeError(f"misra.py exit {proc.returncode} after {len(out) - 1} of "
                           f"{len(runs)} runs:\n{proc.stderr[-3000:]}")
    return out[:-1]


#: what cppcheck's Severity::fromString knows (an addon finding of another severity is dropped)
_SEVERITIES = {"error", "warning", "style", "performance", "portability", "information", "debug"}


def _addon_findings(outputs: list[list[dict[str, Any]]], tree: Path) -> list[Finding]:
    """The findings of one cppcheck run's addon runs (``outputs`` in cppcheck's order: each
    file's, then the ctu-info's), id ``<addon>-<errorId>``: every rule on every line.

    cppcheck itself would show fewer: it reports each ``[file:line]: (severity) message`` text
    once per run (CppCheck::reportErr, CppCheckExecutor::reportErr), and without rule texts
    misra.py's message is the same for every rule, so of two rules on one line only the one
    misra.py reports first would be seen (:func:`run_cppcheck_itself`)."""
    seen = set()
    found = []
    for msg in (m for run in outputs for m in run):
        rule = f"{msg['addon']}-{msg['errorId']}"
        key = (msg["file"], msg["linenr"], msg["severity"], rule)
        if msg["severity"] not in _SEVERITIES or key in seen:
            continue
        seen.add(key)
        found.append(Finding("misra" if rule.startswith("misra-") else "cppcheck", rule,
                             normalise(msg["file"], tree), int(msg["linenr"]),
                             msg["message"].strip()))
    return found


def run_cppcheck_all(tree: Path, cfgs: list[Config], jobs: int = 2) -> tuple[list[Finding],
                                                                            list[str]]:
    """cppcheck --enable=all (+ its MISRA addon for C) on every configuration: the findings
    (sorted, unique) and what ran, one entry per configuration.

    cppcheck runs per configuration; the addon (~90 % of the time when cppcheck runs it) runs
    once per distinct dump (:func:`dump_key`: the core modules of avr, avr-experiment and
    avr-scenario, or of the Cortex-M builds, are the same program) and once per configuration
    over its files' ctu-info, as cppcheck would run it, all in few Python processes."""
    with tempfile.TemporaryDirectory() as work:
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            ran = list(pool.map(lambda ic: _run_cppcheck_dumps(tree, ic[1],
                                                               Path(work) / str(ic[0])),
                                enumerate(cfgs)))
        first: dict[str, Path] = {}                     # dump key -> the dump misra.py reads
        checked: list[list[Path]] = []                  # per configuration, in cppcheck's order
        labels = []
        for cfg, (_, dumps) in zip(cfgs, ran):
            keys = [dump_key(d) for d in dumps]
            shared = sum(k in first for k in keys)
            for key, dump in zip(keys, dumps):
                first.setdefault(key, dump)
            checked.append([first[k] for k in keys])
            labels.append(f"cppcheck{'' if cfg.language == 'c++' else ' + misra'}"
                          f"{f' ({shared} dumps as checked before)' if shared else ''}"
                          f" [{cfg.name}]")
        # each distinct dump once, in about equal parts per process (largest first)
        parts: list[list[Path]] = [[] for _ in range(max(1, jobs))]
        sizes = [0] * len(parts)
        for dump in sorted(first.values(), key=lambda d: -d.stat().st_size):
            i = sizes.index(min(sizes))
            parts[i].append(dump)
            sizes[i] += dump.stat().st_size
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            outputs = list(pool.map(lambda part: run_misra(tree, [[str(d)] for d in part]),
                                    parts))
        per_dump = {d: out for part, outs in zip(parts, outputs) for d, out in zip(part, outs)}
        # then every configuration's ctu-info (of the dumps misra.py read: the same content)
        ctu = iter(run_misra(tree, [[str(d.with_suffix(".ctu-info")) for d in dumps]
                                    for dumps in checked if dumps]))
        found = {f for own, _ in ran for f in own}
        for dumps in checked:
            if dumps:
                found.update(_addon_findings([per_dump[d] for d in dumps] + [next(ctu)], tree))
    return sorted(found), labels


def run_cppcheck(tree: Path, cfg: Config) -> list[Finding]:
    """cppcheck --enable=all (+ its MISRA addon for C) on one configuration."""
    return run_cppcheck_all(tree, [cfg], jobs=1)[0]


def run_cppcheck_itself(tree: Path, cfg: Config) -> list[Finding]:
    """What cppcheck reports when it runs the addon itself (one Python per source file), the
    reference for :func:`run_cppcheck`: the same findings less the second rules on a line,
    which cppcheck does not show (:func:`_addon_findings`)."""
    with tempfile.TemporaryDirectory() as work:
        found, _ = _run_cppcheck_dumps(tree, cfg, Path(work) / "build", addon_python())
    return sorted(set(found))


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

    cppcheck runs on every configuration, its MISRA addon once per distinct dump
    (:func:`run_cppcheck_all`).  gcc -fanalyzer reads each distinct translation unit once
    (:func:`translation_unit`): a source that preprocesses to the same text for the same
    compiler and target flags in several configurations (the core modules of avr,
    avr-experiment and avr-scenario) is analysed in the first and its findings stand for all
    of them."""
    tools = tools or {"cppcheck", "gcc-analyzer"}
    _write_scenario(tree)
    cfgs = configurations(data)
    found: set[Finding] = set()
    ran: list[str] = []
    if "cppcheck" in tools:
        cpp, ran = run_cppcheck_all(tree, cfgs, jobs)
        found.update(cpp)
    tasks = []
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
    found.update(f for r in results for f in r)
    return sorted(found), ran + [t[0] for t in tasks]
