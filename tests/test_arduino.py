"""The Arduino library (``climbgen --arduino``'s layout of the AVR port): C++ linkage of every
header, the 1.5 library specification (library.properties fields and values, folder layout),
and the real Arduino build of every example sketch with Debian's arduino-builder +
arduino-core-avr (board arduino:avr:uno), all on the generated layout.

arduino-builder is part of CI (.ci/run); locally its tests skip without it.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path
from typing import Any

import pytest

from climbgen.codegen import render
from climbgen.sim import arduino, avr_stack

import claims
import fwbuild
from conftest import IN_CI, need_tool

pytestmark = [pytest.mark.toolchain, pytest.mark.slow]  # the Arduino builder

#: Arduino library specification, 1.5 format rev. 2.2 (arduino-cli docs, "library.properties").
REQUIRED = ("name", "version", "author", "maintainer", "sentence", "paragraph", "category", "url",
            "architectures")
OPTIONAL = ("depends", "dot_a_linkage", "includes", "precompiled", "ldflags", "license")
CATEGORIES = ("Display", "Communication", "Signal Input/Output", "Sensors", "Device Control",
              "Timing", "Data Storage", "Data Processing", "Other")
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9 _.\-]*$")
SEMVER_RE = re.compile(r"^(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)"
                       r"(-[0-9A-Za-z.-]+)?(\+[0-9A-Za-z.-]+)?$")
ARCH_RE = re.compile(r"^(\*|[a-z0-9_]+(,\s*[a-z0-9_]+)*)$")


def properties(text: str) -> dict[str, str]:
    """A Java-style .properties text as Arduino reads it (# comments, key=value lines)."""
    out: dict[str, str] = {}
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        assert "=" in line, f"not a key=value line: {line!r}"
        key, value = line.split("=", 1)
        assert key not in out, f"duplicate key {key}"
        out[key] = value
    return out


def spec_violations(lib: Path) -> list[str]:
    """Every way the library folder breaks the 1.5 library specification (empty: passes)."""
    bad: list[str] = []
    props = properties((lib / "library.properties").read_text(encoding="utf-8"))
    bad += [f"missing {k}" for k in REQUIRED if k not in props]
    bad += [f"unknown key {k}" for k in props if k not in REQUIRED + OPTIONAL]
    if not NAME_RE.match(props.get("name", "")) or len(props.get("name", "")) > 63:
        bad.append(f"name {props.get('name')!r}")
    if props.get("name", "").lower().startswith("arduino"):
        bad.append("name starts with Arduino (reserved)")
    if not SEMVER_RE.match(props.get("version", "")):
        bad.append(f"version {props.get('version')!r} is not semver")
    if props.get("category") not in CATEGORIES:
        bad.append(f"category {props.get('category')!r}")
    if not ARCH_RE.match(props.get("architectures", "")):
        bad.append(f"architectures {props.get('architectures')!r}")
    for k in ("author", "maintainer", "sentence", "paragraph"):
        if not props.get(k, "").strip():
            bad.append(f"{k} empty")
    if props.get("paragraph", "").startswith(props.get("sentence", "\0")):
        bad.append("paragraph repeats sentence (the IDE shows them together)")
    url = props.get("url", "")
    if url and not re.match(r"^https?://\S+$", url):
        bad.append(f"url {url!r}")
    if props.get("dot_a_linkage", "false") not in ("true", "false"):
        bad.append("dot_a_linkage")
    # folder layout of the 1.5 format: sources under src/ (recursive), no utility/ folder,
    # examples/<name>/<name>.ino, every `includes` header in src/
    src = lib / "src"
    if not src.is_dir() or not any(src.glob("*.c")):
        bad.append("no src/ with sources")
    if (lib / "utility").exists():
        bad.append("utility/ is the flat layout only")
    for header in filter(None, (h.strip() for h in props.get("includes", "").split(","))):
        if not (src / header).is_file():
            bad.append(f"includes {header}: not in src/")
    for d in (lib / "examples").iterdir():
        if not (d / f"{d.name}.ino").is_file():
            bad.append(f"examples/{d.name} has no {d.name}.ino")
    return bad


@pytest.fixture(scope="module")
def library(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The Arduino library written from the tree (as climbgen --arduino writes it)."""
    return fwbuild.cached_library(tmp_path_factory)


def test_library_properties_follow_the_specification(tree: tuple[Path, dict[str, Any]],
                                                     library: Path) -> None:
    _, data = tree
    lib = library
    assert spec_violations(lib) == []
    props = properties((lib / "library.properties").read_text())
    assert props["version"] == data["climbgen_version"] and props["architectures"] == "avr"
    names = sorted(d.name for d in (lib / "examples").iterdir())
    assert names == ["climbgen_controller", "climbgen_experiment", "climbgen_move"]


def test_the_specification_check_can_fail(library: Path, tmp_path: Path) -> None:
    """Each rule of spec_violations() catches a broken copy."""
    lib = tmp_path / "lib"
    shutil.copytree(library, lib)
    text = (lib / "library.properties").read_text()
    for old, new, needle in (("version=0.1.0", "version=r5", "semver"),
                             ("category=Device Control", "category=Motors", "category"),
                             ("architectures=avr", "architectures=AVR!", "architectures"),
                             ("includes=climbgen.h", "includes=nothere.h", "nothere.h"),
                             ("name=climbgen", "name=-climbgen", "name")):
        (lib / "library.properties").write_text(text.replace(old, new))
        assert any(needle in v for v in spec_violations(lib)), (old, new)
    (lib / "library.properties").write_text(text.replace("author=", "writer="))
    assert "missing author" in spec_violations(lib)


CPP_MAIN = r"""
#include "climbgen.h"
#include "gpi_controller.h"
#include "trajectory.h"
#include "encoder.h"
#include "l298n.h"
#include "fault.h"
#include "experiment.h"
#include "hal.h"
#include "host_port.h"
int main()
{
    gpi_state_t st;
    traj_state_t tr;
    climbgen_t cg;
    int32_t desired = 0;
    gpi_init(&st, 0);
    traj_init(&tr, 0);
    (void)traj_step(&traj_cfg[0], &tr, &desired);
    climbgen_init(&cg);
    climbgen_tick(&cg);
    return gpi_step_%(axis)s(&st, 16, 0) > 0 ? 0 : 1;
}
"""


def test_cpp_program_links_the_c_modules(tree: tuple[Path, dict[str, Any]],
                                         tmp_path: Path) -> None:
    """A C++ translation unit calls the C API (the Arduino sketch case): it links only when
    every header declares its functions extern "C"."""
    path, data = tree
    objs = []
    for src in [*data["firmware"]["core_sources"], "ports/host/hal_host.c"]:
        obj = tmp_path / (Path(src).stem + ".o")
        fwbuild.run(["gcc", *fwbuild.WARN, "-c", f"-I{path}", f"-I{path / 'ports/host'}",
                     str(path / src), "-o", str(obj)])
        objs.append(str(obj))
    main = tmp_path / "main.cpp"
    main.write_text(CPP_MAIN % {"axis": data["axis_order"][0]})
    exe = tmp_path / "main"
    fwbuild.run(["g++", "-std=c++11", "-Wall", "-Wextra", "-Wpedantic", "-Werror", f"-I{path}",
                 f"-I{path / 'ports/host'}", str(main), *objs, "-o", str(exe)])
    fwbuild.run([str(exe)])


def test_every_generated_header_has_cpp_guards() -> None:
    files = render.render(fwbuild.design())
    headers = [p for p in files if p.endswith(".h")]
    assert len(headers) >= 14            # each header once (no Arduino mirror in the tree)
    for p in headers:
        body = render.split_banner(files[p])[1]
        assert '#ifdef __cplusplus\nextern "C" {\n#endif' in body, p
        assert body.rstrip().endswith("#endif /* " + body.split("#define ", 1)[1].split()[0]
                                      + " */"), p


@pytest.fixture(scope="module")
def arduino_sizes(library: Path,
                  tmp_path_factory: pytest.TempPathFactory) -> list[arduino.SketchSize]:
    need_tool("arduino-builder")
    if arduino.builder() is None:
        if IN_CI:
            pytest.fail("arduino-core-avr is required in CI but not installed")
        pytest.skip("arduino-core-avr not installed")
    return arduino.build_library(library, tmp_path_factory.mktemp("arduino work"))


def test_arduino_builder_builds_every_example(arduino_sizes: list[arduino.SketchSize]) -> None:
    assert [s.sketch for s in arduino_sizes] == ["climbgen_controller", "climbgen_experiment",
                                                 "climbgen_move"]
    for s in arduino_sizes:
        assert s.flash_max == 32256                      # Uno: 32 KiB minus the bootloader
        assert 1000 < s.flash < s.flash_max and 0 < s.ram < 2048, s
        assert len(s.lines) == 2 and s.lines[0].startswith("Sketch uses"), s


def test_readme_states_the_ides_sizes(arduino_sizes: list[arduino.SketchSize]) -> None:
    """The flash/RAM bytes the README quotes are the IDE's report of this build, exactly."""
    doc = claims.text("README.md")
    (mf, mr) = claims.find(doc, r"climbgen_move (\d+) bytes flash, (\d+) bytes RAM;")
    (cf, cr) = claims.find(doc, r"climbgen_controller (\d+)/(\d+);")
    (ef, er) = claims.find(doc, r"climbgen_experiment (\d+)/(\d+)\)")
    stated = {"climbgen_move": (mf, mr), "climbgen_controller": (cf, cr),
              "climbgen_experiment": (ef, er)}
    measured = {s.sketch: (str(s.flash), str(s.ram)) for s in arduino_sizes}
    assert stated == measured, "README: make arduino sizes are stale"


def test_arduino_builder_fails_on_a_warning_in_a_sketch(
        library: Path, arduino_sizes: list[arduino.SketchSize], tmp_path: Path) -> None:
    """The build is strict about climbgen's code: an unused variable in a sketch fails it."""
    broken = tmp_path / "climbgen"
    shutil.copytree(library, broken)
    for d in (broken / "examples").iterdir():
        if d.name != "climbgen_move":
            shutil.rmtree(d)
    ino = broken / "examples/climbgen_move/climbgen_move.ino"
    ino.write_text(ino.read_text().replace("void setup()\n{\n",
                                           "void setup()\n{\n    int unused_here;\n"))
    with pytest.raises(arduino.ArduinoBuildError, match="unused_here"):
        arduino.build_library(broken, tmp_path / "work")


@pytest.fixture(scope="module")
def ram_budgets(library: Path, arduino_sizes: list[arduino.SketchSize],
                tmp_path_factory: pytest.TempPathFactory) -> dict[str, avr_stack.RamBudget]:
    """Every sketch's ELF run on simavr: static RAM, deepest measured stack, free bytes."""
    if not avr_stack.available():
        if IN_CI:
            pytest.fail("libsimavr-dev is required in CI but not installed")
        pytest.skip("libsimavr-dev not installed")
    return arduino.ram_budgets(arduino_sizes, library, tmp_path_factory.mktemp("stack"))


def test_every_sketch_leaves_its_stack_headroom(arduino_sizes: list[arduino.SketchSize],
                                                ram_budgets: dict[str, avr_stack.RamBudget]
                                                ) -> None:
    """Static RAM (as the IDE reports it) + HEADROOM_FACTOR x the deepest stack measured on
    simavr fit the Uno's 2 KiB: the stack cannot run into .bss on the paths that ran, and
    paths that did not run have as much again."""
    for s in arduino_sizes:
        b = ram_budgets[s.sketch]
        assert b.static == s.ram, (s.sketch, b)          # the ELF's symbols agree with the IDE
        assert b.stack > 20, (s.sketch, b)               # the run measured a real call chain
        assert b.headroom_ok, (f"{s.sketch}: static {b.static} B + {avr_stack.HEADROOM_FACTOR} x "
                               f"stack {b.stack} B > {avr_stack.RAM_BYTES} B")


def test_the_headroom_rule_fails_a_full_sketch() -> None:
    """The rule of the test above rejects the experiment sketch as it was (2 042 B static)."""
    assert not avr_stack.RamBudget(2042, 77, 3.0).headroom_ok
    assert avr_stack.RamBudget(2042 - 154, 77, 3.0).headroom_ok
    assert avr_stack.RamBudget(1615, 187, 3.0).free == 246


def test_readme_states_the_ram_budgets(ram_budgets: dict[str, avr_stack.RamBudget]) -> None:
    """The static RAM / deepest stack / free bytes the README quotes are this measurement."""
    doc = claims.text("README.md")
    stated = {name: tuple(claims.find(doc, name + r" (\d+) \+ (\d+) B, (\d+) B free"))
              for name in ram_budgets}
    measured = {name: (str(b.static), str(b.stack), str(b.free)) for name, b in ram_budgets.items()}
    assert stated == measured, "README: make arduino RAM budgets are stale"
