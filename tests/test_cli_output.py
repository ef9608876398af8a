"""Output ergonomics: --json summaries (generate, sim, identify), -q/--quiet, -v, shell
completion of scenario names (_CLIMBGEN_COMPLETE), no progress bar when stderr is no terminal."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import IN_CI
from fwbuild import climbgen

SAMPLES = Path(__file__).resolve().parent.parent / "codegen" / "samples"


def test_generate_json_quiet_verbose(tmp_path: Path) -> None:
    status, out, _ = climbgen("--json", "--out", str(tmp_path / "fw"))
    assert status == 0
    summary = json.loads(out)
    assert sorted(summary["axes"]) == ["left", "right"] and summary["ports"]["avr"] is True
    assert "gpi_controller.c" in summary["files"] and summary["left_out"] == []
    assert climbgen("-q", "--out", str(tmp_path / "fw"))[1] == ""
    status, out, _ = climbgen("-v", "--out", str(tmp_path / "fw"))
    assert status == 0 and str(tmp_path / "fw" / "gpi_controller.c") in out


def test_sim_json_and_quiet(tmp_path: Path) -> None:
    status, out, err = climbgen("sim", "--scenario", "case1-bezier", "--out", str(tmp_path),
                                "--json")
    assert status == 0, err
    assert err == ""                                    # no progress bar: not a terminal
    result = json.loads(out)["scenarios"]["case1-bezier"]
    assert sorted(result["metrics"]) == ["left", "right"] and result["feedforward"] is True
    assert 0 < result["metrics"]["left"]["max_abs_error_counts"] < 100
    assert climbgen("-q", "sim", "--scenario", "case1-bezier", "--out", str(tmp_path))[1] == ""


@pytest.mark.slow  # a fit (make test runs it; make test-fast does not)
def test_identify_json(tmp_path: Path) -> None:
    status, out, err = climbgen("identify", str(SAMPLES / "ramp.csv"), str(SAMPLES / "steps.csv"),
                                "--axis", "left", "--json")
    assert status == 0, err
    fit = json.loads(out)["fit"]
    assert fit["A"] == pytest.approx(190.0, rel=0.01) and fit["ci"]["A"] > 0


def test_shell_completion_offers_scenario_names() -> None:
    # the console script installed beside this interpreter (make setup), else one on PATH
    beside = Path(sys.executable).parent / "climbgen"
    exe = str(beside) if beside.is_file() else shutil.which("climbgen")
    if exe is None:
        if IN_CI:
            pytest.fail("climbgen is not installed beside the interpreter nor on PATH")
        pytest.skip("climbgen is not installed on PATH (make setup)")
    env = {**os.environ, "_CLIMBGEN_COMPLETE": "bash_complete",
           "COMP_WORDS": "climbgen sim --scenario fault-enc", "COMP_CWORD": "3"}
    out = subprocess.run([exe], env=env, capture_output=True, text=True, timeout=60).stdout
    names = [line.split(",", 1)[1] for line in out.splitlines()]
    assert names == ["fault-encoder-lost", "fault-encoder-jump", "fault-encoder-reversed",
                     "fault-encoder-shorted"]
    env["COMP_WORDS"] = "climbgen sim --scenario my_scen"
    out = subprocess.run([exe], env=env, capture_output=True, text=True, timeout=60).stdout
    assert out.splitlines() == ["file,my_scen"]         # not a built-in: complete a file name


@pytest.mark.parametrize("port,needle", [("avr", "--port = 'avr': drives at most 2 axes"),
                                         ("stm32f103", "--port = 'stm32f103': drives at most 3"),
                                         ("cortex-m", None), ("stm32f411", None)])
def test_port_option_refuses_a_port_that_cannot_drive_the_robot(tmp_path: Path, port: str,
                                                                needle: str | None) -> None:
    out = tmp_path / "fw"
    status, _, err = climbgen("--config", str(SAMPLES / "four_wheels.toml"), "--port", port,
                              "--out", str(out))
    if needle is None:
        assert status == 0 and (out / "ports" / "cortex-m" / "hal_stm32.c").is_file(), err
    else:
        assert status == 2 and needle in err and "the robot has 4" in err, err
        assert not out.exists()
