"""Flash and RAM of the generated firmware, per module and per port (explicit step, not generation).

    climbgen sizes                  # generate the default firmware in a temp dir, measure
    climbgen sizes --tree firmware  # measure an existing generated tree
    climbgen sizes --tree DIR --write   # also write DIR/SIZES.md (a generated file)

Generation itself never runs a compiler (it must be fast, deterministic and toolchain-free), so the
numbers live here.  Per module: every core source compiled alone with the port's flags (``-Os``,
``-ffunction-sections``), sizes from ``avr-size`` / ``arm-none-eabi-size`` on the object.  Per port:
the linked example image of ``make avr cortex-m`` (two axes for the paper robot), including the
C runtime, vector table and libgcc.  flash = text + data, RAM = data + bss (static only: the
stack is not counted).  On AVR avr-gcc also copies ``const`` tables to RAM (.data), so they count
twice there (counted so per module too).  SIZES.md is removed again by the next ``climbgen --out`` into that tree (its
numbers would be stale).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from climbgen.codegen import output, render
from climbgen.sim.harness import build_arg

SIZES_FILE = "SIZES.md"


@dataclass(frozen=True)
class Toolchain:
    """One compiler configuration to measure modules with.

    ``rodata_in_ram``: the C runtime copies read-only data to RAM (avr-gcc without PROGMEM).
    """

    label: str
    cc: str
    size: str
    flags: tuple[str, ...]
    rodata_in_ram: bool = False


def toolchains(data: dict[str, Any]) -> list[Toolchain]:
    """The port CPUs, with the flags the generated Makefile uses."""
    avr = data["firmware"]["ports"]["avr"]
    out = [Toolchain(f"avr ({avr['mcu']})", "avr-gcc", "avr-size",
                     (f"-mmcu={avr['mcu']}", f"-DF_CPU={avr['f_cpu_hz']}UL", "-Os",
                      "-ffunction-sections", "-fdata-sections"), rodata_in_ram=True)]
    for t in data["firmware"]["ports"]["cortex_m"]["targets"]:
        out.append(Toolchain(f"{t['cpu']} ({t['name']})", "arm-none-eabi-gcc",
                             "arm-none-eabi-size",
                             (f"-mcpu={t['cpu']}", "-mthumb", "-Os", "-ffunction-sections",
                              "-fdata-sections")))
    return out


def size_of(size_tool: str, path: Path) -> tuple[int, int]:
    """(flash, RAM) bytes of an object or image: (text + data, data + bss)."""
    out = subprocess.run([size_tool, str(path)], capture_output=True, text=True, check=True)
    text, data, bss = (int(x) for x in out.stdout.splitlines()[1].split()[:3])
    return text + data, data + bss


def object_size(tc: Toolchain, path: Path) -> tuple[int, int]:
    """(flash, RAM) bytes of an object file, from its sections (``size -A``).

    .text* and .rodata* are flash, .data* flash and RAM, .bss* RAM; .rodata* is RAM too where
    the toolchain copies it there (AVR).
    """
    out = subprocess.run([tc.size, "-A", str(path)], capture_output=True, text=True, check=True)
    flash = ram = 0
    for line in out.stdout.splitlines():
        parts = line.split()
        if len(parts) != 3 or not parts[1].isdigit():
            continue
        name, n = parts[0], int(parts[1])
        if name.startswith(".text"):
            flash += n
        elif name.startswith(".rodata"):
            flash += n
            ram += n if tc.rodata_in_ram else 0
        elif name.startswith(".data"):
            flash += n
            ram += n
        elif name.startswith(".bss"):
            ram += n
    return flash, ram


def _check(cmd: list[str], cwd: Path | None = None) -> None:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")


def module_sizes(tree: Path, data: dict[str, Any], build: Path) -> dict[str, dict[str, list[int]]]:
    """{toolchain label: {source: [flash, RAM]}} for every core source."""
    warn = data["firmware"]["warn_flags"]
    result: dict[str, dict[str, list[int]]] = {}
    for tc in toolchains(data):
        if shutil.which(tc.cc) is None or shutil.which(tc.size) is None:
            continue
        row: dict[str, list[int]] = {}
        for src in data["firmware"]["core_sources"]:
            obj = build / "modules" / tc.label.split()[0] / (Path(src).stem + ".o")
            obj.parent.mkdir(parents=True, exist_ok=True)
            _check([tc.cc, *warn, *tc.flags, f"-I{tree}", "-c", str(tree / src), "-o", str(obj)])
            row[src] = list(object_size(tc, obj))
        result[tc.label] = row
    return result


def port_sizes(tree: Path, data: dict[str, Any], build: Path) -> dict[str, list[int]]:
    """{image: [flash, RAM]} of the linked example of every port whose toolchain is present."""
    result: dict[str, list[int]] = {}
    avr = data["firmware"]["ports"]["avr"]
    if avr.get("fits", True) and shutil.which("avr-gcc"):    # not generated beyond 2 axes
        _check(["make", "-s", "-C", str(tree), build_arg(tree, build), "avr"])
        result[f"avr: {avr['mcu']} (Arduino Uno)"] = list(
            size_of("avr-size", build / "avr" / "climbgen.elf"))
    if shutil.which("arm-none-eabi-gcc"):
        _check(["make", "-s", "-C", str(tree), build_arg(tree, build), "cortex-m"])
        for t in data["firmware"]["ports"]["cortex_m"]["targets"]:
            result[f"cortex-m: {t['name']} ({t['cpu']})"] = list(
                size_of("arm-none-eabi-size", build / "cortex-m" / t["name"] / "climbgen.elf"))
    return result


def measure(tree: Path) -> dict[str, Any]:
    """All sizes of a generated tree (which must contain every core source)."""
    data = json.loads((tree / "design.json").read_text(encoding="utf-8"))
    data.pop("_generated", None)
    missing = [s for s in data["firmware"]["core_sources"] if not (tree / s).is_file()]
    if missing:
        raise RuntimeError(f"{tree}: missing {', '.join(missing)} (generate with a climbgen "
                           "that has every module)")
    with tempfile.TemporaryDirectory(prefix="climbgen-sizes-") as tmp:
        build = Path(tmp)
        return {"data": data, "modules": module_sizes(tree, data, build),
                "ports": port_sizes(tree, data, build)}


def markdown(sizes: dict[str, Any], standalone: bool = True) -> str:
    """SIZES.md body: one table per module toolchain, one for the linked ports.

    ``standalone=False``: the same tables for REPORT.md (``climbgen --measure``), without
    SIZES.md's note that regenerating the tree removes it (REPORT.md says how it was made)."""
    data = sizes["data"]
    how = ("Measured by `climbgen sizes --tree <dir> --write`; regenerating the "
           "tree removes this file." if standalone else
           "Measured by `climbgen --measure` while generating these files.")
    lines = ["# Flash and RAM", "",
             f"climbgen {data['climbgen_version']}, axes: {', '.join(data['axis_order'])}.  "
             "flash = text + data, RAM = data + bss (static; the stack is not counted), bytes.",
             how, "", "## Per module (object files, -Os)", ""]
    labels = list(sizes["modules"])
    if labels:
        lines.append("| module | " + " | ".join(labels) + " |")
        lines.append("|---|" + "---|" * len(labels))
        for src in data["firmware"]["core_sources"]:
            cells = [f"{sizes['modules'][lb][src][0]} / {sizes['modules'][lb][src][1]}"
                     for lb in labels]
            lines.append(f"| {src} | " + " | ".join(cells) + " |")
        lines.append("")
        lines.append("Cells: flash / RAM.")
    else:
        lines.append("No cross toolchain found.")
    lines += ["", "## Per port (linked example image, whole firmware)", "",
              "| image | flash | RAM |", "|---|---|---|"]
    for name, (flash, ram) in sizes["ports"].items():
        lines.append(f"| {name} | {flash} | {ram} |")
    return "\n".join(lines) + "\n"


def write(tree: Path, sizes: dict[str, Any]) -> Path:
    """Write tree/SIZES.md with a climbgen banner (so --out treats it as generated)."""
    path = tree / SIZES_FILE
    output.write_files({path: render.with_banner(SIZES_FILE, "md", markdown(sizes),
                                                 sizes["data"])})
    return path
