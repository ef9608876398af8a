"""Flashed the way a user flashes: the emulated board starts from the Uno's bootloader and is
programmed over a pseudo-terminal with the generated Makefile's ``make flash-avr``.

The bootloader is optiboot from Debian's ``arduino-core-avr``.  The ``optiboot_atmega328.hex``
that package ships is 528 bytes long: it runs 16 bytes past the end of the 32 KB flash (its
512-byte boot section starts at 0x7E00) and cannot be programmed into an ATmega328P as it is.
:func:`optiboot` therefore uses the shipped hex when it fits and otherwise builds the shipped
``optiboot.c`` with the Uno's settings of its Makefile (16 MHz, 115200 baud, boot section at
0x7E00), without the LED flashes at start (``LED_START_FLASHES=0``), which makes it fit.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

from . import build

OPTIBOOT_DIR = Path("/usr/share/arduino/hardware/arduino/avr/bootloaders/optiboot")
FLASH_END = 0x8000            # ATmega328P: 32 KB
BOOT_START = 0x7E00
PTY_WAIT_S = 30.0
AVRDUDE_TIMEOUT_S = 300.0


def missing_tools() -> list[str]:
    """What flashing through the bootloader needs beyond the emulation itself."""
    need = [] if shutil.which("avrdude") else ["avrdude"]
    if not (OPTIBOOT_DIR / "optiboot.c").is_file():
        need.append("arduino-core-avr")
    return need


def _hex_end(path: Path) -> int:
    """One past the highest byte address of an Intel HEX file (types 00, 02, 04)."""
    base, end = 0, 0
    for line in path.read_text().split():
        n, addr, kind = int(line[1:3], 16), int(line[3:7], 16), int(line[7:9], 16)
        data = bytes.fromhex(line[9:9 + 2 * n])
        if kind == 0:
            end = max(end, base + addr + n)
        elif kind == 2:
            base = int.from_bytes(data, "big") << 4
        elif kind == 4:
            base = int.from_bytes(data, "big") << 16
    return end


def optiboot(work: Path) -> Path:
    """The Uno's optiboot as an Intel HEX that fits the boot section (see the module doc)."""
    shipped = OPTIBOOT_DIR / "optiboot_atmega328.hex"
    if shipped.is_file() and _hex_end(shipped) <= FLASH_END:
        return shipped
    out = work / "optiboot_atmega328.hex"
    if out.is_file():
        return out
    work.mkdir(parents=True, exist_ok=True)
    elf = work / "optiboot_atmega328.elf"
    build._run(["avr-gcc", "-Os", "-fno-inline-small-functions", "-fno-split-wide-types",
                "-mshort-calls", "-mmcu=atmega328p", "-DF_CPU=16000000L",
                "-DBAUD_RATE=115200", "-DLED_START_FLASHES=0",
                f"-Wl,--section-start=.text={BOOT_START:#x}",
                "-Wl,--section-start=.version=0x7ffe", "-Wl,--relax", "-Wl,--gc-sections",
                "-nostartfiles", "-nostdlib", f"-I{OPTIBOOT_DIR}", "-o", str(elf),
                str(OPTIBOOT_DIR / "optiboot.c")], "building optiboot")
    build._run(["avr-objcopy", "-O", "ihex", str(elf), str(out)], "avr-objcopy optiboot")
    if _hex_end(out) > FLASH_END:
        raise build.EmulateError(f"optiboot built from {OPTIBOOT_DIR} does not fit the boot "
                                 "section either")
    return out


def program(tree: Path, run_dir: Path, pty_file: Path, runner: subprocess.Popen) -> str:
    """Wait for the runner's pseudo-terminal, then ``make -C tree flash-avr AVR_PORT=<pty>``
    (the image of ``run_dir``'s scenario); returns avrdude's output.  Kills the runner and
    raises EmulateError when avrdude fails."""
    t0 = time.monotonic()
    while not pty_file.is_file():
        if runner.poll() is not None or time.monotonic() - t0 > PTY_WAIT_S:
            runner.kill()
            raise build.EmulateError("the emulated board did not open its pseudo-terminal")
        time.sleep(0.05)
    pty = pty_file.read_text().strip()
    cmd = ["make", "-s", "-C", str(tree), "flash-avr", *build.make_args(tree, run_dir / "build",
                                                                         run_dir),
           f"AVR_PORT={pty}"]
    log_path = run_dir / "avrdude.log"
    with open(log_path, "w", encoding="utf-8") as fh, \
            subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT,
                             start_new_session=True) as mk:
        # avrdude would wait forever on a board that has gone: watch both
        while mk.poll() is None:
            if runner.poll() is not None or time.monotonic() - t0 > AVRDUDE_TIMEOUT_S:
                os.killpg(mk.pid, signal.SIGTERM)
                mk.wait()
                runner.kill()
                raise build.EmulateError(f"make flash-avr AVR_PORT={pty}: the board stopped "
                                         "or the time ran out before avrdude finished")
            time.sleep(0.1)
    log = log_path.read_text(errors="replace")
    if mk.returncode != 0:
        runner.kill()
        raise build.EmulateError(f"make flash-avr AVR_PORT={pty} failed:\n{log[-3000:]}")
    return log
