"""The generated CMakeLists.txt (Cortex-M port): standalone build of the example with the
arm-none-eabi toolchain file, and the library inside a user's Cube/HAL-style project
(CLIMBGEN_IN_CUBE: no clock setup, no SysTick, no SysTick_Handler; the project's own startup
and tick interrupt call stm32_port_tick_isr()).  Paths with spaces on purpose."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

import fwbuild
from conftest import need_tool

pytestmark = pytest.mark.toolchain  # cmake and the cross compilers

USER_CMAKE = """cmake_minimum_required(VERSION 3.16)
project(user_robot C)
set(CMAKE_C_FLAGS "${CMAKE_C_FLAGS} -mcpu=cortex-m4 -mthumb")
set(CLIMBGEN_STM32_FAMILY F4)
set(CLIMBGEN_IN_CUBE ON)
add_subdirectory("climbgen fw")
add_executable(user_robot.elf main.c "climbgen fw/ports/cortex-m/startup.c")
target_link_libraries(user_robot.elf PRIVATE climbgen)
target_link_options(user_robot.elf PRIVATE -mcpu=cortex-m4 -mthumb -nostartfiles
  --specs=nano.specs --specs=nosys.specs "-L${CMAKE_CURRENT_SOURCE_DIR}/climbgen fw/ports/cortex-m"
  "-T${CMAKE_CURRENT_SOURCE_DIR}/climbgen fw/ports/cortex-m/stm32f411.ld" -Wl,--fatal-warnings)
"""
# The user's main.c as CubeMX shapes it: the project's SysTick_Handler (stm32f4xx_it.c in a
# real project) ticks HAL and climbgen; startup.c stands in for the project's startup file.
USER_MAIN = r"""
#include <stdint.h>
#include "stm32_port.h"
#include "climbgen.h"
static volatile uint32_t hal_ticks;
static climbgen_t cg;
void SysTick_Handler(void);
void SysTick_Handler(void)
{
    hal_ticks++;                 /* HAL_IncTick() */
    stm32_port_tick_isr();       /* climbgen: one tick per Ts (1 ms) */
}
int main(void)
{
    /* HAL_Init(); SystemClock_Config(); MX_GPIO_Init(); ... */
    stm32_port_init();
    climbgen_init(&cg);
    for (;;) {
        if (stm32_port_tick_due() != 0U) {
            climbgen_tick(&cg);
        }
    }
}
"""


def _cmake(*args: str, cwd: Path) -> str:
    return fwbuild.run(["cmake", *args], cwd=cwd, timeout=300)


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    need_tool("cmake")
    need_tool("arm-none-eabi-gcc")
    path, data = fwbuild.cached_tree(tmp_path_factory)
    return path, data


def test_cmake_builds_the_example_standalone(tree: tuple[Path, dict[str, Any]],
                                             tmp_path: Path) -> None:
    path, data = tree
    src = tmp_path / "fw copy"
    shutil.copytree(path, src)
    gen = ["-G", "Ninja"] if shutil.which("ninja") else []
    for t in data["firmware"]["ports"]["cortex_m"]["targets"]:
        build = tmp_path / f"build {t['family']}"
        _cmake("-S", str(src), "-B", str(build), *gen,
               "-DCMAKE_TOOLCHAIN_FILE=ports/cortex-m/arm-none-eabi.cmake",
               f"-DCLIMBGEN_STM32_FAMILY={t['family']}", cwd=src)
        _cmake("--build", str(build), cwd=src)
        elf = build / "climbgen_example.elf"
        assert elf.stat().st_size > 0 and (build / "climbgen_example.bin").stat().st_size > 0
        syms = fwbuild.run(["arm-none-eabi-nm", str(elf)])
        assert " T SysTick_Handler" in syms and " T climbgen_tick" in syms
    with pytest.raises(AssertionError, match="CLIMBGEN_STM32_FAMILY = H7"):
        _cmake("-S", str(src), "-B", str(tmp_path / "bad"),
               "-DCMAKE_TOOLCHAIN_FILE=ports/cortex-m/arm-none-eabi.cmake",
               "-DCLIMBGEN_STM32_FAMILY=H7", cwd=src)


def test_cmake_library_inside_a_cube_project(tree: tuple[Path, dict[str, Any]],
                                             tmp_path: Path) -> None:
    path, _ = tree
    project = tmp_path / "user project"
    shutil.copytree(path, project / "climbgen fw")
    (project / "CMakeLists.txt").write_text(USER_CMAKE)
    (project / "main.c").write_text(USER_MAIN)
    build = project / "build"
    toolchain = project / "climbgen fw" / "ports" / "cortex-m" / "arm-none-eabi.cmake"
    _cmake("-S", str(project), "-B", str(build), f"-DCMAKE_TOOLCHAIN_FILE={toolchain}",
           cwd=project)
    _cmake("--build", str(build), cwd=project)
    lib = next(build.rglob("libclimbgen.a"))
    lib_syms = subprocess.run(["arm-none-eabi-nm", str(lib)], capture_output=True, text=True,
                              check=True).stdout
    assert "SysTick_Handler" not in lib_syms          # the project's own handler links
    assert " T stm32_port_tick_isr" in lib_syms
    hal = project / "climbgen fw" / "ports" / "cortex-m" / "hal_stm32.c"
    for cube, expect in ((True, False), (False, True)):
        pre = fwbuild.run(["arm-none-eabi-gcc", "-E", "-DCLIMBGEN_STM32_F4",
                           f"-I{project / 'climbgen fw'}",
                           *(["-DCLIMBGEN_STM32_IN_CUBE"] if cube else []), str(hal)])
        # SysTick reload register and the F4 PLL register: written only when climbgen owns them
        assert ("0xE000E014UL" in pre) == expect and ("0x40023804UL" in pre) == expect, cube
    elf_syms = fwbuild.run(["arm-none-eabi-nm", str(build / "user_robot.elf")])
    assert elf_syms.count(" T SysTick_Handler") == 1
