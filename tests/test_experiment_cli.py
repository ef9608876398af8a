"""``climbgen experiment`` and the README's identification example, end to end.

The five commands of the README block marked ``identification-example`` run as written (in a
scratch directory, with the repository's codegen/samples): experiment ramp, experiment steps,
identify, generate, sim.  The shipped sample logs identify the sample's true wheel, and bad
input is one line with exit 2 and nothing written.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import tomllib
from pathlib import Path

import pytest

from claims import check, find, text
from fwbuild import climbgen

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "codegen" / "samples"
TRUE = tomllib.loads((SAMPLES / "true_robot.toml").read_text())["axes"]["left"]


def readme_example() -> list[list[str]]:
    """The commands of the README's identification example (codegen/samples made absolute)."""
    text = (ROOT / "README.md").read_text()
    block = text.split("<!-- identification-example", 1)[1].split("```sh\n", 1)[1]
    block = block.split("```", 1)[0]
    # split first, then point the sample paths at the checkout (which may contain spaces)
    cmds = [[str(SAMPLES / w.removeprefix("codegen/samples/"))
             if w.startswith("codegen/samples/") else w for w in shlex.split(line)]
            for line in block.splitlines() if line.strip()]
    assert all(c[0] == "climbgen" for c in cmds)
    return [c[1:] for c in cmds]


@pytest.mark.slow  # experiment co-simulations and a fit (make test runs it; make test-fast does not)
def test_readme_identification_example_runs(tmp_path: Path) -> None:
    cmds = readme_example()
    assert len(cmds) == 5
    cwd = os.getcwd()
    os.chdir(tmp_path)
    printed = {}
    try:
        for args in cmds:
            status, out, err = climbgen(*args)
            assert status == 0, f"climbgen {' '.join(args)}: {err}"
            printed[args[0]] = out
    finally:
        os.chdir(cwd)
    ramp = (tmp_path / "ramp.csv").read_bytes()
    assert ramp.startswith(b"t,ref,pos,u\n") and ramp.endswith(b"\n\n")   # the UART's framing
    robot = tomllib.loads((tmp_path / "robot.toml").read_text())["axes"]["left"]
    assert robot["A"] == pytest.approx(TRUE["A"], rel=0.01)
    assert robot["B"] == pytest.approx(TRUE["B"], rel=0.01)
    assert (tmp_path / "fw" / "gpi_controller.c").is_file()
    # what the README says this run found, to the digits it states
    fit = {name: re.search(rf"^\s*{name}\s+([0-9.]+)\s+\+- ([0-9.]+)", printed["identify"],
                           re.M).groups() for name in ("A", "B")}
    case2 = json.loads((tmp_path / "sim" / "metrics.json").read_text())["scenarios"]["case2"]
    worst = max(m["max_abs_error_counts"] for m in case2["axes"].values())
    stated = find(text("README.md"), r"identify found A = ([0-9.]+) ± ([0-9.]+), B = ([0-9.]+) "
                                     r"± ([0-9.]+) \(true 190 and 14\) and the design tracked "
                                     r"case 2 within ([0-9.]+) count")
    bad = check("README", "identification example", stated,
                [float(x) for x in (*fit["A"], *fit["B"])] + [worst])
    assert not bad, "\n".join(bad)


@pytest.mark.slow  # a fit (make test runs it; make test-fast does not)
def test_shipped_sample_logs_identify_the_sample_wheel(tmp_path: Path) -> None:
    status, out, err = climbgen("identify", str(SAMPLES / "ramp.csv"), str(SAMPLES / "steps.csv"),
                                "--axis", "left", "--out", str(tmp_path / "robot.toml"))
    assert status == 0, err
    robot = tomllib.loads((tmp_path / "robot.toml").read_text())["axes"]["left"]
    assert robot["A"] == pytest.approx(TRUE["A"], rel=0.01)
    assert robot["B"] == pytest.approx(TRUE["B"], rel=0.01)
    assert re.search(r"static friction mean\s+0\.0[4-7]", out), out
    for name in ("ramp.csv", "steps.csv"):
        assert (SAMPLES / name).stat().st_size < 256 * 1024


@pytest.mark.parametrize("args,needle", [
    (["--kind", "ramp", "--axis", "middle"], "--axis = 'middle'"),
    (["--kind", "sweep", "--axis", "left"], "--kind"),
    (["--kind", "ramp", "--axis", "right", "--plant", str(SAMPLES / "true_robot.toml")],
     "has no axis 'right'"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path: Path, args: list[str],
                                                  needle: str) -> None:
    out = tmp_path / "log.csv"
    status, _, err = climbgen("experiment", *args, "--out", str(out))
    assert status == 2 and needle in err and err.count("\n") == 1, err
    assert not out.exists()


def test_existing_log_survives_a_failed_run(tmp_path: Path) -> None:
    out = tmp_path / "log.csv"
    out.write_text("keep me\n")
    status, _, _ = climbgen("experiment", "--kind", "ramp", "--axis", "nope", "--out", str(out))
    assert status == 2 and out.read_text() == "keep me\n"


def test_missing_output_directory_fails_before_the_run(tmp_path: Path) -> None:
    status, _, err = climbgen("experiment", "--kind", "ramp", "--out",
                              str(tmp_path / "nowhere" / "log.csv"))
    assert status == 1 and "does not exist" in err and err.count("\n") == 1
