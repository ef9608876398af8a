"""The sanitizer and fuzz drivers of sim/fuzz on a tree with the power-up wiring check
(``fault_check = true``): the bounded slice of what ``make fuzz`` runs on ``firmware-check``.

fz_random's power-up segments (compiled in with CLIMBGEN_FAULT_CHECK) re-init the robot and
run every axis' check with a healthy, reversed, blocked, pulled or noisy wheel; fz_check.h
checks each of the check's ticks (its push on the bridge, the waiting trajectory, the restart
of the controller when it passes, the verdict of a WIRING or ABORTED fault) besides every
invariant of the default tree (tests/test_fuzz.py).  Here: 3 x 10^5 ticks under UBSan + ASan
that end checks with every verdict, a short libFuzzer run of the tick harness, and proof that
the checker fails when the check's push is wrong.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import pytest

import fwbuild
from climbgen.codegen import config
from climbgen.sim.fuzz import build as fzbuild
from conftest import need_libfuzzer, need_tool

pytestmark = [pytest.mark.toolchain, pytest.mark.slow]  # clang sanitizers and libFuzzer

TICKS = 300_000
#: climbgen_check_t values (fault.h) that end a check
VERDICTS = {"passed": 2, "reversed": 3, "no_motion": 4, "undecided": 5, "aborted": 6}


@pytest.fixture(scope="module")
def checked(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    data = fwbuild.design(config.paper_robot(fault_check=True))
    assert data["faults"]["check_any"]
    return fwbuild.cached_tree(tmp_path_factory, "fault-check", data)


def test_power_up_checks_under_sanitizers(checked: tuple[Path, dict[str, Any]],
                                          tmp_path: Path) -> None:
    need_tool("gcc")
    tree, data = checked
    exe = fzbuild.build_random(tree, tmp_path / "bin", debug=False)
    proc = fzbuild.run_random(exe, seed=1, ticks=TICKS, bytes_runs=100, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = fzbuild.parse_random(proc.stdout)
    assert res["ticks"] == TICKS
    wiring = next(b["bit"] for b in data["faults"]["bits"] if b["name"] == "WIRING")
    for name in data["axis_order"]:
        pushing, verdicts = res["check"][name]
        assert pushing > 1000, name
        for verdict, code in VERDICTS.items():
            assert verdicts & (1 << code), f"{name}: no check ended {verdict} ({verdicts:#x})"
        assert res["faults"][name][2] & wiring, name
        for sig, bound in data["axes"][name]["bounds"].items():
            assert res["peaks"][(name, sig)][0] <= bound, (name, sig)
    print(f"\nfz_random (power-up check): {res['ticks_per_s']:.0f} ticks/s, {res['check']}")


def test_checker_fails_on_a_wrong_push(checked: tuple[Path, dict[str, Any]],
                                       tmp_path: Path) -> None:
    """A check whose push is half the configured duty must be caught, naming it."""
    need_tool("gcc")
    src, _ = checked
    tree = tmp_path / "fw"
    shutil.copytree(src, tree)
    c = tree / "climbgen.c"
    right = "ax->cmd_q14 = fault_check_cmd(axis, &ck);"
    assert right in c.read_text()
    c.write_text(c.read_text().replace(
        right, "ax->cmd_q14 = (int16_t)(fault_check_cmd(axis, &ck) / 2);"))
    exe = fzbuild.build_random(tree, tmp_path / "bin", debug=False)
    proc = fzbuild.run_random(exe, seed=1, ticks=20_000, bytes_runs=0, timeout=120)
    assert proc.returncode != 0
    assert "command of the power-up check's push" in proc.stderr, proc.stderr[-2000:]


def test_libfuzzer_tick_with_the_check(checked: tuple[Path, dict[str, Any]],
                                       tmp_path: Path) -> None:
    tree, _ = checked
    exe = need_libfuzzer(tree, tmp_path / "bin", "tick")
    # what 4 s of -max_total_time ran on the 2-core CI machine (22122), as a count (seed 1)
    status, err, stats = fzbuild.run_fuzzer(exe, tmp_path / "corpus", tmp_path, runs=22_500,
                                            seed=1, timeout=120)
    assert status == 0 and stats.get("runs", 0) >= 22_500, err[-3000:]
    print(f"\nfuzz_tick (power-up check): {stats}")
