"""Every generated .c compiles with the strict flag set; every header stands alone."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from conftest import STRICT, need_tool

pytestmark = pytest.mark.toolchain  # cross compilers

EXTRA = ["-Wsign-conversion", "-Wdouble-promotion"]
TARGETS = {
    "gcc": ["gcc", "-O2"],
    "avr": ["avr-gcc", "-mmcu=atmega328p", "-Os"],
    "m0plus": ["arm-none-eabi-gcc", "-mcpu=cortex-m0plus", "-mthumb", "-Os"],
    "m3": ["arm-none-eabi-gcc", "-mcpu=cortex-m3", "-mthumb", "-Os"],
    "m4": ["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-Os"],
}


def _sources(tree: Path, suffix: str) -> list[Path]:
    return sorted(p for p in tree.glob(f"*{suffix}"))


@pytest.mark.parametrize("target", TARGETS)
def test_every_c_file_compiles_strictly(paper_tree: Path, tmp_path: Path, target: str) -> None:
    cmd = TARGETS[target]
    need_tool(cmd[0])
    for src in _sources(paper_tree, ".c"):
        r = subprocess.run([*cmd, *STRICT, *EXTRA, f"-I{paper_tree}", "-c", str(src), "-o",
                            str(tmp_path / (src.stem + ".o"))], capture_output=True, text=True)
        assert r.returncode == 0, f"{target} {src.name}:\n{r.stderr}"


@pytest.mark.parametrize("target", ["gcc", "avr"])
def test_every_header_compiles_alone(paper_tree: Path, tmp_path: Path, target: str) -> None:
    cmd = TARGETS[target]
    need_tool(cmd[0])
    for hdr in _sources(paper_tree, ".h"):
        tu = tmp_path / f"only_{hdr.stem}.c"
        tu.write_text(f'#include "{hdr.name}"\n')
        r = subprocess.run([*cmd, *STRICT, *EXTRA, f"-I{paper_tree}", "-c", str(tu), "-o",
                            str(tmp_path / "x.o")], capture_output=True, text=True)
        assert r.returncode == 0, f"{hdr.name}:\n{r.stderr}"
