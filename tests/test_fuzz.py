"""Sanitizers and fuzzing of the control tick: 10^6 checked ticks under UBSan + ASan, libFuzzer.

The C drivers live in sim/fuzz/ (see fz_check.h for the invariants checked on every tick);
``make fuzz`` runs the same programs for longer.  Here: one million random ticks of the paper's
robot through the host port and ``climbgen_tick()`` (fault detection on: faults latch, are
checked, and are cleared), 5 x 10^5 ticks of the same robot with fault detection off (so that the
randomized worst case runs long enough to push every state to its bound), 2 x 10^5 of a robot
that takes every other code path (inverted encoder and motor, coast, deadband, order-5 moves, no
feedforward, one axis), proof that the checker fails when a bound is tightened, and a short
libFuzzer run of each target.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

import fwbuild
from conftest import ROOT, need_libfuzzer, need_tool

from climbgen.sim.fuzz import build as fzbuild

pytestmark = [pytest.mark.toolchain, pytest.mark.slow]  # clang sanitizers and libFuzzer

MILLION = 1_000_000


def _random_run(data: dict[str, Any], tmp_path: Path, seed: int, ticks: int,
                bytes_runs: int) -> dict[str, Any]:
    """Generate ``data``'s tree, build the sanitized random driver, run ``ticks`` ticks with
    ``seed`` (exit 0 required) and return its parsed summary."""
    tree = tmp_path / "fw"
    fwbuild.generate(tree, data)
    exe = fzbuild.build_random(tree, tmp_path / "bin", debug=False)
    proc = fzbuild.run_random(exe, seed=seed, ticks=ticks, bytes_runs=bytes_runs, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return fzbuild.parse_random(proc.stdout)


@pytest.fixture(scope="module")
def paper(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], Path]:
    need_tool("gcc")
    tree, data = fwbuild.cached_tree(tmp_path_factory)
    exe = fzbuild.build_random(tree, tmp_path_factory.mktemp("fz-paper"), debug=False)
    return tree, data, exe


@pytest.fixture(scope="module")
def million(paper: tuple[Path, dict[str, Any], Path]) -> dict[str, Any]:
    _, _, exe = paper
    # Which fault kinds a random stream latches depends on the design's exact dynamics: with the
    # V_SHIFT = 8 plans, seed 1's reversed-encoder segments on the right axis all latch TRACKING
    # before RUNAWAY (seeds 2..5 see every kind on both axes), so the run uses seed 2.
    proc = fzbuild.run_random(exe, seed=2, ticks=MILLION, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = fzbuild.parse_random(proc.stdout)
    print(f"\nfz_random: {res['ticks']} ticks at {res['ticks_per_s']:.0f} ticks/s (UBSan+ASan)")
    return res


def test_million_ticks_under_sanitizers_stay_within_every_bound(
        million: dict[str, Any], paper: tuple[Path, dict[str, Any], Path]) -> None:
    _, data, _ = paper
    assert million["ticks"] == MILLION
    for name in data["axis_order"]:
        bounds = data["axes"][name]["bounds"]
        for sig, bound in bounds.items():
            peak, c_bound = million["peaks"][(name, sig)]
            assert c_bound == bound, f"CLIMBGEN_{name.upper()}_BOUND_{sig.upper()} != design.json"
            assert peak <= bound, (name, sig)


def test_random_ticks_exercise_saturation_moves_and_faults(
        million: dict[str, Any], paper: tuple[Path, dict[str, Any], Path]) -> None:
    """The run is not a gentle one: saturation, both clamps, moves with feedforward, and faults
    that latch (checked: each reaction's pins and limits) and are cleared again."""
    _, data, _ = paper
    for name in data["axis_order"]:
        b = data["axes"][name]["bounds"]
        peak = {sig: million["peaks"][(name, sig)][0] for sig in b}
        assert peak["u"] == b["u"] and peak["dy"] == b["dy"] and peak["e"] == b["e"]
        moves, with_ff = million["evaluated"][name]
        assert moves > 100_000 and with_ff > 100_000
        latched, in_fault, bits = million["faults"][name]
        assert latched > 100 and 0 < in_fault < 0.8 * MILLION
        # every detector trips but RUNAWAY: a reversed encoder contradicts the model
        # (PLAUSIBILITY) within a few ticks, long before the 0.2 s of RUNAWAY (see the test
        # below); HOLD_TIMEOUT needs a 30 s hold, longer than the driver keeps a fault
        # (test_faults.py checks it); WIRING needs the power-up check, off in this design
        # (test_tick.py checks it)
        every = sum(b["bit"] for b in data["faults"]["bits"]
                    if b["name"] not in ("HOLD_TIMEOUT", "RUNAWAY", "WIRING"))
        assert bits & every == every, f"fault bits seen {bits:#x}, not all of {every:#x}"
    assert million["traj_err_max"] < 1.0


def test_runaway_is_reached_without_the_plausibility_check(tmp_path: Path) -> None:
    """RUNAWAY is still reachable (and its reaction checked) where PLAUSIBILITY is off."""
    need_tool("gcc")
    data = fwbuild.robot(fault_model_time_s=0)
    res = _random_run(data, tmp_path, seed=1, ticks=200_000, bytes_runs=0)
    runaway = next(b["bit"] for b in data["faults"]["bits"] if b["name"] == "RUNAWAY")
    plausibility = next(b["bit"] for b in data["faults"]["bits"] if b["name"] == "PLAUSIBILITY")
    for name in data["axis_order"]:
        _, _, bits = res["faults"][name]
        assert bits & runaway and not bits & plausibility, (name, f"{bits:#x}")


def test_worst_case_corners_without_fault_detection(tmp_path: Path) -> None:
    """With the detectors off nothing interrupts the randomized worst case: every state comes
    within 1 % of its proven bound (and the checker sees none exceeded)."""
    need_tool("gcc")
    off = {"fault_stall_time_s": 0, "fault_runaway_time_s": 0, "fault_tracking_time_s": 0,
           "fault_jump_counts": 0, "fault_encoder_errors": 0, "fault_model_time_s": 0}
    data = fwbuild.robot(**off)
    res = _random_run(data, tmp_path, seed=1, ticks=500_000, bytes_runs=0)
    for name in data["axis_order"]:
        b = data["axes"][name]["bounds"]
        assert res["faults"][name][0] == 0
        for sig in ("acc1", "acc2", "y1", "y2", "u_minus_y1"):
            peak = res["peaks"][(name, sig)][0]
            assert 0.99 * b[sig] <= peak <= b[sig], (name, sig, peak, b[sig])


def test_other_code_paths_under_sanitizers(tmp_path: Path) -> None:
    need_tool("gcc")
    data = fwbuild.robot(axes={"wheel": {"A": 90.0, "B": 4.0, "counts_per_rev": 4096,
                                          "invert_encoder": True, "invert_motor": True,
                                          "pole": -30.0}},
                         zero_command="coast", min_duty=0.1, trajectory_order=5,
                         feedforward=False, queue_length=3, pwm_top=1023)
    res = _random_run(data, tmp_path, seed=7, ticks=200_000, bytes_runs=100)
    assert res["ticks"] == 200_000
    assert res["peaks"][("wheel", "u")][0] == 16384
    assert res["evaluated"]["wheel"][1] == 0          # feedforward off: theta_ref = theta*


def test_checker_fails_when_a_bound_is_tightened(paper: tuple[Path, dict[str, Any], Path]) -> None:
    """Shrink every bound to 99.9 %: the random run must hit one and abort, naming it."""
    _, _, exe = paper
    proc = fzbuild.run_random(exe, seed=1, ticks=200_000, bytes_runs=0, scale=0.999)
    assert proc.returncode != 0
    assert re.search(r"VIOLATION after \d+ ticks: axis \w+: \w+ = -?\d+ \(limit \d+\)",
                     proc.stderr), proc.stderr[-2000:]


def test_checker_knows_every_bounded_signal(paper_data: dict) -> None:
    text = (Path(fzbuild.FUZZ_DIR) / "fz_check.h").read_text()
    block = text[text.index("#define FZ_SIGNALS(X)"):text.index("enum {")]
    names = re.findall(r"X\(\w+, (\w+)\)", block)
    for ax in paper_data["axes"].values():
        assert names == sorted(ax["bounds"]), "fz_check.h FZ_SIGNALS != design.json bounds"


#: libFuzzer inputs per target (seed 1, from an empty corpus), as a count, so every run fuzzes
#: the same inputs however loaded the machine is.  tick: what 6 s of -max_total_time ran on the
#: 2-core CI machine (24307); its coverage still grows there (481 features at 6 000 runs, 483 at
#: 12 000, 594 at 24 500).  encoder: twice the count at which its coverage stops growing (51
#: features from 2 000 runs on, the same at 4 000, 12 000 and 24 500), where 12 000 runs cost
#: 6.4 s of CPU and 4 000 cost 0.9 s (the inputs grow longer as it runs)
FUZZ_RUNS = {"encoder": 4_000, "tick": 24_500}


@pytest.mark.parametrize("harness", sorted(fzbuild.HARNESSES))
def test_libfuzzer_target_runs_clean(harness: str, tmp_path: Path,
                                     tmp_path_factory: pytest.TempPathFactory) -> None:
    tree, _ = fwbuild.cached_tree(tmp_path_factory)
    exe = need_libfuzzer(tree, tmp_path / "bin", harness)
    status, err, stats = fzbuild.run_fuzzer(exe, tmp_path / "corpus", tmp_path,
                                            runs=FUZZ_RUNS[harness], seed=1, timeout=120)
    assert status == 0, err[-3000:]
    assert stats.get("runs", 0) >= FUZZ_RUNS[harness], err[-2000:]
    print(f"\nfuzz_{harness}: {stats}")


def test_fzbuild_axes_header(paper_data: dict) -> None:
    assert fzbuild.axes_header(paper_data).endswith(
        "#define FZ_AXES(X) X(LEFT, left) X(RIGHT, right)\n")


def test_make_fuzz_is_documented() -> None:
    make = (ROOT / "Makefile").read_text()
    assert re.search(r"^fuzz: setup\n\t\$\(VENV\)/bin/climbgen fuzz ", make, re.M)
    assert "-max_total_time" in Path(fzbuild.__file__).read_text()
    status, out, _ = fwbuild.climbgen("fuzz", "--help")
    assert status == 0 and "--time" in out and "--ticks" in out
