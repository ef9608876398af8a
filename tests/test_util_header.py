"""climbgen_util.h, the generated C helpers every module shares: each helper against its
Python definition (floor division, arithmetic modulo 2^32 / 2^64) on the host, the ATmega328P
(16-bit int), the Cortex-M3 and the Cortex-M0+, for every shift count, once with the count a variable and once
a constant (the compilers take different paths through the same function after inlining)."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from climbgen.codegen import render

from conftest import need_target

MASK32 = (1 << 32) - 1
FNV_PRIME = 16777619
FNV_START = 2166136261


def _signed(v: int, bits: int) -> int:
    v &= (1 << bits) - 1
    return v - (1 << bits) if v >> (bits - 1) else v


def _samples() -> list[int]:
    """int32 values: the edges, 2^k and its neighbours, and seeded random ones."""
    xs = {0, 1, -1, 2**31 - 1, -2**31, -2**31 + 1}
    for k in range(31):
        xs.update({2**k, 2**k - 1, 2**k + 1, -2**k, -2**k - 1, -2**k + 1})
    rng = random.Random(17)
    xs.update(rng.randint(-2**31, 2**31 - 1) for _ in range(200))
    return sorted(x for x in xs if -2**31 <= x < 2**31)


def _mix(h: int, v: int) -> int:
    return ((h ^ (v & MASK32)) * FNV_PRIME) & MASK32


def _expected(xs: list[int]) -> int:
    h = FNV_START
    for x in xs:
        for n in range(32):
            h = _mix(h, x >> n)                                # asr32, variable n
        for n in range(32):
            h = _mix(h, x >> n)                                # asr32, constant n
        x16 = _signed(x, 16)
        for n in range(16):
            h = _mix(h, x16 >> n)                              # asr16
        h = _mix(h, _signed(x, 32))                            # to_int32
        h = _mix(h, _signed(x - 12345 * x, 32))                # wrapdiff
        for lim in (0, 1, 1000, 2**31 - 1):
            h = _mix(h, max(-lim, min(lim, x)))                 # clamp32
        w = ((x & MASK32) << 32) | ((x * 2654435761) & MASK32)
        h = _mix(h, w >> 63)                                   # to_int64: the sign, and
        h = _mix(h, 1)                                         # the value modulo 2^64
    return h


def _program(xs: list[int]) -> str:
    const = "".join(f"        h = mix(h, climbgen_asr32(x, {n}U));\n" for n in range(32))
    table = ",\n".join(f"    INT32_C({x})" if x != -2**31 else "    INT32_MIN" for x in xs)
    return f"""#include <stdio.h>
#include "climbgen_util.h"

static const int32_t xs[{len(xs)}] = {{
{table}
}};

static uint32_t mix(uint32_t h, int32_t v)
{{
    return (h ^ (uint32_t)v) * UINT32_C({FNV_PRIME});
}}

int main(void)
{{
    volatile uint8_t top = 32U;        /* keeps the loop's shift count a variable */
    uint32_t h = UINT32_C({FNV_START});
    uint16_t i;

    for (i = 0U; i < {len(xs)}U; i++) {{
        int32_t x = xs[i];
        uint32_t ux = (uint32_t)x;
        uint16_t lo = (uint16_t)(ux & 0xFFFFU);
        int16_t x16 = ((lo & 0x8000U) != 0U) ? (int16_t)(-(int16_t)(uint16_t)~lo - 1) : (int16_t)lo;
        uint64_t w = ((uint64_t)ux << 32) | (uint64_t)(ux * UINT32_C(2654435761));
        int64_t sw;
        uint8_t n;

        for (n = 0U; n < top; n++) {{
            h = mix(h, climbgen_asr32(x, n));
        }}
{const}        for (n = 0U; n < 16U; n++) {{
            h = mix(h, (int32_t)climbgen_asr16(x16, n));
        }}
        h = mix(h, climbgen_to_int32(ux));
        h = mix(h, climbgen_wrapdiff(ux, ux * UINT32_C(12345)));
        h = mix(h, climbgen_clamp32(x, 0));
        h = mix(h, climbgen_clamp32(x, 1));
        h = mix(h, climbgen_clamp32(x, 1000));
        h = mix(h, climbgen_clamp32(x, INT32_MAX));
        sw = climbgen_to_int64(w);
        h = mix(h, (sw < 0) ? 1 : 0);
        h = mix(h, ((uint64_t)sw == w) ? 1 : 0);
    }}
    (void)printf("H %08lx\\n", (unsigned long)h);
    return 0;
}}
"""


@pytest.mark.parametrize("target", [
    "host",
    pytest.param("avr", marks=pytest.mark.toolchain),
    pytest.param("m3", marks=pytest.mark.toolchain),
    pytest.param("m0plus", marks=pytest.mark.toolchain),
])
def test_helpers_match_their_definitions(target: str, paper_tree: Path, tmp_path: Path) -> None:
    from climbgen.sim.pil import targets

    t = targets.TARGETS["host"] if target == "host" else need_target(target)
    xs = _samples()
    src = tmp_path / "util_check.c"
    src.write_text(_program(xs))
    text = targets.run_c(t, [src], tmp_path / "work", include=[paper_tree])
    assert f"H {_expected(xs):08x}" in text.splitlines()


def test_every_module_uses_the_header(paper_data: dict) -> None:
    """The helpers exist once: no generated C file defines its own copy."""
    files = render.render(paper_data)
    assert "climbgen_util.h" in paper_data["firmware"]["core_headers"]
    for path, text in files.items():
        if path.endswith(".c") and path in paper_data["firmware"]["core_sources"]:
            assert "0x7FFFFFFF" not in text.replace("0x7FFFFFFFUL", ""), path
        if path in ("gpi_controller.c", "fault.c", "trajectory.c", "experiment.c", "encoder.c",
                    "climbgen.c"):
            assert '#include "climbgen_util.h"' in text, path
