"""L298N output (l298n.c): every Q14 command against the exact rational model
(codegen/models/l298n.py), many configurations.

The model rounds m (top - lo) / 2^14 as an exact rational (ties up, unbounded Python integers);
the C does it with one 32-bit multiply and shift.  All 32769 commands of the range [-16384, 16384], plus out-of-range values,
for each configuration; the library is built with UBSan.
"""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from climbgen.codegen import config, firmware_data, pipeline
from climbgen.codegen.models.l298n import ONE
from climbgen.codegen.models.l298n import output as model

import fwbuild
from fwbuild import L298nCfg, L298nOut


SHIM = r"""
#include "l298n.h"
/* Map every command in [first, first + n) (test only). */
void l298n_map_range(const l298n_cfg_t *cfg, int32_t first, uint32_t n, uint16_t *compare,
                     uint8_t *in1, uint8_t *in2, uint8_t *enable)
{
    uint32_t k;
    for (k = 0U; k < n; k++) {
        l298n_out_t out;
        l298n_map(cfg, (int16_t)(first + (int32_t)k), &out);
        compare[k] = out.compare; in1[k] = out.in1; in2[k] = out.in2; enable[k] = out.enable;
    }
}
"""


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    tree, _ = fwbuild.cached_tree(tmp_path_factory)
    lib = fwbuild.declare(fwbuild.shared_lib(tree, SHIM, name="libl298n.so",
                                             extra_flags=fwbuild.UBSAN))
    lib.l298n_map_range.restype = None
    return lib


def map_range(lib: ctypes.CDLL, cfg: L298nCfg, first: int, n: int) -> list[tuple[int, ...]]:
    arrays = [(ctypes.c_uint16 * n)(), (ctypes.c_uint8 * n)(), (ctypes.c_uint8 * n)(),
              (ctypes.c_uint8 * n)()]
    lib.l298n_map_range(ctypes.byref(cfg), ctypes.c_int32(first), ctypes.c_uint32(n), *arrays)
    return list(zip(*(np.ctypeslib.as_array(a).tolist() for a in arrays)))


CONFIGS = [(top, lo, zb, inv)
           for top in (15, 799, 1000, 65535)
           for lo in sorted({0, 1, top // 3, top - 1})
           for zb in (True, False)
           for inv in (False, True)]


@pytest.mark.parametrize("top,lo,zero_brake,invert", CONFIGS)
def test_every_command_matches_model(lib: ctypes.CDLL, top: int, lo: int, zero_brake: bool,
                                     invert: bool) -> None:
    cfg = L298nCfg(top, lo, int(zero_brake), int(invert))
    got = map_range(lib, cfg, -ONE, 2 * ONE + 1)
    want = [model(c, top, lo, zero_brake, invert) for c in range(-ONE, ONE + 1)]
    assert got == want


def test_out_of_range_commands_saturate(lib: ctypes.CDLL) -> None:
    cfg = L298nCfg(799, 0, 1, 0)
    low = map_range(lib, cfg, -32768, ONE)            # -32768 .. -16385
    high = map_range(lib, cfg, ONE + 1, 32767 - ONE)  # 16385 .. 32767
    assert set(low) == {(799, 0, 1, 1)}
    assert set(high) == {(799, 1, 0, 1)}


def test_min_compare_above_top_is_clamped(lib: ctypes.CDLL) -> None:
    """An impossible table entry (lo > top) still maps safely: every nonzero command is full."""
    got = map_range(lib, L298nCfg(799, 5000, 1, 0), -ONE, 2 * ONE + 1)
    assert {g[0] for i, g in enumerate(got) if i != ONE} == {799}


def test_shape_saturation_and_deadband(lib: ctypes.CDLL) -> None:
    top, lo = 799, 48
    got = map_range(lib, L298nCfg(top, lo, 0, 0), 0, ONE + 1)
    compares = [g[0] for g in got]
    assert compares[0] == 0 and got[0][3] == 0                    # coast at zero
    assert compares[1] == lo and compares[ONE] == top            # [min_duty, 1] * top
    assert all(b >= a for a, b in zip(compares[1:], compares[2:]))  # monotonic
    assert set(compares[1:]) == set(range(lo, top + 1))           # every step reachable
    plain = [g[0] for g in map_range(lib, L298nCfg(top, 0, 1, 0), 0, ONE + 1)]
    assert plain[ONE // 2] == round(top / 2 + 0.25)  # 399.5 rounds up to 400
    assert plain[10] == 0 and plain[11] == 1         # 10 * 799 / 2^14 < 0.5 <= 11 * 799 / 2^14


def test_brake(lib: ctypes.CDLL) -> None:
    out = L298nOut()
    lib.l298n_brake(ctypes.byref(L298nCfg(1234, 7, 0, 1)), ctypes.byref(out))
    assert (out.compare, out.in1, out.in2, out.enable) == (1234, 0, 0, 1)


def test_generated_table_follows_config(tmp_path_factory: pytest.TempPathFactory) -> None:
    data = fwbuild.robot(right={"invert_motor": True}, pwm_top=1000, zero_command="coast",
                         min_duty=0.06)
    tree, data = fwbuild.cached_tree(tmp_path_factory, "coast-deadband", data)
    lib = fwbuild.declare(fwbuild.shared_lib(tree, name="libcfg.so", extra_flags=fwbuild.UBSAN))
    cfg = fwbuild.table(lib, "l298n_cfg", L298nCfg, 2)
    assert [(c.pwm_top, c.min_compare, c.zero_brake, c.invert) for c in cfg] == [
        (1000, 60, 0, 0), (1000, 60, 0, 1)]
    assert data["firmware"]["min_compare"] == 60
    header = (tree / "l298n.h").read_text()
    assert "#define CLIMBGEN_L298N_MIN_COMPARE 60U" in header
    assert "#define CLIMBGEN_L298N_ZERO_BRAKE 0U" in header


@pytest.mark.parametrize("min_duty,top,want", [(0.0, 799, 0), (0.06, 799, 48), (0.5, 799, 400),
                                               (0.5, 65535, 32768), (0.001, 15, 0)])
def test_min_compare_rounding(min_duty: float, top: int, want: int) -> None:
    assert firmware_data.min_compare(min_duty, top) == want


@pytest.mark.parametrize("patch,tag", [
    ({"min_compare": 799}, "l298n_min_compare_below_top"),
    ({"pwm_top_macro": 70000}, "l298n_pwm_top_fits_uint16"),
])
def test_static_asserts_reject_impossible_tables(tmp_path_factory: pytest.TempPathFactory,
                                                 patch: dict, tag: str) -> None:
    """Render input that bypassed validation: l298n.c must not compile."""
    data = pipeline.build(config.paper_robot())
    if "min_compare" in patch:
        data["firmware"]["min_compare"] = patch["min_compare"]
    else:
        data["pwm_top"] = patch["pwm_top_macro"]
    tree = tmp_path_factory.mktemp("bad-l298n") / "fw"
    fwbuild.generate(tree, data)
    with pytest.raises(AssertionError) as err:
        fwbuild.run(["gcc", *fwbuild.WARN, "-fsyntax-only", f"-I{tree}", str(tree / "l298n.c")])
    assert tag in str(err.value)
