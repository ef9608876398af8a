"""Build every generated C file for every available target with the strict warning set.

Usage: ``climbgen build-check FIRMWARE_DIR OBJ_DIR``.  Prints one line per target with the
object sizes; exits non-zero if anything fails to compile.  Targets whose compiler is missing
are reported and skipped (the test suite, under CI, requires them).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path
from climbgen.codegen.firmware_data import WARN_FLAGS  # noqa: E402

STRICT = list(WARN_FLAGS)   # the one warning set (codegen/firmware_data.py)
TARGETS: dict[str, tuple[list[str], str]] = {
    "host": (["gcc", "-O2"], "size"),
    "avr": (["avr-gcc", "-mmcu=atmega328p", "-Os"], "avr-size"),
    "cortex-m0plus": (["arm-none-eabi-gcc", "-mcpu=cortex-m0plus", "-mthumb", "-Os"],
                      "arm-none-eabi-size"),
    "cortex-m3": (["arm-none-eabi-gcc", "-mcpu=cortex-m3", "-mthumb", "-Os"],
                  "arm-none-eabi-size"),
    "cortex-m4": (["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-Os"],
                  "arm-none-eabi-size"),
}


def text_size(size_tool: str, obj: Path) -> tuple[int, int]:
    """(flash, ram) bytes of an object: text + data, data + bss."""
    out = subprocess.run([size_tool, str(obj)], capture_output=True, text=True, check=True)
    text, data, bss = (int(x) for x in out.stdout.splitlines()[1].split()[:3])
    return text + data, data + bss


def build(fw: Path, objdir: Path) -> int:
    """Compile all of fw/*.c for every target; return the number of failures."""
    sources = sorted(fw.glob("*.c"))
    failures = 0
    for name, (cc, size_tool) in TARGETS.items():
        if shutil.which(cc[0]) is None:
            print(f"{name:14s} skipped: {cc[0]} not installed")
            continue
        out = objdir / name
        out.mkdir(parents=True, exist_ok=True)
        sizes = []
        for src in sources:
            obj = out / (src.stem + ".o")
            r = subprocess.run([*cc, *STRICT, f"-I{fw}", "-c", str(src), "-o", str(obj)],
                               capture_output=True, text=True)
            if r.returncode != 0:
                failures += 1
                print(f"{name:14s} FAILED {src.name}\n{r.stderr}")
                continue
            flash, ram = text_size(size_tool, obj)
            sizes.append(f"{src.stem} {flash} B flash/{ram} B RAM")
        print(f"{name:14s} ok: " + ", ".join(sizes))
    return failures
