"""The whole AVR image on the emulated board (sim/emulate, docs/emulate.md).

The image is the one ``make avr`` builds (with the scenario table compiled in), run on libsimavr
against the C port of the co-simulation's plant.  Short slices here; the full case2 and case3
runs are ``make emulate``.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from claims import check, find, numbers, table_rows, text
from conftest import IN_CI
from climbgen.codegen import config
from climbgen.sim import cosim, scenarios
from climbgen.sim.emulate import build, run
from climbgen.sim.scenarios import Move, Scenario

pytestmark = [pytest.mark.toolchain, pytest.mark.slow]  # the whole AVR image on simavr

#: held still (the preroll), then a move to where it is
HOLD = Scenario("hold", "hold still, then a null move", 0.3, (Move(0.0, 0.3, 0.0),))
HALF_COUNT_RAD = 0.5 * 2 * math.pi / 1200


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    missing = build.missing_tools()
    if missing:
        if IN_CI:
            pytest.fail(f"{', '.join(missing)} required in CI")
        pytest.skip(f"{', '.join(missing)} not installed")
    return tmp_path_factory.mktemp("emulate")


def test_moves_table_rounds_like_the_cosimulation(paper_spec: config.RobotSpec) -> None:
    table = build.moves_table(scenarios.BUILTIN["case3"], paper_spec)
    # pi/3 rad = 200 counts at 1200 counts/rev, 0.8 s = 800 ticks, dwell 0.4 s = 400 ticks
    assert [r[1] for r in table[0]] == [200, 400, 600, 400, 200, 0]
    assert all(r[0] == 0 and r[2] == 800 and r[3] == 400 for r in table[0] + table[1])
    moved = Scenario("s", "", 2.0, (Move(1.0, 0.5, 0.0, axis="right", start_s=0.25),))
    assert build.moves_table(moved, paper_spec) == [[], [(250, 191, 500, 0)]]
    text = build.scenario_header(moved, paper_spec, 1000)
    assert "CLIMBGEN_SCENARIO_PREROLL_TICKS UINT32_C(1000)" in text
    assert "CLIMBGEN_SCENARIO_COUNT { 0U, 1U }" in text


def test_hold_agrees_with_the_cosimulation(work: Path, paper_spec: config.RobotSpec) -> None:
    """Holding against gravity: the emulated image's metrics within half a count of the host's,
    every sample present, the trace's counts those of the wheel angle."""
    res = run.run(HOLD, paper_spec, work)
    _, host = cosim.run(HOLD, paper_spec)   # the session's build cache
    assert res.evidence["complete"] and len(res.trace.t_s) == 300
    assert res.evidence["ticks"] >= 1300 and res.evidence["ticks_run"] >= 1300
    for name, m in host.items():
        e = res.metrics[name]
        assert abs(e["max_abs_error_rad"] - m["max_abs_error_rad"]) <= HALF_COUNT_RAD, name
        assert abs(e["final_error_rad"] - m["final_error_rad"]) <= HALF_COUNT_RAD, name
        # holding against gravity takes about the same command on the board and on the host
        assert abs(e["max_abs_u"] - m["max_abs_u"]) < 0.02, name
        a = res.trace.axes[name]
        start = a.angle_rad[0]
        assert abs(a.angle_rad[-1] - start) < 4 * HALF_COUNT_RAD


@pytest.mark.parametrize("name, slice_s", [
    pytest.param("case2", 1.0),         # real time since #10 (no per-move setup in the tick)
    # case3 starts a move while the other axis moves: the tick and the look-ahead of both axes
    # (about 5.4k + 2 x 4.7k cycles) leave no room for a preparation slice (up to 4.7k) in that
    # period; the main loop starts a slice only inside avr_port_service_window(), so no tick
    # starts late
    pytest.param("case3", 1.3),
])
def test_paper_cases_in_real_time_and_agree(work: Path, paper_spec: config.RobotSpec, name: str,
                                            slice_s: float, paper_run) -> None:
    sc = replace(scenarios.BUILTIN[name], duration_s=slice_s)
    res = run.run(sc, paper_spec, work)
    _, host = cosim.run(sc, paper_spec)     # the session's build cache
    assert res.evidence["tick_overruns"] == 0
    assert res.evidence["encoder_edges_lost"] == 0
    assert res.evidence["complete"]
    for axis, m in host.items():
        e = res.metrics[axis]
        assert abs(e["max_abs_error_rad"] - m["max_abs_error_rad"]) <= HALF_COUNT_RAD, axis
    if name == "case2":                 # the slice holds the whole move: README's numbers
        full = paper_run("case2")[1]
        assert all(host[a]["max_abs_error_rad"] == full[a]["max_abs_error_rad"] for a in host)
        stated = find(text("README.md"), r"Measured \(`make emulate`\): case2 max \|error\| "
                                         r"([0-9.]+) / ([0-9.]+) counts")
        bad = check("README", "emulated case2 max |error| (counts)", stated,
                    [res.metrics[a]["max_abs_error_rad"] / (2 * HALF_COUNT_RAD)
                     for a in ("left", "right")])
        (row,) = table_rows("docs/emulate.md", "case2")
        bad += check("docs/emulate.md", "case2 max |e| emulated, co-simulated (counts)",
                     numbers(row[1]) + numbers(row[2]),
                     [m[a]["max_abs_error_rad"] / (2 * HALF_COUNT_RAD)
                      for m in (res.metrics, full) for a in ("left", "right")])
        bad += check("docs/emulate.md", "case2 worst tick (cycles)", numbers(row[4])[:1],
                     [res.evidence["tick_cycles_max"]])
        assert not bad, "\n".join(bad)


def test_overrun_detected(work: Path, paper_spec: config.RobotSpec) -> None:
    """A design with ts = 0.1 ms: 1600 cycles per tick are far too few; the runner counts the
    late ticks, and the firmware's own counter agrees that ticks were skipped."""
    fast = config.override(paper_spec, ts=1e-4)
    res = run.run(HOLD, fast, work, duration_s=0.01, preroll_s=0.01)
    ev = res.evidence
    assert ev["tick_overruns"] > ev["ticks"] // 2
    assert ev["firmware_overruns"] > 0
    assert ev["tick_cycles_mean"] > 1600
    assert ev["ticks_run"] < ev["ticks"]


def test_too_fast_edges_counted(work: Path, paper_spec: config.RobotSpec) -> None:
    """40 extra counts on the left encoder: 250 us apart the PCINT ISR follows every one, 20
    cycles apart (faster than the ISR runs) most are lost, and the runner says so."""
    slow = run.run(HOLD, paper_spec, work, duration_s=0.02, preroll_s=0.05,
                   burst=run.Burst(axis=0, at_s=0.02, n=40, spacing_cycles=4000))
    fast = run.run(HOLD, paper_spec, work, duration_s=0.02, preroll_s=0.05,
                   burst=run.Burst(axis=0, at_s=0.02, n=40, spacing_cycles=20))
    assert slow.evidence["encoder_edges"] >= 40 and slow.evidence["encoder_edges_lost"] == 0
    assert fast.evidence["encoder_edges_lost"] >= 20


def test_the_scenario_table_drives_the_image(work: Path, paper_spec: config.RobotSpec) -> None:
    """The moves compiled into the image run: theta* reaches the right wheel's target (38
    counts) while the left wheel, with no move, holds."""
    nudge = Scenario("nudge", "0.2 rad on the right wheel in 0.05 s", 0.15,
                     (Move(0.2, 0.05, 0.0, axis="right"),))
    res = run.run(nudge, paper_spec, work, preroll_s=0.05)
    right, left = res.trace.axes["right"], res.trace.axes["left"]
    assert right.desired_q4[-1] == 16 * 38
    assert abs(right.angle_rad[-1] - 0.2) < 0.05
    assert left.desired_q4[-1] == left.desired_q4[0] and abs(left.angle_rad[-1]) < 0.02
