"""Proof on known truth: the firmware's own experiments, identified by the real CLI.

The generated firmware (``climbgen --out``, host port, ``make host``) runs its experiments
(experiment.c: the open-loop PWM ramp and the P-controlled steps) tick by tick against the
nonlinear plant of sim/plant.py, whose parameters the fit never sees: motor, gearbox, L298N
drop, Coulomb + Stribeck + static friction with stick-slip.  The bench is the paper's: the wheel
turns free, so gravity and the magnetic adhesion are off (sim/plant.py keeps the robot's share
of inertia in the wheel, see docs/identify.md).  Between firmware and plant: white torque noise
(0.002 PWM per tick), +-1 count encoder glitches (0.1 % of the ticks) and a random start inside
the first count; the PWM is quantized to 1/799 and the encoder to 1200 counts/rev by the
firmware and the plant themselves.

The CSV the firmware wrote through hal_log_write() goes through ``climbgen identify`` (the CLI
entry point, in process), which must recover A and B within 1 % and the static friction within
0.006 PWM (README.md's claim; measured: 0.88 % and 0.0048 PWM at most).  Then the round trip:
the identified robot.toml is generated (``climbgen --config``)
and co-simulated in the paper's case 2 against the plant with the *true* parameters
(``climbgen sim --plant``); it must track as well as the design from the true parameters
(max |error| <= 0.9 count, and within 0.035 count of it; measured 0.71 and 0.027).
docs/identify.md's tables of both must state what this measures.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any

import pytest

from claims import check, find, numbers, table_rows, text
import fwbuild
from climbgen import cli
from climbgen.sim import experiment, params
from climbgen.sim.harness import HostFirmware, build_host
from climbgen.sim.plant import Disturbances, Plant

pytestmark = pytest.mark.slow  # co-simulated experiments

COUNTS_PER_REV = 1200
NOISE = {"torque_noise": 0.002, "glitch_prob": 0.001}
#: name: (A rad/s^2 per PWM, B 1/s, static friction PWM, Coulomb friction PWM, noise seed)
SETS: dict[str, tuple[float, float, float, float, int]] = {
    "table1-left": (159.0, 11.0, 0.06, 0.0502, 11),        # Table 1, its friction
    "fast": (520.0, 24.0, 0.06, 0.0502, 12),                # 3.3 x A of Table 1
    "slow-sticky": (70.0, 5.0, 0.09, 0.075, 13),            # half A, half B, 1.5 x friction
    "damped": (300.0, 40.0, 0.03, 0.025, 14),               # overdamped P loop (zeta 1.2)
    "light-oscillatory": (600.0, 12.0, 0.02, 0.015, 15),    # zeta 0.25, friction 4 counts
}
#: Robots of the round trip: (left set, right set).
ROBOTS = {"table1-and-fast": ("table1-left", "fast"),
          "slow-and-light": ("slow-sticky", "light-oscillatory")}
A_B_TOL = 0.01
FRICTION_TOL = 0.006
ROUND_TRIP_COUNTS = 0.9
ROUND_TRIP_VS_TRUE_COUNTS = 0.035


def climbgen(*args: str) -> str:
    """``climbgen ARGS`` through the CLI entry point; returns stdout, fails on an error."""
    status, out, err = fwbuild.climbgen(*args)
    assert status == 0, f"climbgen {' '.join(args)}: exit {status}\n{err}"
    return out


@pytest.fixture(scope="module")
def firmware(tmp_path_factory: pytest.TempPathFactory) -> tuple[HostFirmware, dict[str, Any]]:
    """The default firmware (paper robot, default [experiment]) built with its Makefile."""
    root = tmp_path_factory.mktemp("idfw")
    climbgen("--pole", "-50", "--out", str(root / "firmware"))
    lib = build_host(root / "firmware", root / "build")
    data = json.loads((root / "firmware" / "design.json").read_text())
    return HostFirmware(lib), data


def _plant(name: str) -> Plant:
    a, b, fs, fc, _ = SETS[name]
    axis = params.for_reduced_model(a, b, static_duty=fs, coulomb_duty=fc)
    # the bench: wheel free, friction on, no gravity, no magnetic adhesion
    return Plant({"w": axis}, params.RobotParams(), ts=1e-3,
                 disturbances=Disturbances(friction=True, gravity=False, adhesion=False))


#: Where each set's identification goes: (robot.toml, axis); the round-trip robots share one.
ROLE = {name: (robot, axis) for robot, sets in ROBOTS.items()
        for axis, name in zip(("left", "right"), sets)}
_RESULTS: dict[str, dict[str, float]] = {}


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("identify-firmware")


def identified(firmware: tuple[HostFirmware, dict[str, Any]], name: str,
               work: Path) -> dict[str, float]:
    """Run both experiments on set ``name`` and identify them with the CLI (once per set);
    the result is written into the set's robot.toml (``ROLE``)."""
    if name in _RESULTS:
        return _RESULTS[name]
    fw, data = firmware
    seed = SETS[name][4]
    logs = {}
    for kind in ("ramp", "steps"):
        text = experiment.run(fw, _plant(name), "w", 0, kind,
                              experiment.BenchNoise(**NOISE, seed=seed + (kind == "steps")))
        logs[kind] = work / f"{name}-{kind}.csv"
        logs[kind].write_text(text)
    robot, axis_name = ROLE.get(name, (name, "left"))
    out = work / f"{robot}.toml"
    printed = climbgen("identify", str(logs["ramp"]), str(logs["steps"]), "--axis", axis_name,
                       "--kp", repr(data["experiment"]["p"]["kp"]),
                       "--counts-per-rev", str(COUNTS_PER_REV), "--out", str(out))
    table = tomllib.loads(out.read_text())["axes"][axis_name]
    f = {d: float(re.search(rf"static friction {d}\s+([0-9.]+)", printed).group(1))
         for d in ("fwd", "back")}
    _RESULTS[name] = {"A": table["A"], "B": table["B"], "fs_fwd": f["fwd"],
                      "fs_back": f["back"]}
    return _RESULTS[name]


@pytest.mark.parametrize("name", list(SETS))
def test_firmware_experiments_recover_the_plant(firmware, work: Path, name: str) -> None:
    a, b, fs, _, _ = SETS[name]
    r = identified(firmware, name, work)
    err_a, err_b = r["A"] / a - 1, r["B"] / b - 1
    print(f"\n{name}: A {r['A']:.4g} ({err_a:+.2%}), B {r['B']:.4g} ({err_b:+.2%}), static "
          f"friction {r['fs_fwd']:.4f}/{r['fs_back']:.4f} (true {fs:g})")
    assert abs(err_a) <= A_B_TOL, f"A = {r['A']} vs {a}"
    assert abs(err_b) <= A_B_TOL, f"B = {r['B']} vs {b}"
    for d in ("fs_fwd", "fs_back"):
        assert abs(r[d] - fs) <= FRICTION_TOL, f"{d} = {r[d]} vs {fs}"
    claim = find(text("README.md"), r"the logs gave A and B within ([0-9.]+) % and the static "
                                    r"friction within ([0-9.]+) PWM")
    assert [float(c) for c in claim] == [100 * A_B_TOL, FRICTION_TOL], claim
    (row,) = table_rows("docs/identify.md", name, columns=5)   # its row of the measured table
    bad = check("docs/identify.md", f"{name} A, B errors (%), static friction fwd / back",
                numbers(row[2]) + numbers(row[3]) + numbers(row[4]),
                [100 * err_a, 100 * err_b, r["fs_fwd"], r["fs_back"]])
    assert not bad, "\n".join(bad)


def _max_error_counts(metrics: Path) -> dict[str, float]:
    axes = json.loads(metrics.read_text())["scenarios"]["case2"]["axes"]
    return {n: m["max_abs_error_rad"] * COUNTS_PER_REV / (2 * math.pi) for n, m in axes.items()}


@pytest.mark.parametrize("robot", list(ROBOTS))
def test_round_trip_identify_generate_simulate(firmware, work: Path, tmp_path: Path,
                                              robot: str) -> None:
    """identify -> robot.toml -> climbgen --config -> climbgen sim case2 on the true plant."""
    left, right = ROBOTS[robot]
    for name in (left, right):
        identified(firmware, name, work)          # both axes into work/<robot>.toml
    ident = work / f"{robot}.toml"
    true = tmp_path / "true.toml"
    true.write_text("".join(f"[axes.{n}]\nA = {SETS[s][0]!r}\nB = {SETS[s][1]!r}\n"
                            f"counts_per_rev = {COUNTS_PER_REV}\n"
                            for n, s in (("left", left), ("right", right))))
    assert "wrote" in climbgen("--config", str(ident), "--out", str(tmp_path / "fw"))
    climbgen("--config", str(ident), "sim", "--scenario", "case2", "--plant", str(true),
             "--out", str(tmp_path / "ident"))
    climbgen("--config", str(true), "sim", "--scenario", "case2", "--out", str(tmp_path / "true"))
    got = _max_error_counts(tmp_path / "ident" / "metrics.json")
    ref = _max_error_counts(tmp_path / "true" / "metrics.json")
    plant = json.loads((tmp_path / "ident" / "metrics.json").read_text())["plant"]
    assert plant == {n: {"A": SETS[s][0], "B": SETS[s][1]}
                     for n, s in (("left", left), ("right", right))}
    print(f"\n{robot}: case2 max |error| identified {got}, true {ref} (counts)")
    for n in ("left", "right"):
        assert got[n] <= ROUND_TRIP_COUNTS and ref[n] <= ROUND_TRIP_COUNTS
        assert got[n] <= ref[n] + ROUND_TRIP_VS_TRUE_COUNTS, (n, got[n], ref[n])
    (within,) = find(text("README.md"), r"as well as the true one \(within ([0-9.]+) count\)")
    assert max(got[n] - ref[n] for n in got) <= float(within) + 0.005, (within, got, ref)
    (row,) = table_rows("docs/identify.md", f"{left} + {right}", columns=3)
    bad = check("docs/identify.md", f"round trip {robot}", numbers(row[1]) + numbers(row[2]),
                [got["left"], got["right"], ref["left"], ref["right"]])
    assert not bad, "\n".join(bad)


def test_sim_refuses_a_plant_with_other_axes(tmp_path: Path) -> None:
    plant = tmp_path / "plant.toml"
    plant.write_text("[axes.left]\nA = 159.0\nB = 11.0\ncounts_per_rev = 2400\n")
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        status = cli.main(["sim", "--scenario", "case2", "--plant", str(plant), "--out",
                           str(tmp_path / "out")])
    assert status == 2
    assert err.getvalue().startswith("climbgen: error: --plant") and "differ" in err.getvalue()
    assert not (tmp_path / "out").exists()
