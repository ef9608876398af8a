"""The shipped four-wheel robot (codegen/samples/four_wheels.toml): generated with the ports
that can drive it, and co-simulated on the paper's case 2 with every wheel on its track."""

from __future__ import annotations

import json
from pathlib import Path

from claims import check, find, text
from fwbuild import climbgen

ROBOT = Path(__file__).resolve().parent.parent / "codegen" / "samples" / "four_wheels.toml"
WHEELS = ["front_left", "front_right", "rear_left", "rear_right"]


def test_four_wheel_robot_generates_and_cosimulates(tmp_path: Path) -> None:
    status, _, err = climbgen("--config", str(ROBOT), "--out", str(tmp_path / "fw"))
    assert status == 0, err
    assert err.count("climbgen: warning: port ") == 3            # avr, stm32g071, stm32f103
    design = json.loads((tmp_path / "fw" / "design.json").read_text())
    assert design["axis_order"] == WHEELS
    assert [t["name"] for t in design["firmware"]["ports"]["cortex_m"]["targets"]] == \
        ["stm32f411"]
    status, out, err = climbgen("sim", "--config", str(ROBOT), "--scenario", "case2", "--out",
                                str(tmp_path / "sim"))
    assert status == 0, err
    metrics = json.loads((tmp_path / "sim" / "metrics.json").read_text())
    assert sorted(metrics["axes"]) == WHEELS
    for name, m in metrics["axes"].items():
        assert m["max_abs_error_counts"] < 1.0 and m["fault_code"] == 0, (name, m)
    worst = max(m["max_abs_error_counts"] for m in metrics["axes"].values())
    stated = find(text("README.md"), r"\(case 2: every wheel within ([0-9.]+) count of its track")
    assert not check("README", "four wheels, case 2", stated, [worst]), worst
