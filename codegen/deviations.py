"""Static-analysis deviations of the generated C: what remains after the fixes, and why.

The generated tree is analysed with cppcheck (``--enable=all``), its MISRA C:2012 addon and
``gcc -fanalyzer`` (host gcc and arm-none-eabi-gcc), in every build configuration a file is
compiled in (tests/static_tools.py; the commands are in docs/verification.md).  Everything the
tools report is either fixed in the templates or listed here: rule, the files it occurs in, and
the justification.  tests/test_static_analysis.py fails on any finding that is not listed and on
any listed (rule, file) that no longer occurs, so this table is exactly the tools' output for
the paper robot's tree.  The same tree with the power-up check compiled in (``fault_check =
true``, CLIMBGEN_FAULT_CHECK = 1; tests/test_static_check_on.py) differs in a few files:
``check_files`` lists them where they differ.  ``d["static_analysis"]`` (REPORT.md section 12)
renders the table of the generated tree's own variant.

Files are paths in the generated tree (every source exists there once; the Arduino library of
``climbgen --arduino`` copies them into its ``src/``, codegen/arduino_library.py).
MISRA categories are those of MISRA C:2012 (the addon ships no rule texts, only numbers).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Deviation:
    """One rule that is knowingly not followed, in the listed files."""

    tool: str                  # "misra" | "cppcheck" | "gcc-analyzer"
    rule: str                  # as the tool reports it: "misra-c2012-11.4", "unusedFunction"
    category: str              # MISRA: "required" | "advisory"; cppcheck: its severity
    files: tuple[str, ...]
    justification: str
    #: the files with the power-up check compiled in, where they differ from ``files``
    check_files: tuple[str, ...] | None = None

    def files_for(self, check: bool) -> tuple[str, ...]:
        """The files it occurs in, in a tree with (``check``) or without the power-up check."""
        return self.check_files if check and self.check_files is not None else self.files

    @property
    def short(self) -> str:
        """The rule as a reader knows it: "MISRA 11.4", "cppcheck unusedFunction"."""
        if self.rule.startswith("misra-c2012-"):
            return "MISRA C:2012 " + self.rule[len("misra-c2012-"):]
        return f"{self.tool} {self.rule}"


_PORT_HEADERS = ("ports/avr/avr_port.h", "ports/cortex-m/stm32_port.h",
                 "ports/host/host_port.h")
_STATIC_ASSERT_FILES = ("climbgen_config.h", "experiment.c", "experiment.h", "fault.c", "l298n.h",
                        "trajectory.c", *_PORT_HEADERS)
_UNUSED_MACRO_FILES = ("climbgen_config.h", "experiment.h", "hal.h", "trajectory.c", "trajectory.h",
                       "ports/avr/main.c", "ports/cortex-m/hal_stm32.c", "ports/cortex-m/main.c",
                       "ports/cortex-m/startup.c", "ports/cortex-m/stm32.h",
                       "ports/cortex-m/stm32_port.h")

DEVIATIONS: tuple[Deviation, ...] = (
    Deviation(
        "misra", "misra-c2012-2.3", "advisory", _STATIC_ASSERT_FILES,
        "`CLIMBGEN_STATIC_ASSERT`: C99 has no `_Static_assert`, so a compile-time check is a typedef "
        "of an array whose size is -1 when the condition fails.  The typedef is never used by "
        "design; each one is a proven bound, a timer setting or a table limit checked by the "
        "compiler (with the power-up check, climbgen.c's too: the check's state fits in the "
        "controller's bytes).", check_files=("climbgen.c", *_STATIC_ASSERT_FILES)),
    Deviation(
        "misra", "misra-c2012-2.5", "advisory", ("climbgen.c", *_UNUSED_MACRO_FILES),
        "Unused macros: the public configuration (every design constant and proven bound as "
        "`CLIMBGEN_<AXIS>_*`, the version string, the PWM tolerances, TRAJ_ORDER, the "
        "experiments' start delay) is there for the application, the tests and the fuzz "
        "drivers, not for the modules; the STM32 register map and clock constants cover three "
        "families, and the example mains serve both the move demo and the identification "
        "experiment, and climbgen.c's out-of-line marker serves the power-up check, compiled "
        "only when a robot has it: each build uses its own part (the addon counts macros of "
        "inactive #if branches as well).  trajectory.c's TRAJ_ASM_* macros are pieces of the "
        "ATmega's inline-assembly text and its unroll count, used inside the __asm__ "
        "statement, which cppcheck does not look into.", check_files=_UNUSED_MACRO_FILES),
    Deviation(
        "misra", "misra-c2012-2.4", "advisory", ("fault.h",),
        "`climbgen_fault_bit_t` names the fault bits of the public API (a fault code is their "
        "OR, returned as uint8_t); the modules use the enumeration constants, not the type."),
    Deviation(
        "misra", "misra-c2012-2.7", "advisory", ("ports/cortex-m/hal_stm32.c", "trajectory.c"),
        "stm32_irq_restore(primask) uses its parameter only as the input operand of the "
        "`msr primask` inline assembly, and the ATmega's traj_asm_eval2(poly, m, nc) its m and "
        "nc only as operands of its `mul`-step assembly, which cppcheck does not look into."),
    Deviation(
        "misra", "misra-c2012-8.5", "required",
        ("ports/cortex-m/startup.c", "ports/cortex-m/stm32_port.h"),
        "SysTick_Handler is declared in stm32_port.h (the port defines it) and, as a weak alias "
        "of Default_Handler, in startup.c, which is also linked without the STM32 port (the QEMU "
        "runs) and therefore cannot include stm32_port.h.  Both declarations are identical."),
    Deviation(
        "misra", "misra-c2012-8.7", "advisory", ("experiment.c", "fault.c",
                                                  "ports/cortex-m/hal_stm32.c",
                                                  "ports/host/hal_host.c", "climbgen.c"),
        "exp_format_row, exp_init, exp_stop, fault_init, host_log_reset, stm32_port_tick_isr "
        "and climbgen_lookahead are public API (experiment.h, fault.h, host_port.h, "
        "stm32_port.h, climbgen.h: the tests, the co-simulation through ctypes, the PIL "
        "driver, the applications and a Cube/HAL project's tick interrupt call them); in the "
        "analysed programs only their own file happens to."),
    Deviation(
        "misra", "misra-c2012-10.8", "required", ("ports/cortex-m/hal_stm32.c",),
        "(uint32_t)((STM32_PLL_P / 2UL) - 1UL) in the STM32F4 PLL register value: a constant "
        "expression, which MISRA C:2012 does not count as composite (8.10.3); the addon applies "
        "10.8 to it anyway.  Without the cast the addon reports 12.2 (it types the constant 0 "
        "as essentially unsigned char), so the cast stays."),
    Deviation(
        "misra", "misra-c2012-11.4", "advisory",
        ("ports/cortex-m/hal_stm32.c", "ports/cortex-m/startup.c"),
        "Memory-mapped registers: STM32_REG(addr) and the STM32_TIMx pointers convert fixed "
        "addresses from the reference manuals into volatile pointers; the startup code compares "
        "the linker's section symbols as uintptr_t (comparing pointers to different objects "
        "would be undefined).  Both are what register-level firmware needs; no vendor headers "
        "are used."),
    Deviation(
        "misra", "misra-c2012-19.2", "advisory", ("fault.h",),
        "fault_state_t keeps the threshold detectors' state and the fault reaction's hold state "
        "in one union (14 B of RAM per axis, which the ATmega328P's 2 kB needs): fault_init() "
        "sets the detectors' member, the latch of a fault sets the hold's, and neither is read "
        "while the other is in use (fault_update() returns the latched code before touching "
        "the detectors; fault_hold() runs only in fault).  No value is written as one member "
        "and read as the other."),
    Deviation(
        "misra", "misra-c2012-20.10", "advisory", ("climbgen_config.h",),
        "CLIMBGEN_STATIC_ASSERT pastes the check's tag into the typedef name with ##, so that "
        "a failing check names itself in the compiler's message and every check has its own "
        "name."),
    Deviation(
        "misra", "misra-c2012-21.6", "required", ("ports/host/main.c",),
        "The host example prints its trace with printf: that output is the example (and the "
        "QEMU runs compare it byte for byte).  No firmware module uses `<stdio.h>`."),
    Deviation(
        "misra", "misra-c2012-21.8", "required", ("ports/cortex-m/startup.c",),
        "exit(main()) only in the QEMU semihosting build (CLIMBGEN_SEMIHOSTING), where it hands "
        "main's status to QEMU; on hardware the reset handler never calls exit."),
    Deviation(
        "cppcheck", "badBitmaskCheck", "style", ("ports/cortex-m/hal_stm32.c",),
        "The PLL register values are composed from their fields by one formula per family; for "
        "the chosen clocks one field is zero (PLLM - 1 on the G071, PLLP / 2 - 1 on the F411).  "
        "Keeping the field documents the register layout and keeps other clock choices right."),
    Deviation(
        "cppcheck", "unusedFunction", "style",
        ("climbgen.c", "encoder.c", "experiment.c",
         "ports/avr/examples/climbgen_controller/climbgen_controller.ino",
         "ports/avr/examples/climbgen_experiment/climbgen_experiment.ino",
         "ports/avr/examples/climbgen_move/climbgen_move.ino", "ports/avr/hal_avr.c",
         "ports/cortex-m/hal_stm32.c", "ports/cortex-m/startup.c", "ports/host/hal_host.c",
         "ports/host/host_batch.c"),
        "Public API that the example programs do not happen to call (the climbgen_*() getters "
        "and fault functions, enc_position, the ISR decoder used by ISR-mode ports, the "
        "experiment API, the host port's co-simulation and batch APIs called through ctypes, "
        "the ports' "
        "overrun, error and log counters); functions called from outside C: interrupt vectors "
        "(ISR(PCINT2_vect), ISR(TIMER2_COMPA_vect), ...), newlib's _init/_fini, and the Arduino "
        "core's setup()/loop()."),
)


def report_data(check: bool = False) -> dict[str, Any]:
    """``d["static_analysis"]``: the tools, the configurations and the deviation table of a
    tree without or (``check``) with the power-up check."""
    return {
        "tools": [
            "cppcheck --enable=all --error-exitcode=1 --suppress=missingIncludeSystem "
            "--addon=misra (MISRA C:2012, rule numbers only)",
            "gcc -fanalyzer (host), arm-none-eabi-gcc -fanalyzer (Cortex-M0+, M3, M4)",
            "clang --target=avr -mmcu=atmega328p on the AVR build (the warning set with "
            "-Werror; clang --analyze on its modules with `__AVR__` branches); avr-gcc at -O0, "
            "-O1, -O2, -O3, -Os and -Og (the inline assembly's operands allocated and assembled "
            "at every level)",
        ],
        "configurations": [
            "core + host port", "core + AVR port (the Arduino library's src/) + AVR main",
            "the same AVR build with avr-gcc's predefined macros (`__AVR__`, `__AVR_HAVE_MUL__`: "
            "the inline-assembly Horner; cppcheck)",
            "core + Cortex-M port, once per STM32 family", "QEMU semihosting build",
            "Arduino sketch (C++, cppcheck only)",
            "with the power-up check compiled in (fault_check = true): the host, AVR, "
            "AVR-as-avr-gcc-sees-it and Cortex-M0+ builds again",
        ],
        "analyzer_clean": not any(d.tool == "gcc-analyzer" for d in DEVIATIONS),
        "deviations": [
            {"rule": d.rule, "name": d.short, "tool": d.tool, "category": d.category,
             "files": list(d.files_for(check)), "justification": d.justification}
            for d in DEVIATIONS
        ],
    }
