"""The power-up wiring check (docs/faults.md) in the co-simulation: the paper robot with
``fault_check = true`` (codegen/samples/power_up_check.toml) against the nonlinear plant.

Healthy wheels pass (on the vertical wall, upside down on it, with 1 kg of payload, on the
floor) and the paper's scenarios still run; a reversed encoder and a reversed motor are
reported (WIRING, REVERSED) before the wheel has turned 0.03 rad, and the other wheel carries
on.  The check runs in the co-simulation's 1 s pre-roll (power-up); its metrics come from there.
Bit-exactness of the C against the model is tests/test_tick.py's.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from climbgen.codegen import config
from climbgen.sim import cosim, scenarios

from conftest import ROOT

pytestmark = pytest.mark.slow      # closed-loop co-simulation runs (about 1 s of CPU each)

WIRING = 0x80
#: The largest true wheel travel before a REVERSED verdict (rad): the first push stops at 4
#: counts (0.021 rad) against it, plus the tick it takes to see it.
REVERSED_TRAVEL_RAD = 0.03


@pytest.fixture(scope="module")
def checked_spec() -> config.RobotSpec:
    return config.load(ROOT / "codegen" / "samples" / "power_up_check.toml")


@pytest.fixture(scope="module")
def run_checked(checked_spec: config.RobotSpec, build_cache: Path) -> Any:
    runs: dict[str, tuple[Any, dict]] = {}

    def run(sc: scenarios.Scenario) -> dict:
        if repr(sc) not in runs:
            runs[repr(sc)] = cosim.run(sc, checked_spec, build_cache)
        return runs[repr(sc)][1]
    return run


@pytest.mark.parametrize("name", ["check-encoder-reversed", "check-motor-reversed"])
def test_miswired_wheel_is_reported_before_it_moves(run_checked: Any, name: str) -> None:
    sc = scenarios.CHECK_BUILTIN[name]
    (fault,) = sc.faults
    m = run_checked(sc)
    bad, good = m[fault.axis], m["right" if fault.axis == "left" else "left"]
    assert bad["check"] == "reversed" and bad["fault_code"] == WIRING
    assert bad["check_s"] < 0.05 and bad["check_travel_rad"] < REVERSED_TRAVEL_RAD
    assert bad["fault_reaction"] == "brake"
    # the healthy wheel passes its check and makes the case-2 move as without a check
    assert good["check"] == "passed" and good["fault_code"] == 0
    assert good["max_abs_error_rad"] < 1.0 * 2 * 3.14159265 / 1200


@pytest.mark.parametrize("name", ["case2", "case3", "case1-step"])
def test_paper_scenarios_still_pass_with_the_check(run_checked: Any, paper_run: Any,
                                                   name: str) -> None:
    m = run_checked(scenarios.BUILTIN[name])
    _, off = paper_run(name)
    for axis in ("left", "right"):
        assert m[axis]["check"] == "passed" and m[axis]["fault_code"] == 0
        assert m[axis]["check_s"] < 0.1 and m[axis]["check_excursion_rad"] < 0.05
        assert off[axis]["check"] == "off" and off[axis]["check_s"] is None
        # the check ends 0.9 s before t = 0: the scenario's error stays within 10 % (plus a
        # tenth of a count) of the run without it
        assert m[axis]["max_abs_error_rad"] == pytest.approx(off[axis]["max_abs_error_rad"],
                                                             rel=0.1, abs=0.0005)


@pytest.mark.parametrize("setup", [scenarios.PlantSetup(heading_deg=180.0),
                                   scenarios.PlantSetup(payload_kg=1.0),
                                   scenarios.PlantSetup(inclination_deg=0.0)],
                         ids=["upside-down", "payload-1kg", "floor"])
def test_healthy_wheels_pass_and_miswired_ones_fail_anywhere(run_checked: Any,
                                                             setup: scenarios.PlantSetup) -> None:
    """Gravity helps the first push (upside down), needs most of its duty (1 kg of payload), or
    is absent (the floor): the healthy wheels pass, the miswired one is REVERSED."""
    base = replace(scenarios.BUILTIN["case2"], plant=setup)
    m = run_checked(base)
    assert [m[a]["check"] for a in ("left", "right")] == ["passed", "passed"]
    assert max(m[a]["check_excursion_rad"] for a in ("left", "right")) < 0.06
    bad = run_checked(replace(base, faults=(scenarios.Fault("wiring", "left", 0.0,
                                                            mode="motor_reversed"),)))
    assert bad["left"]["check"] == "reversed" and bad["left"]["fault_code"] == WIRING
    assert bad["left"]["check_travel_rad"] < REVERSED_TRAVEL_RAD
    assert bad["right"]["check"] == "passed"
