"""Build the generated Arduino library's examples with the real Arduino build tool.

Usage: ``climbgen arduino-build LIBRARY_DIR [--work DIR] [--fqbn arduino:avr:uno]``.

LIBRARY_DIR is the Arduino library ``climbgen --arduino LIBRARY_DIR`` wrote (``make arduino``:
build/arduino/climbgen), or a generated firmware tree, whose library layout
(climbgen.codegen.arduino_library) is then written first.  It is copied into a scratch
``libraries/climbgen`` folder and every ``examples/<name>/<name>.ino`` is compiled by ``arduino-builder`` (Debian packages
arduino-builder and arduino-core-avr) exactly as the Arduino IDE 1.8 would: same core, same
recipes, same size report.  Debian's core 1.8.7 with avr-gcc 5.4 needs ``-DDECIMAL_DIG=17`` for
its WString.cpp; it is passed as ``compiler.cpp.extra_flags`` (the core is not patched).
A warning in the library's own sources or in a sketch fails the build (``-warnings all``;
the core's own warnings are ignored).  Prints, per sketch, the IDE's two size lines
("Sketch uses N bytes (P%) of program storage space ..." / "Global variables use ...").
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from climbgen.codegen import arduino_library, output

#: Where Debian installs the AVR core (hardware/arduino/avr) and the builder's own platform.txt.
HARDWARE_DIRS: tuple[str, ...] = ("/usr/share/arduino/hardware", "/usr/share/arduino-builder")
TOOLS_DIRS: tuple[str, ...] = ("/usr/share/arduino-builder",)
#: avr-gcc 5.4 does not define DECIMAL_DIG in C++ mode; Debian's core 1.8.7 uses it.
CPP_EXTRA_FLAGS = "-DDECIMAL_DIG=17"
DEFAULT_FQBN = "arduino:avr:uno"
LIBRARY_NAME = arduino_library.LIBRARY_NAME

_FLASH_RE = re.compile(r"Sketch uses (\d+) bytes \((\d+)%\) of program storage space\. "
                       r"Maximum is (\d+) bytes\.")
_RAM_RE = re.compile(r"Global variables use (\d+) bytes \((\d+)%\) of dynamic memory")


@dataclass(frozen=True)
class SketchSize:
    """The Arduino IDE's size report of one sketch (bytes)."""

    sketch: str
    flash: int
    flash_max: int
    ram: int
    lines: tuple[str, ...]   # the IDE's two size lines, verbatim


class ArduinoBuildError(RuntimeError):
    """arduino-builder failed, or warned about the library or a sketch."""


def builder() -> str | None:
    """Path of arduino-builder, or None when it (or the AVR core) is not installed."""
    exe = shutil.which("arduino-builder")
    core = Path(HARDWARE_DIRS[0]) / "arduino" / "avr" / "platform.txt"
    return exe if exe is not None and core.is_file() else None


def sketches(library: Path) -> list[Path]:
    """Every examples/<name>/<name>.ino of the library, sorted."""
    return sorted(p for p in (library / "examples").glob("*/*.ino") if p.stem == p.parent.name)


def parse_size(sketch: str, output: str) -> SketchSize:
    """The size lines of arduino-builder's output (the IDE prints the same two lines)."""
    flash = _FLASH_RE.search(output)
    ram = _RAM_RE.search(output)
    if flash is None or ram is None:
        raise ArduinoBuildError(f"{sketch}: arduino-builder printed no size report")
    lines = tuple(line.strip() for line in output.splitlines()
                  if line.startswith(("Sketch uses", "Global variables use")))
    return SketchSize(sketch, int(flash.group(1)), int(flash.group(3)), int(ram.group(1)), lines)


def _own_warnings(output: str, roots: tuple[Path, ...]) -> list[str]:
    """Compiler diagnostics that point into the library copy or the sketch build."""
    marks = tuple(str(r) for r in roots)
    return [line for line in output.splitlines()
            if ("warning:" in line or "error:" in line) and line.startswith(marks)]


def stage_library(source: Path, lib: Path) -> None:
    """Copy the library ``source`` (or the layout of a generated tree ``source``) to ``lib``,
    a scratch folder that is replaced."""
    if lib.exists():
        shutil.rmtree(lib)
    if (source / "library.properties").is_file():
        shutil.copytree(source, lib)
    elif (source / arduino_library.PORT_DIR / "library.properties").is_file():
        output.write_tree(lib, arduino_library.from_tree(source))
    else:
        raise ArduinoBuildError(f"{source}: no library.properties (not an Arduino library "
                                "written by climbgen --arduino, nor a generated tree)")


def build_library(source: Path, work: Path, fqbn: str = DEFAULT_FQBN,
                  exe: str = "arduino-builder") -> list[SketchSize]:
    """Compile every example of the library ``source`` with arduino-builder; the size of each.

    ``source``: a library written by ``climbgen --arduino`` or a generated tree (see the module
    doc).  ``work`` is a scratch directory (libraries/, one build directory per sketch, a core
    cache).
    """
    work = work.resolve()             # arduino-builder fails on a relative -build-path
    libs = work / "libraries"
    lib = libs / LIBRARY_NAME
    stage_library(source, lib)
    cache = work / "core-cache"
    cache.mkdir(parents=True, exist_ok=True)
    sizes = []
    for ino in sketches(lib):
        build = work / "build" / ino.stem
        if build.exists():
            shutil.rmtree(build)
        build.mkdir(parents=True)
        cmd = [exe, "-compile", *(a for h in HARDWARE_DIRS for a in ("-hardware", h)),
               *(a for t in TOOLS_DIRS for a in ("-tools", t)), "-libraries", str(libs),
               "-fqbn", fqbn, "-build-path", str(build), "-build-cache", str(cache),
               "-prefs", f"compiler.cpp.extra_flags={CPP_EXTRA_FLAGS}", "-warnings", "all",
               str(ino)]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        output = proc.stdout + proc.stderr
        if proc.returncode != 0:
            raise ArduinoBuildError(f"{ino.stem}: arduino-builder failed:\n{output[-4000:]}")
        own = _own_warnings(output, (lib, build))
        if own:
            raise ArduinoBuildError(f"{ino.stem}: warnings in climbgen code:\n" + "\n".join(own))
        sizes.append(parse_size(ino.stem, output))
    return sizes
