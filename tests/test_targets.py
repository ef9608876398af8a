"""The cross-run harness (sim/pil/targets.py): plain C programs built and run on every target,
their exit status, the AVR stop conditions, and the short error of a failed build."""

from __future__ import annotations

from pathlib import Path

import pytest

from conftest import need_target as need
from climbgen.sim.pil import targets

HELLO = r"""
#include <stdio.h>
#include <stdint.h>
int main(void)
{
    int16_t a = -7;
    uint16_t b = 65535U;
    printf("hello %d %u %ld\n", (int)a, (unsigned)b, (long)INT32_MIN);
    return 3;
}
"""

#: never exits: an empty line ends the "log", then it spins
LOG = r"""
#include <stdio.h>
int main(void)
{
    printf("a,1\n\n");
    for (;;) {
    }
}
"""


def source(tmp_path: Path, name: str, text: str) -> Path:
    src = tmp_path / name
    src.write_text(text)
    return src


@pytest.mark.parametrize("name", [pytest.param(n, marks=[] if n == "host" else
                                               [pytest.mark.toolchain, pytest.mark.slow])
                                  for n in targets.TARGETS])
def test_a_plain_program_prints_and_exits_on_every_target(tmp_path: Path, name: str) -> None:
    t = need(name)
    prog = targets.build_elf(t, [source(tmp_path, "hello.c", HELLO)], tmp_path / "b")
    res = targets.run_elf(t, prog.elf, tmp_path / "b")
    assert res.text == "hello -7 65535 -2147483648\n"
    assert res.status == 3
    assert (res.cycles > 0) == (t.runner == "simavr")


def test_run_c_fails_on_a_nonzero_exit(tmp_path: Path) -> None:
    t = need("host")
    with pytest.raises(targets.PilError, match="exited with status 3"):
        targets.run_c(t, [source(tmp_path, "hello.c", HELLO)], tmp_path / "b")


@pytest.mark.toolchain
@pytest.mark.slow
def test_avr_stops_at_a_blank_line_or_a_cycle_limit(tmp_path: Path) -> None:
    t = need("avr")
    prog = targets.build_elf(t, [source(tmp_path, "log.c", LOG)], tmp_path / "b")
    res = targets.run_elf(t, prog.elf, tmp_path / "b", until_blank_line=True,
                          max_cycles=10_000_000)
    assert (res.status, res.text) == (0, "a,1\n\n")
    assert 0 < res.cycles < 10_000_000
    res = targets.run_elf(t, prog.elf, tmp_path / "b", max_cycles=200_000)
    assert res.status == 124 and res.text == "a,1\n\n" and res.cycles >= 200_000


def test_a_failed_build_names_the_file_and_shows_only_the_first_errors(tmp_path: Path) -> None:
    t = need("host")
    bad = "\n".join(f"int f{i}(void) {{ return undeclared_{i}; }}" for i in range(40))
    with pytest.raises(targets.BuildError) as exc:
        targets.build_elf(t, [source(tmp_path, "bad.c", bad + "\n")], tmp_path / "b")
    lines = str(exc.value).splitlines()
    assert lines[0] == "host: compiling bad.c failed (exit 1):"
    assert "undeclared_0" in str(exc.value) and "undeclared_39" not in str(exc.value)
    assert len(lines) <= targets.ERROR_LINES + 2 and "more lines" in lines[-1]
