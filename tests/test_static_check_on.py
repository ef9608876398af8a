"""Static analysis of the C that only a robot with the power-up check compiles, and of the AVR
branch as avr-gcc and clang --target=avr compile it (docs/verification.md).

The power-up check (``fault_check = true``) changes one generated C file: climbgen_config.h sets
CLIMBGEN_FAULT_CHECK = 1, which compiles the check's code in climbgen.c, climbgen.h, fault.c and
fault.h.  That tree goes through the tools, flags and deviation policy of
tests/test_static_analysis.py (cppcheck --enable=all + MISRA, gcc -fanalyzer) in one build per
integer model: cppcheck on AVR (16-bit int; also with avr-gcc's predefined macros) and
Cortex-M0+ (32-bit; the host's 64-bit long adds nothing to the check's stdint code), the
analyzer on host, AVR and Cortex-M0+; every other
configuration compiles the same files with other ports' mains, which the check does not change
(the first test shows it).  Every finding must be a deviation of codegen/deviations.py for a tree with the
check (``Deviation.files_for(True)``), and what differs from the default tree must occur.

The AVR inline assembly (trajectory.c, ``TRAJ_HORNER_AVR_ASM``): cppcheck reads its C with
``__AVR__`` defined (static_tools.AVR_GCC_MACROS, compared here with avr-gcc's own); avr-gcc
allocates and assembles its operands at every optimisation level; clang --target=avr compiles
the AVR build warning-free (the asm is GCC's: clang takes the C) and its analyzer finds nothing.
"""

from __future__ import annotations

import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

import fwbuild
import static_tools as st
from climbgen.codegen import config, deviations
from conftest import IN_CI, need_tool

pytestmark = pytest.mark.toolchain  # cppcheck, gcc, avr-gcc, clang

#: the builds cppcheck (+ MISRA) and gcc -fanalyzer see with the check (static_tools names)
CPPCHECK_ON = ("avr", "avr-gcc", "stm32g071")
ANALYZER_ON = ("host", "avr", "stm32g071")
#: -O levels a user's build may choose (the Arduino IDE: -Os; PlatformIO debug: -Og)
AVR_O_LEVELS = ("-O0", "-O1", "-O2", "-O3", "-Os", "-Og")
#: avr-libc's ISR() is written for GCC: clang warns at each use about its empty variadic
#: argument and GCC's externally_visible attribute (in avr-libc's macro, not in our code)
CLANG_AVR_LIBC = ("-Wno-gnu-zero-variadic-macro-arguments", "-Wno-unknown-attributes")


@pytest.fixture(scope="module")
def on(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    data = fwbuild.design(config.paper_robot(fault_check=True))
    assert data["faults"]["check_any"]
    return fwbuild.cached_tree(tmp_path_factory, "fault-check", data)


@pytest.fixture(scope="module")
def findings(on: tuple[Path, dict[str, Any]]) -> list[st.Finding]:
    st.need_analysers()
    tree, data = on
    cfgs = {c.name: c for c in st.configurations(data)}
    found, _ = st.run_cppcheck_all(tree, [cfgs[n] for n in CPPCHECK_ON])
    assert all(cfgs[n].analyzer for n in ANALYZER_ON)
    with ThreadPoolExecutor(max_workers=2) as pool:
        analyzer = list(pool.map(lambda n: st.run_analyzer(tree, cfgs[n]), ANALYZER_ON))
    return sorted({*found, *(f for r in analyzer for f in r)})


def _sources(tree: Path) -> dict[str, bytes]:
    return {p.relative_to(tree).as_posix(): p.read_bytes() for p in tree.rglob("*")
            if p.suffix in (".c", ".h", ".ino")}


def test_the_check_changes_only_climbgen_config_h(
        on: tuple[Path, dict[str, Any]], tmp_path_factory: pytest.TempPathFactory) -> None:
    """Why one build per platform suffices: every other C file is the default tree's."""
    default, _ = fwbuild.cached_tree(tmp_path_factory)
    a, b = _sources(default), _sources(on[0])
    assert a.keys() == b.keys()
    assert [f for f in a if a[f] != b[f]] == ["climbgen_config.h"]
    assert "#define CLIMBGEN_FAULT_CHECK 1" in b["climbgen_config.h"].decode()


def test_check_on_findings_are_listed_deviations(findings: list[st.Finding],
                                                 on: tuple[Path, dict[str, Any]]) -> None:
    allowed = {(d.tool, d.rule, f) for d in deviations.DEVIATIONS for f in d.files_for(True)}
    extra = [f for f in findings if f.key not in allowed]
    assert not extra, "findings with the check on, neither fixed nor listed:\n" + "\n".join(
        f"{f.tool} {f.rule} {f.file}:{f.line}: {f.message}" for f in extra)
    assert not [f for f in findings if f.tool == "gcc-analyzer"]


def test_check_on_differences_of_the_deviation_list_occur(findings: list[st.Finding]) -> None:
    """What ``check_files`` adds is reported with the check, what it drops is not."""
    seen = {f.key for f in findings}
    differ = [d for d in deviations.DEVIATIONS if d.check_files is not None]
    assert differ
    for d in differ:
        for f in set(d.check_files or ()) - set(d.files):
            assert (d.tool, d.rule, f) in seen, (d.rule, f)
        for f in set(d.files) - set(d.check_files or ()):
            assert (d.tool, d.rule, f) not in seen, (d.rule, f)


def test_check_on_report_lists_its_own_deviations(on: tuple[Path, dict[str, Any]]) -> None:
    tree, data = on
    assert data["static_analysis"] == deviations.report_data(check=True)
    section = (tree / "REPORT.md").read_text().split("## 12. Static analysis deviations")[1]
    row = next(line for line in section.splitlines() if line.startswith("| MISRA C:2012 2.3 |"))
    assert "climbgen.c" in row.split("|")[3]
    assert "power-up check compiled in" in section


def test_avr_gcc_predefines_the_analysed_macros() -> None:
    assert st.predefined_mismatches([need_tool("avr-gcc"), "-mmcu=atmega328p"],
                                    st.AVR_GCC_MACROS) == []


@pytest.mark.parametrize("level", AVR_O_LEVELS)
def test_avr_asm_horner_is_allocated_and_assembled(level: str, tmp_path: Path,
                                                   on: tuple[Path, dict[str, Any]]) -> None:
    """avr-gcc finds registers for the asm's 26 operand bytes (with the frame pointer taken at
    -O0), the assembler accepts them (movw: even registers), and the asm is what is built."""
    avr_gcc = need_tool("avr-gcc")
    tree, data = on
    mcu = data["firmware"]["ports"]["avr"]["mcu"]
    asm = tmp_path / "trajectory.s"
    fwbuild.run([avr_gcc, f"-mmcu={mcu}", *fwbuild.WARN, level, f"-I{tree}",
                 f"-I{tree / 'ports' / 'avr'}", "-S", str(tree / "trajectory.c"), "-o", str(asm)])
    text = asm.read_text()
    assert "bst " in text and "ld " in text and "-Z" in text, "the asm Horner was not selected"
    fwbuild.run([avr_gcc, f"-mmcu={mcu}", "-c", str(asm), "-o", str(tmp_path / "t.o")])


def _need_avr_libc() -> None:
    if not st.AVR_LIBC_INCLUDE.is_dir():
        if IN_CI:
            pytest.fail(f"avr-libc headers ({st.AVR_LIBC_INCLUDE}) are required in CI")
        pytest.skip(f"avr-libc headers ({st.AVR_LIBC_INCLUDE}) not installed")


def _clang_avr(tree: Path, data: dict[str, Any]) -> list[str]:
    avr = next(c for c in st.configurations(data) if c.name == "avr")
    mcu = data["firmware"]["ports"]["avr"]["mcu"]
    # __AVR_HAVE_MUL__: what avr-gcc defines for the ATmega (clang 14 does not): the build
    # must still take the C Horner, not GCC's asm
    return ["clang", "--target=avr", f"-mmcu={mcu}", "-D__AVR_HAVE_MUL__",
            "-isystem", str(st.AVR_LIBC_INCLUDE), *(f"-I{tree / i}" for i in avr.includes),
            *(f"-D{d}" for d in avr.defines)]


def test_clang_compiles_the_avr_build_warning_free(tmp_path: Path,
                                                   on: tuple[Path, dict[str, Any]]) -> None:
    need_tool("clang")
    tree, data = on
    _need_avr_libc()
    avr = next(c for c in st.configurations(data) if c.name == "avr")
    for src in avr.sources:
        fwbuild.run([*_clang_avr(tree, data), *fwbuild.WARN, *CLANG_AVR_LIBC, "-Os", "-c",
                     str(tree / src), "-o", str(tmp_path / (Path(src).stem + ".o"))])


def test_clang_analyzer_on_the_avr_build(tmp_path: Path,
                                         on: tuple[Path, dict[str, Any]]) -> None:
    """The clang static analyzer on the modules with ``__AVR__`` branches (16-bit int; the
    check's modules are gcc -fanalyzer's, above)."""
    need_tool("clang")
    tree, data = on
    _need_avr_libc()
    proc = subprocess.run([*_clang_avr(tree, data), "-std=c99", *CLANG_AVR_LIBC, "--analyze",
                           "--analyzer-output", "text",
                           *(str(tree / s) for s in ("trajectory.c", "gpi_controller.c"))],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and "warning" not in proc.stderr, proc.stderr[-3000:]
