"""Co-simulation of the generated firmware against the nonlinear plant: the paper's experiments.

The limits sit 20-30 % above what the paper robot's design measures (the co-simulation is
deterministic; the measured values are in the comments and in README.md, whose table
tests/test_claims.py checks to the stated digits), so a change that makes the controller
measurably worse fails here: e.g. b2 = 4p^2 instead of 5p^2 in the derivation raises case2 from
0.68 to 1.83 counts.  Behavioural claims are exact: the step never goes below its start nor
overshoots, the no-feedforward lag is 2*alpha*speed within the speed's range on the curve.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from climbgen.codegen import config
from climbgen.sim import cosim, scenarios

from conftest import ROOT, CosimRun, run_cli

pytestmark = pytest.mark.slow  # closed-loop co-simulations

COUNT = 2 * math.pi / 1200


@pytest.fixture(scope="module")
def work(build_cache: Path) -> Path:
    return build_cache


@pytest.fixture(scope="module")
def results(paper_run) -> dict[str, dict]:
    out = {name: paper_run(name)[1] for name in scenarios.BUILTIN}
    out["case2-noff"] = paper_run("case2", feedforward=False)[1]
    return out


#: Limits per axis (left, right), about 1.25 x the measured value in the comment.
CASE2_ERROR_COUNTS = {"left": 0.85, "right": 0.9}        # measured 0.678 / 0.728
CASE2_U = {"left": 0.95, "right": 0.75}                  # 0.788 / 0.623
CASE3_FINAL_COUNTS = 0.45                                # |final| 0.328 / 0.359
CASE3_U = {"left": 0.95, "right": 0.75}                  # 0.796 / 0.627
STEP_SATURATED = {"left": (0.12, 0.17), "right": (0.08, 0.12)}   # 0.145 / 0.101
BEZIER_LEFT_ERROR_COUNTS = (26.0, 38.0)                  # 31.95: saturated 13 %, falls behind
BEZIER_RIGHT_ERROR_COUNTS = 2.1                          # 1.71 (the paper's 0.1 rad is 19)
BEZIER_LEFT_SATURATED = (0.10, 0.16)                     # 0.130
BEZIER_FINAL_COUNTS = 0.45                               # 0.341 / 0.264


@pytest.mark.parametrize("axis", ["left", "right"])
def test_case2_tracks_within_a_count(results: dict, axis: str) -> None:
    m = results["case2"][axis]
    assert m["max_abs_error_rad"] <= CASE2_ERROR_COUNTS[axis] * COUNT, m
    assert m["max_abs_u"] < CASE2_U[axis] and m["saturated_fraction"] == 0, m


@pytest.mark.parametrize("axis", ["left", "right"])
def test_case2_without_feedforward_lags_by_two_alpha_speed(results: dict, axis: str) -> None:
    """The lag 2*alpha*theta*' lies between its value at mid-move (2.4609 D/T) and at the
    speed peak (2.6018 D/T at tau = 4/9), 3 % either way (measured: 1.2 % above mid-move)."""
    alpha, speed = 0.02, (math.pi / 3) / 0.8
    m = results["case2-noff"][axis]
    lag = m["max_abs_error_rad"]
    assert 0.97 * 2 * alpha * 2.4609375 * speed < lag < 1.03 * 2 * alpha * 2.6018 * speed, lag
    assert lag > 30 * results["case2"][axis]["max_abs_error_rad"]     # 36 x (left), 34 x


@pytest.mark.parametrize("axis", ["left", "right"])
def test_case1_step_saturates_without_backlash(results: dict, axis: str) -> None:
    m = results["case1-step"][axis]
    lo, hi = STEP_SATURATED[axis]
    assert m["max_abs_u"] == pytest.approx(1.0) and lo < m["saturated_fraction"] < hi, m
    assert m["min_position_rad"] >= 0.0                 # never below its start
    # and no overshoot an encoder could see: below 0.01 count (the right axis' V_SHIFT = 8 plan
    # of issue #10 overshoots the continuous angle by 0.009 count; the earlier plan by 0)
    assert m["overshoot_rad"] < 0.01 * COUNT


@pytest.mark.parametrize("axis", ["left", "right"])
def test_case3_returns_to_zero(results: dict, axis: str) -> None:
    m = results["case3"][axis]
    assert abs(m["final_error_rad"]) <= CASE3_FINAL_COUNTS * COUNT, m
    assert m["max_abs_u"] < CASE3_U[axis], m


@pytest.mark.parametrize("axis", ["left", "right"])
def test_case3_command_noise_matches_the_analytic_figure(results: dict, paper_data: dict,
                                                         axis: str) -> None:
    """u_noise_rms of the co-simulation within 2 % of climbgen.codegen.noise (measured: 0.7 %, 0.4
    %)."""
    want = paper_data["axes"][axis]["u_noise"]["rms_hp_pwm"]
    assert results["case3"][axis]["u_noise_rms"] == pytest.approx(want, rel=0.02)


def test_case1_bezier_asks_the_left_motor_for_more_than_it_has(results: dict) -> None:
    m = results["case1-bezier"]
    # 0.3 s for pi/3 needs a peak speed of 8.6 rad/s and 90 rad/s^2: the left motor (A = 159,
    # B = 11) saturates part of the time and falls behind; the stronger right one keeps up.
    lo, hi = BEZIER_LEFT_SATURATED
    assert lo < m["left"]["saturated_fraction"] < hi
    lo, hi = BEZIER_LEFT_ERROR_COUNTS
    assert lo * COUNT < m["left"]["max_abs_error_rad"] < hi * COUNT
    assert m["right"]["max_abs_error_rad"] < BEZIER_RIGHT_ERROR_COUNTS * COUNT
    for axis in ("left", "right"):
        assert abs(m[axis]["final_error_rad"]) <= BEZIER_FINAL_COUNTS * COUNT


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
    assert m1["left"]["max_abs_error_rad"] <= 2.1 * COUNT  # 1.71: robust to a 25 % weaker motor
