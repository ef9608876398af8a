"""Ports and the generated tree: cross builds with -Werror, QEMU runs, Arduino library, static
asserts of impossible timer settings, determinism, golden copy (the sizes: tests/test_pil.py).

Needs the cross toolchains (`make toolchains`: avr-gcc, arm-none-eabi-gcc,
qemu-system-arm); they are part of CI, so a missing one fails rather than skips.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import pytest

from climbgen.codegen import arduino_library, config, output, pipeline, render
from climbgen.sim.pil import targets

import fwbuild

pytestmark = [pytest.mark.toolchain, pytest.mark.slow]  # cross compilers, QEMU, simavr, Arduino

ROOT = fwbuild.ROOT
GOLDEN = ROOT / "firmware"


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict[str, Any]]:
    """The default tree, built by its own Makefile: every port and the QEMU runs."""
    tree, data = fwbuild.cached_tree(tmp_path_factory)
    build = tmp_path_factory.mktemp("build")
    fwbuild.run(["make", "-s", "-j2", "-C", str(tree), f"BUILD={build}", "host", "avr",
                 "cortex-m"])
    fwbuild.run(["make", "-s", "-C", str(tree), f"BUILD={build}", "qemu"], timeout=240)
    return tree, build, data


def test_make_builds_every_port(built: tuple[Path, Path, dict[str, Any]]) -> None:
    tree, build, data = built
    images = [build / "host" / "libclimbgen.so", build / "host" / "example",
              build / "avr" / "climbgen.elf", build / "avr" / "climbgen.hex"]
    for t in data["firmware"]["ports"]["cortex_m"]["targets"]:
        images += [build / "cortex-m" / t["name"] / "climbgen.elf",
                   build / "cortex-m" / t["name"] / "climbgen.bin"]
    for img in images:
        assert img.is_file() and img.stat().st_size > 0, img
    makefile = (tree / "Makefile").read_text()
    assert "-Werror" in makefile and "-Wl,--fatal-warnings" in makefile
    for target in ("host:", "avr:", "cortex-m:", "qemu:", "size:", "flash-avr:", "flash-stm32:"):
        assert f"\n{target}" in makefile


def test_qemu_prints_the_hosts_bits(built: tuple[Path, Path, dict[str, Any]]) -> None:
    _, build, data = built
    host = (build / "host" / "example.out").read_bytes()
    ex = data["firmware"]["example"]
    assert host.count(b"\n") == ex["ticks"] // ex["print_every"] * len(data["axis_order"])
    for q in data["firmware"]["ports"]["cortex_m"]["qemu"]:
        assert (build / "qemu" / f"{q['name']}.out").read_bytes() == host, q["machine"]


def test_avr_prints_the_hosts_bits(built: tuple[Path, Path, dict[str, Any]],
                                   tmp_path: Path) -> None:
    """The host example built for the ATmega328P (16-bit int) and run on simavr."""
    tree, build, data = built
    # the host port's log ring is not used by the example: a small one leaves the 2 KB of
    # SRAM to climbgen_t (two coefficient buffers per axis since moves are prepared ahead)
    srcs = [*(tree / s for s in data["firmware"]["core_sources"]),
            tree / "ports/host/hal_host.c", tree / "ports/host/main.c"]
    out = targets.run_c(targets.TARGETS["avr"], srcs, tmp_path, include=[tree, tree / "ports/host"],
                        defines=["-DHOST_LOG_BYTES=128UL"])
    assert out.encode("ascii") == (build / "host" / "example.out").read_bytes()


def _example_rows(text: str) -> list[list[int]]:
    return [[int(x) for x in line.split()] for line in text.splitlines()]


def test_host_example_reaches_every_target(built: tuple[Path, Path, dict[str, Any]]) -> None:
    """The toy closed loop: at the end of each dwell the wheel sits on its target."""
    _, build, data = built
    ex = data["firmware"]["example"]
    rows = _example_rows((build / "host" / "example.out").read_text())
    period = ex["duration_ticks"] + ex["dwell_ticks"]
    for i, _name in enumerate(data["axis_order"]):
        cpr = data["firmware"]["axes"][i]["counts_per_rev"]
        at = {r[0]: r for r in rows if r[1] == i}
        for k, target in ((1, cpr), (2, 0)):
            tick = k * period - ex["print_every"]
            assert abs(at[tick][2] - target) <= 1, (i, tick, at[tick])
            assert at[tick][4] == target * 16                     # desired, Q4


def test_makefile_library_drives_the_host_port(built: tuple[Path, Path, dict[str, Any]]) -> None:
    """build/host/libclimbgen.so, as make host builds it for the co-simulation."""
    _, build, data = built
    lib = fwbuild.declare(ctypes.CDLL(str(build / "host" / "libclimbgen.so")))
    assert lib.host_format_version() == data["format_version"]
    assert lib.host_num_axes() == 2 and lib.host_pwm_top() == data["pwm_top"]
    lib.host_hal_reset()
    lib.host_init()
    assert lib.host_move(0, 100, 200, 0) == 1
    lib.host_run(50)
    assert lib.host_ticks() == 50 and lib.host_desired_q4(0) > 0
    assert lib.host_command_q14(0) > 0 and lib.host_in1(0) == 1 and lib.host_in2(0) == 0


def _compilers(data: dict[str, Any]) -> list[tuple[str, list[str], list[str]]]:
    """(compiler, flags, port headers it must also compile) for every target."""
    out = [("gcc", [], ["ports/host/host_port.h"]),
           ("avr-gcc", ["-mmcu=atmega328p", "-DF_CPU=16000000UL"], ["ports/avr/avr_port.h"])]
    for t in data["firmware"]["ports"]["cortex_m"]["targets"]:
        out.append(("arm-none-eabi-gcc", [f"-mcpu={t['cpu']}", "-mthumb",
                                          f"-DCLIMBGEN_STM32_{t['family']}"],
                    ["ports/host/host_port.h", "ports/cortex-m/stm32.h",
                     "ports/cortex-m/stm32_port.h"]))
    return out


def test_every_header_compiles_on_its_own(built: tuple[Path, Path, dict[str, Any]],
                                          tmp_path: Path) -> None:
    tree, _, data = built
    for cc, flags, port_headers in _compilers(data):
        units = []
        for h in [*data["firmware"]["core_headers"], *port_headers]:
            unit = tmp_path / f"{cc}-{h.replace('/', '_')}.c"
            unit.write_text(f'#include "{tree / h}"\n')
            units.append(str(unit))
        fwbuild.run([cc, *fwbuild.WARN, *flags, "-fsyntax-only", f"-I{tree}",
                     f"-I{tree / 'ports' / 'host'}", f"-I{tree / 'ports' / 'cortex-m'}",
                     f"-I{tree / 'ports' / 'avr'}", *units])


def test_public_headers_compile_as_cpp(built: tuple[Path, Path, dict[str, Any]],
                                       tmp_path: Path) -> None:
    """The Arduino sketch is C++: the headers it includes must be valid C++ too."""
    tree, _, _ = built
    for cc, flags, inc in (("g++", [], ["climbgen.h", "hal.h", "encoder.h", "l298n.h",
                                        "host_port.h"]),
                           ("avr-g++", ["-mmcu=atmega328p"], ["climbgen.h", "avr_port.h"])):
        unit = tmp_path / f"{cc}.cpp"
        unit.write_text("".join(f'#include "{h}"\n' for h in inc))
        fwbuild.run([cc, "-std=c++11", "-Wall", "-Wextra", "-Wpedantic", "-Werror", *flags,
                     "-fsyntax-only", f"-I{tree}", f"-I{tree / 'ports' / 'host'}",
                     f"-I{tree / 'ports' / 'avr'}", str(unit)])


# gcc -fanalyzer on the host build (the warning set, core + host port): the static analysis'
# host configuration, tests/test_static_analysis.py::test_gcc_analyzer_finds_nothing


def test_arduino_library_builds(built: tuple[Path, Path, dict[str, Any]], tmp_path: Path) -> None:
    """library.properties + src/ + examples/<name>/<name>.ino, compiled as the IDE would
    (C sources with avr-gcc, the sketch as C++ with avr-g++, a stand-in for the core's main)."""
    tree, _, data = built
    lib = tmp_path / "climbgen"
    output.write_tree(lib, arduino_library.from_tree(tree))
    props = dict(line.split("=", 1) for line in (lib / "library.properties").read_text()
                 .splitlines() if "=" in line and not line.startswith("#"))
    assert props["name"] == "climbgen" and props["architectures"] == "avr"
    assert props["version"] == data["climbgen_version"]
    ino = lib / "examples" / "climbgen_move" / "climbgen_move.ino"
    src = sorted((lib / "src").glob("*.c"))
    assert {p.name for p in src} >= {*data["firmware"]["core_sources"], "hal_avr.c"}
    objs = []
    for c in src:
        obj = tmp_path / (c.stem + ".o")
        fwbuild.run(["avr-gcc", *fwbuild.WARN, "-mmcu=atmega328p", "-DF_CPU=16000000L", "-Os",
                     f"-I{lib / 'src'}", "-c", str(c), "-o", str(obj)])
        objs.append(str(obj))
    core = tmp_path / "core_main.cpp"
    core.write_text("void setup();\nvoid loop();\n"
                    "int main() { setup(); for (;;) { loop(); } }\n")
    fwbuild.run(["avr-g++", "-std=gnu++11", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
                 "-mmcu=atmega328p", "-DF_CPU=16000000L", "-Os", f"-I{lib / 'src'}", "-x", "c++",
                 str(ino), "-x", "c++", str(core), "-x", "none", *objs, "-o",
                 str(tmp_path / "sketch.elf")])


def _compile_port(tree: Path, which: str, extra: tuple[str, ...] = ()) -> None:
    if which == "avr":
        fwbuild.run(["avr-gcc", *fwbuild.WARN, "-mmcu=atmega328p", "-DF_CPU=16000000UL",
                     *extra, "-fsyntax-only", f"-I{tree}", f"-I{tree / 'ports/avr'}",
                     str(tree / "ports/avr/hal_avr.c")])
    elif which == "host":
        fwbuild.run(["gcc", *fwbuild.WARN, "-fsyntax-only", f"-I{tree}",
                     f"-I{tree / 'ports/host'}", str(tree / "ports/host/hal_host.c")])
    else:
        fwbuild.run(["arm-none-eabi-gcc", *fwbuild.WARN, "-mthumb", *extra, "-fsyntax-only",
                     f"-I{tree}", str(tree / "ports/cortex-m/hal_stm32.c")])


STM32_FLAGS = [("-mcpu=cortex-m0plus", "-DCLIMBGEN_STM32_G0"), ("-mcpu=cortex-m3",
               "-DCLIMBGEN_STM32_F1"), ("-mcpu=cortex-m4", "-DCLIMBGEN_STM32_F4")]


@pytest.mark.parametrize("robot,avr_tag,stm32_tag", [
    ({"pwm_top": 65535, "pwm_frequency_hz": 100000}, "avr_pwm_frequency_reachable",
     "stm32_pwm_frequency_reachable"),
    ({"pwm_top": 1000}, "avr_pwm_frequency_reachable", "stm32_pwm_frequency_reachable"),
    ({"ts": 0.03, "pole": -2.0}, "avr_tick_period_reachable", None),
])
def test_ports_refuse_impossible_settings(tmp_path: Path, robot: dict[str, Any], avr_tag: str,
                                          stm32_tag: str | None) -> None:
    """Settings a port cannot realize fail its build with a named static assert (never run
    at the wrong rate); the host port, which has no timers, still builds."""
    data = fwbuild.robot(**robot)
    fwbuild.generate(tmp_path / "fw", data)
    tree = tmp_path / "fw"
    _compile_port(tree, "host")
    with pytest.raises(AssertionError) as err:
        _compile_port(tree, "avr")
    assert avr_tag in str(err.value)
    for flags in STM32_FLAGS:
        if stm32_tag is None:
            _compile_port(tree, "stm32", flags)
        else:
            with pytest.raises(AssertionError) as err:
                _compile_port(tree, "stm32", flags)
            assert stm32_tag in str(err.value)


def test_avr_port_refuses_another_clock(built: tuple[Path, Path, dict[str, Any]]) -> None:
    tree, _, _ = built
    with pytest.raises(AssertionError) as err:
        fwbuild.run(["avr-gcc", *fwbuild.WARN, "-mmcu=atmega328p", "-DF_CPU=8000000UL",
                     "-fsyntax-only", f"-I{tree}", f"-I{tree / 'ports/avr'}",
                     str(tree / "ports/avr/hal_avr.c")])
    assert "F_CPU differs" in str(err.value)


def test_timer_settings_in_the_design_data() -> None:
    fw = fwbuild.design()["firmware"]
    avr = fw["ports"]["avr"]
    assert (avr["pwm"]["prescaler"], avr["pwm"]["actual_hz"], avr["pwm"]["ok"]) == (1, 20000.0,
                                                                                    True)
    assert (avr["tick"]["prescaler"], avr["tick"]["ocr"], avr["tick"]["error_ppm"]) == (64, 249, 0)
    for t in fw["ports"]["cortex_m"]["targets"]:
        assert t["pwm"]["actual_hz"] == 20000.0 and t["pwm"]["error_ppm"] == 0
        assert t["systick"]["reload"] + 1 == t["sysclk_hz"] // 1000
    bad = fwbuild.robot(pwm_top=1000)["firmware"]["ports"]["avr"]["pwm"]
    assert not bad["ok"] and bad["error_ppm"] > 10_000


def test_generation_is_deterministic(tmp_path: Path) -> None:
    """Same inputs, same bytes, also through the writer (generation time is measured by
    `make bench`: generate_cold_s, not asserted here)."""
    files = render.render(pipeline.build(config.paper_robot()))
    output.write_tree(tmp_path / "a", files)
    again = render.render(pipeline.build(config.paper_robot()))
    assert files == again
    for rel, text in files.items():
        data = (tmp_path / "a" / rel).read_bytes()
        assert data == (text if isinstance(text, bytes) else text.encode("utf-8")), rel


def test_golden_firmware_is_current() -> None:
    """firmware/ is the committed output of `climbgen --pole -50 --out firmware`."""
    files = render.render(pipeline.build(config.paper_robot()))
    for rel, text in files.items():
        assert (GOLDEN / rel).read_text(encoding="utf-8") == text, \
            f"{rel} is stale: regenerate firmware/ (see the README)"


def test_report_documents_the_ports() -> None:
    report = render.render(fwbuild.design())["REPORT.md"]
    assert "Firmware around the controller" in report
    for needle in ("Timer1", "Timer2", "TIM1", "SysTick", "SIZES.md", "climbgen sizes",
                   "stm32f103", "20000 Hz"):
        assert needle in report, needle


def _axes(n: int) -> dict[str, Any]:
    return {f"w{i}": {"A": (159.0, 260.0)[i % 2], "B": (11.0, 13.0)[i % 2],
                      "counts_per_rev": 1200} for i in range(n)}


@pytest.mark.parametrize("n,targets", [(3, ["stm32f103", "stm32f411"]), (4, ["stm32f411"]),
                                       (5, [])])
def test_ports_that_cannot_drive_the_axes_are_left_out(tmp_path: Path, n: int,
                                                       targets: list[str]) -> None:
    """Port capacity at generation: AVR 2 axes, STM32G0 2, STM32F1 3, STM32F4 4.  A port or
    target that cannot drive the robot is named in one warning line and not generated; what
    is generated builds (make all, -Werror) and its static assert holds."""
    data = fwbuild.robot(axes=_axes(n))
    fw = data["firmware"]
    assert [t["name"] for t in fw["ports"]["cortex_m"]["targets"]] == targets
    left = [o["port"] for o in fw["left_out"]]
    assert left == ["avr", *(t for t in ("stm32g071", "stm32f103", "stm32f411")
                             if t not in targets)]
    assert all(f"the robot has {n}" in o["message"] and "\n" not in o["message"]
               for o in fw["left_out"])
    files = render.render(data)
    assert not any(p.startswith("ports/avr/") for p in files)
    assert ("ports/cortex-m/hal_stm32.c" in files) == bool(targets)
    assert "ports/cortex-m/startup.c" in files                  # QEMU runs keep it
    fwbuild.generate(tmp_path / "fw", data)
    build = tmp_path / "build"
    fwbuild.run(["make", "-s", "-j2", "-C", str(tmp_path / "fw"), f"BUILD={build}", "all"])
    for t in targets:
        assert (build / "cortex-m" / t / "climbgen.bin").stat().st_size > 0
    with pytest.raises(AssertionError, match="no avr port in this tree"):
        fwbuild.run(["make", "-s", "-C", str(tmp_path / "fw"), f"BUILD={build}", "avr"])
    report = files["REPORT.md"]
    assert "Left out of this tree" in report and "port avr (ATmega328P)" in report


def test_generate_warns_once_per_left_out_port(tmp_path: Path) -> None:
    import contextlib
    import io

    from climbgen import cli

    robot = tmp_path / "four.toml"
    robot.write_text("".join(f"[axes.w{i}]\nA = 159.0\nB = 11.0\ncounts_per_rev = 1200\n"
                             for i in range(4)))
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        assert cli.main(["--config", str(robot), "--out", str(tmp_path / "fw")]) == 0
    lines = err.getvalue().splitlines()
    assert len(lines) == 3 and all(line.startswith("climbgen: warning: port ") for line in lines)
    assert "avr" in lines[0] and "stm32g071" in lines[1] and "stm32f103" in lines[2]
