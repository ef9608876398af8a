"""The RAM budget of a whole ATmega328P image: static RAM, the deepest stack measured on simavr,
and what is left free (bytes).

The Arduino IDE reports only static RAM ("Global variables use N bytes"); the stack grows down
from RAMEND into the rest.  :func:`measure` runs the linked image (an Arduino sketch's ELF) on
libsimavr (support/simavr_stack.c) for ``seconds`` of simulated time at 16 MHz, with the
encoder inputs stepping through a quadrature sequence so the pin-change interrupt runs too, and
follows the stack pointer after every instruction, interrupt entries included.  The depth is a
measurement of the paths that ran, not a bound over all paths; :data:`HEADROOM_FACTOR` is the
margin the sketches keep for what did not run (tests/test_arduino.py).
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from climbgen.sim.pil import targets

#: ATmega328P SRAM, bytes (0x100 .. RAMEND = 0x8FF).
RAM_BYTES = 2048
#: the free RAM (RAM_BYTES - static) a sketch keeps: at least this many times its deepest
#: measured stack, so that paths the run did not take have as much again.
HEADROOM_FACTOR = 2
#: one encoder edge per this many cycles while measuring (4 000 edges/s at 16 MHz)
EDGE_CYCLES = 4000
_DATA_START = 0x100


class StackMeasureError(RuntimeError):
    """The image did not load or stopped before the end of the run."""


@dataclass(frozen=True)
class RamBudget:
    """Static RAM, the deepest measured stack and the rest of the 2 KiB, bytes."""

    static: int          # .data + .bss (+ .noinit): __heap_start - 0x100
    stack: int           # RAMEND - the lowest stack pointer of the run
    seconds: float       # simulated time the stack was measured over

    @property
    def free(self) -> int:
        """RAM that neither static data nor the measured stack used."""
        return RAM_BYTES - self.static - self.stack

    @property
    def headroom_ok(self) -> bool:
        """The free RAM beyond static data is at least HEADROOM_FACTOR x the measured stack."""
        return RAM_BYTES - self.static >= HEADROOM_FACTOR * self.stack

    def line(self) -> str:
        """One line for make arduino's output."""
        return (f"RAM budget: static {self.static} B + deepest stack {self.stack} B (measured on "
                f"simavr over {self.seconds:g} s) = {self.static + self.stack} B of {RAM_BYTES}, "
                f"{self.free} B free")


def available() -> bool:
    """libsimavr-dev and gcc are installed (the stack meter can be built)."""
    return (targets.SIMAVR_INCLUDE / "sim_avr.h").is_file() and shutil.which("gcc") is not None


def runner(work: Path) -> Path:
    """The libsimavr stack meter (support/simavr_stack.c), built once
    (:func:`climbgen.sim.pil.targets.cached_simavr_tool`)."""
    sup = targets.SUPPORT
    return targets.cached_simavr_tool("simavr_stack", [sup / "simavr_stack.c",
                                                       sup / "simavr_board.c"], work)


def measure(elf: Path, work: Path, seconds: float, a_mask: int, b_mask: int) -> RamBudget:
    """Run ``elf`` for ``seconds`` (simulated) with encoder A on the PORTD pins of ``a_mask``
    and B on those of ``b_mask``; its RAM budget."""
    exe = runner(work)
    cycles = int(round(seconds * targets.AVR_HZ))
    r = subprocess.run([str(exe), str(elf), str(cycles), f"{a_mask:x}", f"{b_mask:x}",
                        str(EDGE_CYCLES)], capture_output=True, text=True, timeout=600)
    fields = r.stdout.split()
    if r.returncode != 0 or len(fields) < 8 or fields[0] != "stack":
        raise StackMeasureError(f"{elf.name}: simavr_stack exit {r.returncode}: "
                                f"{(r.stdout + r.stderr).strip()[-500:]}")
    values = dict(zip(fields[0::2], fields[1::2]))
    static_end = int(values["static_end"])
    if static_end < _DATA_START:
        raise StackMeasureError(f"{elf.name}: no __heap_start/_end symbol")
    return RamBudget(static_end - _DATA_START, int(values["stack"]), seconds)
