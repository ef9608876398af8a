"""Static analysis of ALL generated C: cppcheck --enable=all + its MISRA C:2012 addon, and
gcc -fanalyzer (host gcc, arm-none-eabi-gcc), on a freshly generated tree.

Every finding must be a listed deviation (codegen/deviations.py, rendered into REPORT.md
section 12), and every listed (rule, file) must still occur: the list is exactly the tools'
output, no more, no less.  Under CI=true a missing tool fails the tests.
"""

from __future__ import annotations

import re
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

import fwbuild
import static_tools as st
from climbgen.codegen import deviations
from conftest import need_tool

pytestmark = pytest.mark.toolchain  # cppcheck, clang


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("sa") / "firmware"
    data = fwbuild.generate(out)
    return out, data


@pytest.fixture(scope="module")
def findings(tree: tuple[Path, dict[str, Any]]) -> tuple[list[st.Finding], list[str]]:
    st.need_analysers()
    path, data = tree
    return st.analyse(path, data)


def _allowed() -> set[tuple[str, str, str]]:
    return {(d.tool, d.rule, f) for d in deviations.DEVIATIONS for f in d.files}


def _show(found: list[st.Finding], tree: Path) -> str:
    lines = []
    for f in found:
        src = tree / f.file
        code = src.read_text().splitlines()[f.line - 1].strip() if src.is_file() else ""
        lines.append(f"{f.tool} {f.rule} {f.file}:{f.line}: {f.message}\n    {code}")
    return "\n".join(lines)


def test_every_configuration_was_analysed(findings: tuple[list[st.Finding], list[str]],
                                          tree: tuple[Path, dict[str, Any]]) -> None:
    _, ran = findings
    _, data = tree
    names = {c.name for c in st.configurations(data)}
    for name in names:
        assert any(f"[{name}]" in r and r.startswith("cppcheck") for r in ran), name
    analyzed = {r.split("[")[1].rstrip("]") for r in ran if "-fanalyzer" in r}
    expected = {c.name for c in st.configurations(data) if c.analyzer}
    assert analyzed == expected
    # every generated C source is in some configuration
    sources = {s for c in st.configurations(data) for s in c.sources}
    generated = {p.relative_to(tree[0]).as_posix() for p in tree[0].rglob("*")
                 if p.suffix in (".c", ".ino")}
    assert generated <= sources, generated - sources


def test_no_finding_outside_the_deviation_list(findings: tuple[list[st.Finding], list[str]],
                                                tree: tuple[Path, dict[str, Any]]) -> None:
    found, _ = findings
    allowed = _allowed()
    extra = [f for f in found if f.key not in allowed]
    assert not extra, "findings that are neither fixed nor listed in codegen/deviations.py:\n" + \
        _show(extra, tree[0])


def test_no_listed_deviation_is_stale(findings: tuple[list[st.Finding], list[str]]) -> None:
    found, _ = findings
    seen = {f.key for f in found}
    stale = sorted(_allowed() - seen)
    assert not stale, f"listed in codegen/deviations.py but no longer reported: {stale}"


def test_gcc_analyzer_finds_nothing(findings: tuple[list[st.Finding], list[str]],
                                    tree: tuple[Path, dict[str, Any]]) -> None:
    found, _ = findings
    # the project's warning set (any warning is a finding here, as -Werror makes it an error)
    assert st.ANALYZER_WARN == [f for f in fwbuild.WARN if f != "-Werror"]
    analyzer = [f for f in found if f.tool == "gcc-analyzer"]
    assert not analyzer, _show(analyzer, tree[0])
    assert tree[1]["static_analysis"]["analyzer_clean"]


def test_deviation_list_is_well_formed(tree: tuple[Path, dict[str, Any]]) -> None:
    path, data = tree
    seen = set()
    for d in deviations.DEVIATIONS:
        assert (d.tool, d.rule) not in seen, d.rule
        seen.add((d.tool, d.rule))
        assert d.tool in ("misra", "cppcheck", "gcc-analyzer")
        assert len(d.justification) > 60, d.rule
        for f in d.files:
            assert (path / f).is_file(), f
    report = (path / "REPORT.md").read_text()
    section = report[report.index("## 12. Static analysis deviations"):]
    for d in deviations.DEVIATIONS:
        assert f"| {d.short} | {d.category} |" in section, d.short
    assert data["static_analysis"] == deviations.report_data()


def test_the_runner_sees_an_injected_violation(tmp_path: Path,
                                               tree: tuple[Path, dict[str, Any]]) -> None:
    """The parsers are not blind: a planted MISRA violation, a cppcheck error and an
    analyzer finding are each reported, attributed to the right file; and the MISRA runs of
    static_tools (once per distinct dump, in one process) report what cppcheck does."""
    need_tool("cppcheck")
    need_tool("gcc")
    src, data = tree
    work = tmp_path / "fw"
    shutil.copytree(src, work)
    bad = work / "l298n.c"
    bad.write_text(bad.read_text() + """
int32_t l298n_planted(int32_t x);
int32_t l298n_planted(int32_t x)
{
    int32_t a[2] = {0, 0};
    int32_t *p = (int32_t *)0;
    if (x > 0) {
        return a[2] + (x << 1);
    }
    return *p;
}
""")
    # the host configuration on two of its sources (its flags, includes and platform): the
    # whole configuration is what test_no_finding_outside_the_deviation_list analyses; here
    # the planted file and a clean one show that findings are parsed and land on their file
    host = next(c for c in st.configurations(data) if c.name == "host")
    host = replace(host, sources=tuple(s for s in host.sources if s in ("encoder.c", "l298n.c")))
    assert len(host.sources) == 2, host.sources
    found = st.run_cppcheck(work, host)
    cpp = {(f.tool, f.rule, f.file) for f in found}
    assert ("misra", "misra-c2012-10.1", "l298n.c") in cpp       # x << 1, x signed
    assert ("cppcheck", "arrayIndexOutOfBounds", "l298n.c") in cpp
    # what cppcheck reports when it runs the addon itself, to the line and message, and the
    # rule it hides: misra.py also finds 15.5 on the line of 10.1 (a second return), which
    # cppcheck does not show (its message reads the same as 10.1's)
    itself = st.run_cppcheck_itself(work, host)
    line = next(f.line for f in found if f.rule == "misra-c2012-10.1" and f.file == "l298n.c")
    assert set(itself) <= set(found)
    assert {(f.rule, f.file, f.line) for f in set(found) - set(itself)} == \
        {("misra-c2012-15.5", "l298n.c", line)}
    gcc = {(f.tool, f.file) for f in st.run_analyzer(work, host)}
    assert ("gcc-analyzer", "l298n.c") in gcc


#: Macros the generated C tests that no configuration defines, and why cppcheck need not read
#: their branch: defining them only removes code or selects a branch another macro selects.
UNDEFINED_BRANCHES = {
    "CLIMBGEN_STM32_IN_CUBE": "removes the port's clock, SysTick and handler",
    "__clang__": "removes the AVR asm Horner (TRAJ_HORNER_AVR_ASM 0, as without __AVR__)",
    "__ARM_ARCH_6M__": "CLIMBGEN_ASR_BY_OFFSET 0, as without __GNUC__ (avr, stm32*)",
    "__ARM_ARCH_7M__": "TRAJ_HORNER64 1, as __x86_64__ (host)",
    "__ARM_ARCH_7EM__": "TRAJ_HORNER64 1, as __x86_64__ (host)",
    "__aarch64__": "TRAJ_HORNER64 1, as __x86_64__ (host)",
}


def _build_macros(tree: Path) -> set[str]:
    """The macros the generated C tests in #if/#ifdef/#elif and never #defines itself (the
    build's -D flags and the compiler's predefined macros)."""
    text = "\n".join(p.read_text() for p in tree.rglob("*") if p.suffix in (".c", ".h", ".ino"))
    text = re.sub(r"/\*.*?\*/|//[^\n]*", "", text, flags=re.S)
    text = text.replace("\\\n", " ")
    tested = {name for cond in re.findall(r"^\s*#\s*(?:if|ifdef|ifndef|elif)\b(.*)$", text, re.M)
              for name in re.findall(r"\b[A-Za-z_]\w*\b", cond) if name != "defined"}
    defined = set(re.findall(r"^\s*#\s*define\s+(\w+)", text, re.M))
    return tested - defined


def test_every_build_macro_is_read_by_some_configuration(
        tree: tuple[Path, dict[str, Any]]) -> None:
    """cppcheck reads each configuration with its -D flags only (the host's with the host gcc's
    predefined macros), not every #if combination: so every branch a build macro selects must
    be some configuration's, or listed in UNDEFINED_BRANCHES with the reason it adds nothing.
    (CLIMBGEN_FAULT_CHECK is climbgen_config.h's: tests/test_static_check_on.py.)"""
    path, data = tree
    defines: set[str] = set()
    for c in st.configurations(data):
        defines |= {d.split("=")[0] for d in c.defines + c.predefined}
        if c.language == "c++":
            defines.add("__cplusplus")
    macros = _build_macros(path)
    assert {"__AVR__", "__GNUC__", "__x86_64__", "CLIMBGEN_SEMIHOSTING"} <= macros, macros
    assert macros - defines == set(UNDEFINED_BRANCHES), macros - defines


def test_host_macros_are_the_host_compilers() -> None:
    """static_tools.HOST_GCC_MACROS is what the host's gcc predefines (its version aside)."""
    assert st.predefined_mismatches([need_tool("gcc")], st.HOST_GCC_MACROS) == []


def test_a_translation_unit_is_shared_only_when_it_preprocesses_the_same(
        tmp_path: Path, tree: tuple[Path, dict[str, Any]]) -> None:
    """analyse() runs -fanalyzer once per distinct translation unit: l298n.c is the same in
    avr and avr-scenario until code under CLIMBGEN_SCENARIO makes it differ, and the same
    preprocessed text with other target flags (Cortex-M0+ / M3) is not shared."""
    need_tool("gcc")
    need_tool("arm-none-eabi-gcc")
    src, data = tree
    work = tmp_path / "fw"
    shutil.copytree(src, work)
    st._write_scenario(work)
    cfgs = {c.name: c for c in st.configurations(data)}
    assert (st.translation_unit(work, cfgs["avr"], "l298n.c")
            == st.translation_unit(work, cfgs["avr-scenario"], "l298n.c"))
    assert (st.translation_unit(work, cfgs["stm32g071"], "l298n.c")
            != st.translation_unit(work, cfgs["stm32f103"], "l298n.c"))
    bad = work / "l298n.c"
    bad.write_text(bad.read_text() + "\n#ifdef CLIMBGEN_SCENARIO\n"
                   "int l298n_planted(int x);\nint l298n_planted(int x) { return x; }\n#endif\n")
    assert (st.translation_unit(work, cfgs["avr"], "l298n.c")
            != st.translation_unit(work, cfgs["avr-scenario"], "l298n.c"))


def test_a_dump_is_shared_only_when_it_reads_the_same(
        tmp_path: Path, tree: tuple[Path, dict[str, Any]]) -> None:
    """analyse() runs the MISRA addon once per distinct dump (static_tools.dump_key): l298n.c
    is the same program in avr and avr-scenario (two cppcheck processes, other addresses,
    other -D) until code under CLIMBGEN_SCENARIO makes it differ, and the same source on
    another platform (32-bit int) is not shared."""
    need_tool("cppcheck")
    src, data = tree
    work = tmp_path / "fw"
    shutil.copytree(src, work)
    st._write_scenario(work)
    cfgs = {c.name: replace(c, sources=("l298n.c",)) for c in st.configurations(data)}

    def key(name: str, run: str) -> str:
        _, dumps = st._run_cppcheck_dumps(work, cfgs[name], tmp_path / run)
        assert len(dumps) == 1
        return st.dump_key(dumps[0])

    assert key("avr", "a") == key("avr-scenario", "b")
    assert key("avr", "c") != key("stm32g071", "d")
    bad = work / "l298n.c"
    bad.write_text(bad.read_text() + "\n#ifdef CLIMBGEN_SCENARIO\n"
                   "int l298n_planted(int x);\nint l298n_planted(int x) { return x; }\n#endif\n")
    assert key("avr", "e") != key("avr-scenario", "f")
