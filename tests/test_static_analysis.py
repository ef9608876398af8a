"""Static analysis of ALL generated C: cppcheck --enable=all + its MISRA C:2012 addon, and
gcc -fanalyzer (host gcc, arm-none-eabi-gcc), on a freshly generated tree.

Every finding must be a listed deviation (codegen/deviations.py, rendered into REPORT.md
section 12), and every listed (rule, file) must still occur: the list is exactly the tools'
output, no more, no less.  Under CI=true a missing tool fails the tests.
"""

from __future__ import annotations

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
    analyzer finding are each reported, attributed to the right file."""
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
    cpp = {(f.tool, f.rule, f.file) for f in st.run_cppcheck(work, host)}
    assert ("misra", "misra-c2012-10.1", "l298n.c") in cpp       # x << 1, x signed
    assert ("cppcheck", "arrayIndexOutOfBounds", "l298n.c") in cpp
    gcc = {(f.tool, f.file) for f in st.run_analyzer(work, host)}
    assert ("gcc-analyzer", "l298n.c") in gcc
