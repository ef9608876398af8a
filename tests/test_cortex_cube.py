"""The Cortex-M port inside a STM32Cube project (-DCLIMBGEN_STM32_IN_CUBE): its global symbols
and header names do not clash with what a Cube project defines.

tests/cross/cube/ stands in for a CubeMX-generated STM32F411 project: the startup file's vector
table and handlers (g_pfnVectors, Reset_Handler, SysTick_Handler, the TIMx/USART2 IRQ handlers),
system_stm32f4xx.c (SystemInit, SystemCoreClock), the HAL tick (uwTick, HAL_IncTick, ...) and a
main.c that includes the HAL's header (CMSIS peripheral and bit names such as TIM1, GPIOA,
TIM_CR1_CEN) next to climbgen.h and stm32_port.h.  Names as in STMicroelectronics/STM32CubeF4
(Drivers/CMSIS/Device/ST/STM32F4xx: startup_stm32f411xe.s, stm32f411xe.h).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

import fwbuild
from conftest import need_tool

pytestmark = pytest.mark.toolchain
CUBE = Path(__file__).resolve().parent / "cross" / "cube"
#: Name shapes a Cube project owns: exception and IRQ handlers, HAL_*, the CMSIS system file,
#: the HAL tick variables, the startup symbols.
CUBE_NAME = re.compile(r"^(\w+_Handler|\w+_IRQHandler|HAL_\w+|System\w+|uwTick\w*|g_pfnVectors|"
                       r"Reset_Handler|Default_Handler|Error_Handler|(AHB|APB)PrescTable)$")


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    need_tool("arm-none-eabi-gcc")
    return fwbuild.cached_tree(tmp_path_factory)


def _in_cube_objects(tree: Path, family: str, cpu: str, work: Path) -> list[Path]:
    """The core sources and hal_stm32.c as a Cube project compiles them (its -D symbols)."""
    data = fwbuild.design()  # the file list is the architecture's, not the design's
    srcs = [tree / s for s in data["firmware"]["core_sources"]]
    srcs.append(tree / "ports" / "cortex-m" / "hal_stm32.c")
    objs = []
    for src in srcs:
        obj = work / f"{src.stem}.o"
        fwbuild.run(["arm-none-eabi-gcc", f"-mcpu={cpu}", "-mthumb", "-Os", *fwbuild.WARN,
                     f"-DCLIMBGEN_STM32_{family}", "-DCLIMBGEN_STM32_IN_CUBE", "-DUSE_HAL_DRIVER",
                     f"-I{tree}", f"-I{tree / 'ports' / 'cortex-m'}", "-c", str(src), "-o",
                     str(obj)])
        objs.append(obj)
    return objs


def test_in_cube_library_defines_no_name_a_cube_project_owns(tree: tuple[Path, Any],
                                                             tmp_path: Path) -> None:
    path, data = tree
    for t in data["firmware"]["ports"]["cortex_m"]["targets"]:
        work = tmp_path / t["family"]
        work.mkdir()
        objs = _in_cube_objects(path, t["family"], t["cpu"], work)
        syms = fwbuild.run(["arm-none-eabi-nm", "-g", "--defined-only", *map(str, objs)])
        names = {line.split()[-1] for line in syms.splitlines() if len(line.split()) == 3}
        assert "stm32_port_tick_isr" in names and "climbgen_tick" in names
        clash = sorted(n for n in names if CUBE_NAME.match(n))
        assert clash == [], (t["family"], clash)
        weak = [line for line in syms.splitlines() if re.search(r" [WV] ", line)]
        assert weak == [], weak                  # nothing that would silently replace a Cube name


def test_links_into_a_cube_project_without_duplicate_symbols(tree: tuple[Path, Any],
                                                             tmp_path: Path) -> None:
    path, data = tree
    f4 = next(t for t in data["firmware"]["ports"]["cortex_m"]["targets"] if t["family"] == "F4")
    objs = _in_cube_objects(path, "F4", f4["cpu"], tmp_path)
    project = tmp_path / "cube_project.o"
    # the project's main.c sees CMSIS/HAL names and climbgen's headers at once: no clash
    fwbuild.run(["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-Os", *fwbuild.WARN,
                 "-DSTM32F411xE", "-DUSE_HAL_DRIVER", "-DCLIMBGEN_STM32_F4",
                 "-DCLIMBGEN_STM32_IN_CUBE", f"-I{CUBE}", f"-I{path}",
                 f"-I{path / 'ports' / 'cortex-m'}", "-c", str(CUBE / "cube_project.c"), "-o",
                 str(project)])
    elf = tmp_path / "cube.elf"
    port = path / "ports" / "cortex-m"
    fwbuild.run(["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-nostartfiles",
                 "--specs=nano.specs", "--specs=nosys.specs", f"-L{port}",
                 f"-T{port / f4['ld']}", "-Wl,--fatal-warnings", "-Wl,--gc-sections",
                 "-o", str(elf), str(project), *map(str, objs)])
    syms = fwbuild.run(["arm-none-eabi-nm", str(elf)])
    assert syms.count(" T SysTick_Handler") == 1 and " T Reset_Handler" in syms
    assert " T stm32_port_tick_isr" in syms and " T climbgen_tick" in syms
