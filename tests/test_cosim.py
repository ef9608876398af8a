"""Co-simulation of the generated firmware against the nonlinear plant: the paper's experiments.

The thresholds are the issue's: case2 within 2 counts with feedforward; the step saturates but
never goes below -1 count nor overshoots by more than 2 counts; case3 ends within 1 count of 0;
|u| < 1 in case2 and case3.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from codegen import config
from sim import cosim, scenarios

from conftest import ROOT, CosimRun, run_cli

pytestmark = pytest.mark.slow  # closed-loop co-simulations

COUNT = 2 * math.pi / 1200


@pytest.fixture(scope="module")
def work(build_cache: Path) -> Path:
    return build_cache


@pytest.fixture(scope="module")
def results(cosim_run: CosimRun) -> dict[str, dict]:
    out = {}
    for name in scenarios.BUILTIN:
        _trace, m = cosim_run(scenarios.BUILTIN[name])
        out[name] = m
    _trace, out["case2-noff"] = cosim_run(scenarios.BUILTIN["case2"], feedforward=False)
    return out


@pytest.mark.parametrize("axis", ["left", "right"])
def test_case2_tracks_within_two_counts(results: dict, axis: str) -> None:
    m = results["case2"][axis]
    assert m["max_abs_error_rad"] <= 2 * COUNT, m
    assert m["max_abs_u"] < 1.0, m


@pytest.mark.parametrize("axis", ["left", "right"])
def test_case2_without_feedforward_lags_by_two_alpha_speed(results: dict, axis: str) -> None:
    alpha = 0.02
    peak_speed = 2.4609375 * (math.pi / 3) / 0.8      # max of s'(tau) for the 10th-order curve
    m = results["case2-noff"][axis]
    assert 0.6 * 2 * alpha * peak_speed < m["max_abs_error_rad"] < 1.4 * 2 * alpha * peak_speed
    assert m["max_abs_error_rad"] > 5 * results["case2"][axis]["max_abs_error_rad"]


@pytest.mark.parametrize("axis", ["left", "right"])
def test_case1_step_saturates_without_backlash(results: dict, axis: str) -> None:
    m = results["case1-step"][axis]
    assert m["max_abs_u"] == pytest.approx(1.0) and m["saturated_fraction"] > 0
    assert m["min_position_rad"] >= -1 * COUNT
    assert m["overshoot_rad"] <= 2 * COUNT


@pytest.mark.parametrize("axis", ["left", "right"])
def test_case3_returns_to_zero(results: dict, axis: str) -> None:
    m = results["case3"][axis]
    assert abs(m["final_error_rad"]) <= 1 * COUNT
    assert m["max_abs_u"] < 1.0


@pytest.mark.parametrize("axis", ["left", "right"])
def test_case3_command_noise_matches_the_analytic_figure(results: dict, paper_data: dict,
                                                         axis: str) -> None:
    """u_noise_rms of the co-simulation within 10 % of codegen.noise (measured: within 1 %)."""
    want = paper_data["axes"][axis]["u_noise"]["rms_hp_pwm"]
    assert results["case3"][axis]["u_noise_rms"] == pytest.approx(want, rel=0.10)


def test_case1_bezier_asks_the_left_motor_for_more_than_it_has(results: dict) -> None:
    m = results["case1-bezier"]
    # 0.3 s for pi/3 needs a peak speed of 8.6 rad/s and 90 rad/s^2: the left motor (A = 159,
    # B = 11) saturates part of the time and falls behind; the stronger right one keeps up.
    assert 0.0 < m["left"]["saturated_fraction"] < 0.5
    assert m["left"]["max_abs_error_rad"] > m["right"]["max_abs_error_rad"]
    assert m["right"]["max_abs_error_rad"] < 0.1        # the paper's "lower than 0.1 rad"
    assert abs(m["left"]["final_error_rad"]) <= COUNT


def test_scenario_file_and_cli(tmp_path: Path) -> None:
    f = tmp_path / "climb.toml"
    f.write_text('name = "climb"\nduration_s = 1.2\n[plant]\npayload_kg = 0.5\nheading_deg = 30\n'
                 '[[moves]]\ntarget_rad = 0.5\nduration_s = 0.6\ndwell_s = 0.1\n'
                 '[[moves]]\naxis = "left"\ntarget_rad = 0.0\nduration_s = 0.4\n')
    out = tmp_path / "out"
    r = run_cli("sim", "--scenario", str(f), "--out", str(out), cwd=ROOT)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["axes"]) == {"left", "right"}
    for key in ("max_abs_error_rad", "rms_error_rad", "final_error_rad", "max_abs_u",
                "saturated_fraction", "overshoot_rad", "min_position_rad"):
        assert key in m["axes"]["left"]
    assert (out / "climb.png").stat().st_size > 10000
    assert (out / "climb.csv").read_text().startswith("t_s,left_desired_rad")
    assert "climb" in r.stdout and "max|e|" in r.stdout


BAD_SCENARIOS = [
    ("duration_s = 0\n[[moves]]\ntarget_rad = 1\nduration_s = 1\n", "duration_s"),
    ("duration_s = 1\n", "moves"),
    ("duration_s = 1\n[[moves]]\ntarget_rad = 1\n", "moves[0].duration_s"),
    ("duration_s = 1\nspeed = 3\n[[moves]]\ntarget_rad = 1\nduration_s = 1\n", "speed"),
    ("duration_s = 1\n[plant]\ninclination_deg = 120\n[[moves]]\ntarget_rad = 1\n"
     "duration_s = 1\n", "plant.inclination_deg"),
    ("duration_s = 1\n[[moves]]\naxis = \"middle\"\ntarget_rad = 1\nduration_s = 1\n",
     "moves.axis"),
    ("duration_s = [\n", "malformed TOML"),
]


@pytest.mark.parametrize("text,needle", BAD_SCENARIOS)
def test_bad_scenarios(tmp_path: Path, text: str, needle: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    r = run_cli("sim", "--scenario", str(f), "--out", str(tmp_path / "out"), cwd=ROOT)
    assert r.returncode != 0 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


def test_unknown_scenario_name(tmp_path: Path) -> None:
    r = run_cli("sim", "--scenario", "case9", "--out", str(tmp_path / "o"), cwd=ROOT)
    assert r.returncode == 2 and "case9" in r.stderr and "built-in" in r.stderr


def test_isr_edges_and_hardware_counter_give_the_same_run(cosim_run: CosimRun) -> None:
    sc = scenarios.BUILTIN["case1-bezier"]
    a, _ = cosim_run(sc, encoder="counter")
    b, _ = cosim_run(sc, encoder="isr")
    for name in a.axes:
        assert a.axes[name].counts == b.axes[name].counts
        assert a.axes[name].u == b.axes[name].u


def test_plant_overrides_are_applied(work: Path, cosim_run: CosimRun) -> None:
    spec = config.paper_robot()
    base = scenarios.BUILTIN["case2"]
    heavy = scenarios.from_mapping(
        {"duration_s": 1.5, "plant": {"axes": {"left": {"A": 120.0, "B": 9.0,
                                                        "static_duty": 0.1}}},
         "moves": [{"target_rad": math.pi / 3, "duration_s": 0.8}]}, "test", "mismatch")
    _, m0 = cosim_run(base)
    _, m1 = cosim.run(heavy, spec, work)
    assert m1["right"] == m0["right"]                   # untouched axis, identical run
    assert m1["left"]["max_abs_u"] > m0["left"]["max_abs_u"]
    assert m1["left"]["max_abs_error_rad"] <= 3 * COUNT  # robust to a 25 % weaker motor
