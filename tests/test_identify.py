"""climbgen identify: recovery of A, B and static friction from synthetic logs, and bad logs.

The logs come from tests/identify_plant.py, a nonlinear plant (Stribeck friction, electrical
lag, torque noise, PWM and encoder quantization, encoder glitches) that is not the reduced
model the fit simulates.  Every bad log goes through the real CLI entry point.
"""

from __future__ import annotations

import functools
import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import lfilter

sys.path.insert(0, str(Path(__file__).resolve().parent))
import identify_plant as ip  # noqa: E402
from claims import check, numbers, table_rows  # noqa: E402

from climbgen.codegen import config, discrete  # noqa: E402
from climbgen.cli import main  # noqa: E402
from climbgen.codegen.identify import IdentifyError, fit, friction, logs, report  # noqa: E402
from climbgen.codegen.models.reduced_plant import ReducedPlant, closed_loop, open_loop  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CPR = 1200
PER_RAD = CPR / (2 * math.pi)
S8 = (1.0, -2.0, 1.5, -0.5, -1.0, 1.0, -0.8, 0.4)

#: name: (wheel, kp, step sizes in rad, hold s, friction source)
#: friction source: 'fit' (no friction information), 'ramp' (a ramp log), 'given'.
SETS: dict[str, tuple[ip.Wheel, float, tuple[float, ...], float, str]] = {
    "table1-left": (ip.Wheel(159, 11, 0.06, 0.06, torque_noise=0.003, glitch_prob=0.001),
                    0.005, S8, 1.0, "fit"),
    "table1-right-stribeck": (ip.Wheel(260, 13, 0.06, 0.06, 0.045, 0.045, vs=0.02,
                                       glitch_prob=0.001), 0.005, S8, 1.0, "ramp"),
    "light-oscillatory": (ip.Wheel(600, 3, 0.02, 0.025, torque_noise=0.003), 0.005, S8, 1.5,
                          "ramp"),
    "heavy-damped": (ip.Wheel(50, 40, 0.12, 0.12, glitch_prob=0.001), 0.02,
                     tuple(0.3 * s for s in S8), 1.2, "fit"),
    "stribeck-lag-asym": (ip.Wheel(450, 25, 0.09, 0.08, 0.07, 0.06, vs=0.03, tau_e=0.0003,
                                   torque_noise=0.003, glitch_prob=0.001), 0.005, S8, 1.0,
                          "ramp"),
    "slow-given": (ip.Wheel(100, 6, 0.03, 0.03), 0.005, S8, 1.5, "given"),
}


@functools.lru_cache(maxsize=None)
def step_csv(name: str, seed: int = 7) -> str:
    w, kp, steps, hold, _ = SETS[name]
    return ip.to_csv(ip.step_log(w, list(steps), hold, kp=kp, seed=seed))


@functools.lru_cache(maxsize=None)
def ramp_csv(name: str, seed: int = 7) -> str:
    w = SETS[name][0]
    return ip.to_csv(ip.ramp_log(w, 0.02, max(w.fs_pos, w.fs_neg) + 0.04, seed=seed))


def step_data(text: str, kp: float, source: str = "steps.csv") -> fit.StepData:
    log = logs.parse(text, source)
    pos_c = logs.counts(log, CPR)
    logs.check_step(log, pos_c, kp, CPR)
    return fit.StepData(log=log, ref_c=log.ref * PER_RAD, pos_c=pos_c)


# --------------------------------------------------------------------------------------------
# Recovery of the true parameters


@pytest.mark.slow  # fits of six synthetic robots (make test runs it; make test-fast does not)
@pytest.mark.parametrize("name", list(SETS))
def test_recovers_parameters(name: str) -> None:
    """A and B within 1 %, static friction within 0.002 PWM, on every parameter set
    (measured: at most 0.83 % and 0.0016 PWM, stribeck-lag-asym and heavy-damped)."""
    w, kp, _, _, source = SETS[name]
    known = None
    if source == "ramp":
        rlog = logs.parse(ramp_csv(name), "ramp.csv")
        ramp = friction.static_friction(rlog, logs.counts(rlog, CPR), CPR)
        assert abs(ramp.f_pos - w.fs_pos) < 0.01 and abs(ramp.f_neg - w.fs_neg) < 0.01
        assert ramp.raw_pos >= ramp.f_pos and ramp.raw_neg >= ramp.f_neg
        known = (ramp.f_pos, ramp.f_neg)
    elif source == "given":
        known = (w.fs_pos, w.fs_neg)
    res = fit.fit([step_data(step_csv(name), kp)], kp, CPR, known, source,
                  kinetic="static" if source == "given" else "fit")
    err_a, err_b = res.plant.A / w.A - 1, res.plant.B / w.B - 1
    err_f = max(abs(res.plant.fs_pos - w.fs_pos), abs(res.plant.fs_neg - w.fs_neg))
    print(f"{name}: A {err_a:+.2%} (+- {res.ci['A'] / res.plant.A:.2%}), B {err_b:+.2%} "
          f"(+- {res.ci['B'] / res.plant.B:.2%}), static friction {err_f:.4f} PWM, "
          f"NRMSE {res.nrmse:.2%}")
    assert abs(err_a) < 0.01 and abs(err_b) < 0.01
    assert err_f < 0.002
    (row,) = table_rows("docs/identify.md", name, columns=6)   # its row of the measured table
    stated = numbers(row[3]) + numbers(row[4]) + numbers(row[5])
    measured = [100 * err_a, 100 * res.ci["A"] / res.plant.A, 100 * err_b,
                100 * res.ci["B"] / res.plant.B]
    bad = check("docs/identify.md", f"{name} A, B errors, 95 % CI (%), friction error (PWM)",
                stated, measured + ([err_f] if len(stated) == 5 else []))
    assert not bad, "\n".join(bad)
    assert res.nrmse < fit.MAX_NRMSE and res.ci["A"] / res.plant.A < fit.WARN_REL_CI
    assert not res.warnings


@pytest.mark.slow  # a joint fit (make test runs it; make test-fast does not)
def test_multiple_step_logs_fit_jointly() -> None:
    """Two logs of the same wheel (different seeds, hence encoder phases) fit together."""
    w, kp, *_ = SETS["table1-left"]
    data = [step_data(step_csv("table1-left", seed), kp, f"s{seed}.csv") for seed in (7, 8)]
    res = fit.fit(data, kp, CPR, None, "fitted")
    assert abs(res.plant.A / w.A - 1) < 0.03 and abs(res.plant.B / w.B - 1) < 0.03
    assert res.steps == 16 and len(res.sims) == 2


# --------------------------------------------------------------------------------------------
# The reduced-model simulator


@settings(max_examples=40, deadline=None, database=None)
@given(a=st.floats(10, 1000), b=st.floats(0.5, 60), seed=st.integers(0, 2**16))
def test_frictionless_simulation_is_the_zoh_plant(a: float, b: float, seed: int) -> None:
    """Without friction, open_loop equals climbgen.codegen.discrete's ZOH transfer function."""
    u = np.random.default_rng(seed).uniform(-1, 1, 300)
    x = open_loop(ReducedPlant.paper(a, b, 0.0, 0.0), u, 0.0, CPR, 0.001)
    axis = config.AxisSpec("x", a, b, CPR, -50.0, 100.0)
    zoh = discrete.zoh_plant(axis, 0.001)
    y = lfilter(zoh.num, zoh.den, np.concatenate([[0.0], u[:-1]]))
    assert np.allclose(x, y, rtol=1e-9, atol=1e-6 * max(1.0, float(np.abs(y).max())))


@settings(max_examples=60, deadline=None, database=None)
@given(a=st.floats(10, 1000), b=st.floats(2, 60), f=st.floats(0.01, 0.3),
       u0=st.floats(0.4, 1.0))
def test_friction_stops_the_wheel_and_never_reverses_it(a: float, b: float, f: float,
                                                         u0: float) -> None:
    """Drive forward, then u = 0: the wheel stops and stays; it never moves backward."""
    u = np.concatenate([np.full(200, u0), np.zeros(6000)])
    x = open_loop(ReducedPlant.paper(a, b, f, f), u, 0.0, CPR, 0.001)
    dx = np.diff(x)
    assert np.all(dx >= -1e-9)
    stopped = np.flatnonzero(dx[200:] == 0)
    assert stopped.size and np.all(dx[200 + stopped[0]:] == 0)


def test_closed_loop_rests_inside_the_dead_zone() -> None:
    """After a step the P loop comes to rest with |kp e| <= f (the friction dead zone)."""
    kp, f = 0.005, 0.06
    ref = np.full(3000, 200.0)
    x, u = closed_loop(ReducedPlant.paper(159, 11, f, f), ref, 0.0, kp, CPR, 0.001)
    assert np.ptp(x[-500:]) == 0
    assert abs(u[-1]) <= f


# --------------------------------------------------------------------------------------------
# Log parsing never fails with anything but IdentifyError


@pytest.mark.slow  # 150 hypothesis examples (make test runs it; make test-fast does not)
@settings(max_examples=150, deadline=None, database=None)
@given(st.text(max_size=300))
def test_parse_garbage_only_raises_identify_error(text: str) -> None:
    try:
        logs.parse(text, "x.csv")
    except IdentifyError as exc:
        assert "\n" not in str(exc)


_cell = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                  st.sampled_from(["", "x", "1e999", "-0", " 3 "]))


@settings(max_examples=60, deadline=None, database=None)
@given(st.lists(st.lists(_cell, min_size=3, max_size=5), min_size=0, max_size=600))
def test_parse_numeric_garbage_only_raises_identify_error(rows: list[list[str]]) -> None:
    text = "t,ref,pos,u\n" + "\n".join(",".join(r) for r in rows)
    try:
        log = logs.parse(text, "x.csv")
        pos_c = logs.counts(log, CPR)
        logs.detect_kind(log, CPR)
        logs.check_step(log, pos_c, 0.005, CPR)
    except IdentifyError as exc:
        assert "\n" not in str(exc)


# --------------------------------------------------------------------------------------------
# The CLI: outputs


EXISTING = """# my robot
ts = 0.001
pole = -40

[axes.left]
A = 1.0   # placeholder
B = 2.0
counts_per_rev = 1200
invert_motor = true

[axes.right]
A = 260
B = 13
counts_per_rev = 1200
"""


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    rc = main(["identify", *args])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.slow
def test_cli_updates_robot_toml_and_plots(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "steps.csv").write_text(step_csv("table1-right-stribeck"))
    (tmp_path / "ramp.csv").write_text(ramp_csv("table1-right-stribeck"))
    toml = tmp_path / "robot.toml"
    toml.write_text(EXISTING)
    rc, out, err = run_cli([str(tmp_path / "steps.csv"), "--friction-log",
                            str(tmp_path / "ramp.csv"), "--out", str(toml), "--plot",
                            str(tmp_path / "fit.png")], capsys)
    assert rc == 0, err
    assert "static friction mean" in out and "moving friction fwd" in out
    spec = config.load(toml)
    left, right = spec.axis("left"), spec.axis("right")
    assert abs(left.A / 260 - 1) < 0.03 and abs(left.B / 13 - 1) < 0.03
    assert left.invert_motor and left.pole == -40  # other keys kept
    assert (right.A, right.B) == (260, 13)
    text = toml.read_text()
    assert text.startswith("# my robot") and text.count("# climbgen identify:") == 1
    assert (tmp_path / "fit.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fit.png", "ramp.csv", "robot.toml",
                                                          "steps.csv"]
    # Run again into the same file: identical result, still one note.
    rc, _, _ = run_cli([str(tmp_path / "steps.csv"), "--friction-log",
                        str(tmp_path / "ramp.csv"), "--out", str(toml)], capsys)
    assert rc == 0 and toml.read_text() == text


@pytest.mark.slow  # a fit and a generation (make test runs it; make test-fast does not)
def test_cli_new_file_ramp_autodetect_and_generate(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """Ramp and step logs as positional LOGs; the new robot.toml drives the generator."""
    (tmp_path / "steps.csv").write_text(step_csv("slow-given"))
    (tmp_path / "ramp.csv").write_text(ramp_csv("slow-given"))
    toml = tmp_path / "new" / "robot.toml"
    rc, out, err = run_cli([str(tmp_path / "ramp.csv"), str(tmp_path / "steps.csv"),
                            "--axis", "right", "--out", str(toml)], capsys)
    assert rc == 0, err
    data = tomllib.loads(toml.read_text())
    assert set(data["axes"]) == {"right"} and data["axes"]["right"]["counts_per_rev"] == CPR
    assert abs(data["axes"]["right"]["A"] / 100 - 1) < 0.03
    rc = main(["--config", str(toml), "--out", str(tmp_path / "fw")])
    assert rc == 0 and (tmp_path / "fw" / "design.json").exists()


@pytest.mark.slow  # a ramp fit (make test runs it; make test-fast does not)
def test_cli_ramp_only_prints_friction(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "ramp.csv").write_text(ramp_csv("stribeck-lag-asym"))
    rc, out, _ = run_cli([str(tmp_path / "ramp.csv")], capsys)
    assert rc == 0
    fwd = float(next(ln for ln in out.splitlines() if "static friction fwd" in ln).split()[3])
    back = float(next(ln for ln in out.splitlines() if "static friction back" in ln).split()[3])
    assert abs(fwd - 0.09) < 0.01 and abs(back - 0.08) < 0.01


def test_toml_update_rejects_inline_axes(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    """A layout the text update cannot handle is refused, the file is left alone."""
    toml = tmp_path / "robot.toml"
    toml.write_text('axes = { left = { A = 1.0, B = 2.0, counts_per_rev = 1200 } }\n')
    before = toml.read_bytes()
    (tmp_path / "steps.csv").write_text(step_csv("slow-given"))
    rc, _, err = run_cli([str(tmp_path / "steps.csv"), "--static-friction", "0.03",
                          "--out", str(toml)], capsys)
    assert rc == 2 and "cannot update [axes.left] in place" in err
    assert toml.read_bytes() == before


PAPER_SIX = [1.0, -2.0, 1.5, -0.5, -1.0, 1.0]


@pytest.mark.slow  # a fit (make test runs it; make test-fast does not)
def test_paper_protocol_six_steps_fits(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    """A clean 6-step log of the paper's P experiment (kp 0.005, steps both ways) fits, with
    no warning, and writes A, B and min_duty = the fitted static friction."""
    w = ip.Wheel(159, 11, 0.06, 0.06)
    log = tmp_path / "steps.csv"
    log.write_text(ip.to_csv(ip.step_log(w, PAPER_SIX, 1.0, kp=0.005, seed=3)))
    toml = tmp_path / "robot.toml"
    rc, out, err = run_cli([str(log), "--out", str(toml)], capsys)
    assert rc == 0 and err == "", err
    assert "6 steps" in out
    left = tomllib.loads(toml.read_text())["axes"]["left"]
    assert abs(left["A"] / w.A - 1) < 0.03 and abs(left["B"] / w.B - 1) < 0.03
    assert abs(left["min_duty"] - 0.06) < 0.01
    assert config.load(toml).axis("left").min_duty == left["min_duty"]


@pytest.mark.slow  # a fit (make test runs it; make test-fast does not)
def test_two_steps_fit_and_wide_intervals_warn(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """Two steps (one up, one down) are enough to fit; intervals wider than WARN_REL_CI but
    narrower than REFUSE_REL_CI are accepted with one warning line per parameter on stderr,
    and the robot.toml note says so."""
    log = tmp_path / "steps.csv"
    log.write_text(_step_text(W, [1.0, -1.0]))
    rc, out, err = run_cli([str(log)], capsys)
    assert rc == 0, err
    a = float(next(ln for ln in out.splitlines() if ln.split()[:1] == ["A"]).split()[1])
    assert abs(a / W.A - 1) < 0.03
    # A heavily damped wheel at kp 0.005: only A/B is known well.
    log.write_text(_step_text(ip.Wheel(50, 40, 0.12, 0.12), [0.3, -0.6, 0.45], 1.5))
    toml = tmp_path / "robot.toml"
    rc, out, err = run_cli([str(log), "--out", str(toml)], capsys)
    assert rc == 0, err
    lines = err.splitlines()
    assert len(lines) == 2 and all(ln.startswith("climbgen: warning: ") for ln in lines)
    assert "A = " in lines[0] and "B = " in lines[1] and "only the top speed A/B" in lines[0]
    rel = [float(ln.split("+- ")[1].split("%")[0]) / 100 for ln in lines]
    assert all(fit.WARN_REL_CI < r < fit.REFUSE_REL_CI for r in rel)
    assert "WIDE INTERVALS" in toml.read_text()


@pytest.mark.slow
def test_streaming_reader_equals_in_memory_parse(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """logs.read (chunks of whole lines, here 3 kB) gives exactly parse()'s arrays, and the
    same row numbers in its messages; the fit of a long log on windows agrees with the full
    fit within the intervals."""
    text = "\ufeff" + step_csv("table1-left").replace("\n", "\r\n")
    path = tmp_path / "s.csv"
    path.write_bytes(text.encode())
    monkeypatch.setattr(logs, "CHUNK_BYTES", 3000)
    a, b = logs.parse(text, "s.csv"), logs.read(path, "s.csv")
    for col in ("t", "ref", "pos", "u"):
        assert np.array_equal(getattr(a, col), getattr(b, col))
    assert a.ts == b.ts
    rows = text.split("\r\n")
    rows[4321] = rows[4321].replace(",", ",x", 1)
    path.write_bytes("\r\n".join(rows).encode())
    with pytest.raises(IdentifyError) as streamed:
        logs.read(path, "s.csv")
    with pytest.raises(IdentifyError) as whole:
        logs.parse("\r\n".join(rows), "s.csv")
    assert str(streamed.value) == str(whole.value) and "row 4322, column ref" in str(whole.value)
    # Windows: a 16-step log fitted on 2 windows of about 4000 samples each.
    w, kp, *_ = SETS["table1-left"]
    long = step_data(ip.to_csv(ip.step_log(w, list(S8) * 2, 1.0, kp=kp, seed=5)), kp)
    full = fit.fit([long], kp, CPR, None, "fitted")
    monkeypatch.setattr(fit, "MAX_FIT_SAMPLES", 8000)
    monkeypatch.setattr(fit, "N_WINDOWS", 2)
    part = fit.fit([long], kp, CPR, None, "fitted")
    assert part.used is not None and part.used[1] == len(long.pos_c) and part.n <= 8000
    assert len(part.fitted) == 2 and part.steps >= 6
    for k in ("A", "B"):
        assert abs(getattr(part.plant, k) - getattr(full.plant, k)) < part.ci[k] + full.ci[k]


def test_toml_update_keeps_the_users_file() -> None:
    """Only the values change: inline comments, indentation, quoted keys, key order, blank
    lines, comments before the next table, CRLF and a BOM stay; a second run is a no-op."""
    src = ("\ufeff# my robot\r\nts = 0.001\r\n\r\n[axes.left]   # the left wheel\r\n"
           "  A = 1.0   # placeholder, from the datasheet\r\n\"B\" = 2.0\r\n"
           "counts_per_rev = 1200\r\ninvert_motor = true\r\n\r\n# the right one\r\n"
           "[axes.right]\r\nA = 260\r\nB = 13\r\ncounts_per_rev = 1200\r\n")
    vals = {"A": 123.4, "B": 7.5, "counts_per_rev": 1200, "min_duty": 0.06}
    new = report.toml_with_axis(src, "left", vals, "# climbgen identify: one")
    assert new == src.replace("1.0   # placeholder", "123.4   # placeholder").replace(
        '"B" = 2.0', '"B" = 7.5').replace(
        "# the left wheel\r\n", "# the left wheel\r\n# climbgen identify: one\r\n").replace(
        "invert_motor = true\r\n", "invert_motor = true\r\nmin_duty = 0.06\r\n")
    report.check_toml(new.removeprefix("\ufeff"), "left", vals)
    again = report.toml_with_axis(new, "left", vals, "# climbgen identify: two")
    assert again == new.replace("identify: one", "identify: two")
    tail = report.toml_with_axis("ts = 0.001  # keep\n", "back", vals, "# n")
    assert tail.startswith("ts = 0.001  # keep\n\n[axes.back]\n# n\nA = 123.4\n")


def test_toml_with_axis_roundtrip() -> None:
    vals = {"A": 123.456789, "B": 7.5, "counts_per_rev": 4800}
    new = report.toml_with_axis(EXISTING, "right", vals, "# climbgen identify: x")
    report.check_toml(new, "right", vals)
    spec = config.from_mapping(tomllib.loads(new))
    assert spec.axis("right").counts_per_rev == 4800 and spec.axis("left").A == 1.0
    assert report.toml_with_axis(None, "left", vals, "# n").startswith("[axes.left]\n# n\n")


# --------------------------------------------------------------------------------------------
# The CLI: every bad log, option or output is one line, a non-zero exit, nothing written


def _rows(name: str = "table1-left") -> list[list[str]]:
    return [ln.split(",") for ln in step_csv(name).splitlines()]


def _csv(rows: list[list[str]]) -> str:
    return "\n".join(",".join(r) for r in rows) + "\n"


def _edit(fn) -> str:  # type: ignore[no-untyped-def]
    rows = _rows()
    fn(rows)
    return _csv(rows)


def _set(rows: list[list[str]], row: int, col: int, value: str) -> None:
    rows[row][col] = value


def _shift_u(rows: list[list[str]]) -> None:
    u = [r[3] for r in rows[1:]]
    for r, v in zip(rows[2:], u[:-1]):
        r[3] = v


def _clip(rows: list[list[str]]) -> None:
    """A logger that saturates the position at 150 counts (the controller saw the truth)."""
    for r in rows[1:]:
        r[2] = repr(min(float(r[2]), 150 / PER_RAD))


def _wrap(rows: list[list[str]]) -> None:
    for r in rows[3000:]:
        r[2] = repr(float(r[2]) + 65536 / PER_RAD)


def _step_text(wheel: ip.Wheel, steps: list[float], hold: float = 1.0, kp: float = 0.005,
               **kw) -> str:  # type: ignore[no-untyped-def]
    return ip.to_csv(ip.step_log(wheel, steps, hold, kp=kp, seed=1, **kw))


W = SETS["table1-left"][0]
BAD_LOGS: dict[str, tuple[object, list[str], str]] = {
    # name: (log text or callable producing it, extra args, expected part of the message)
    "empty": (lambda: "", [], "the log is empty"),
    "missing column": (lambda: step_csv("table1-left").replace("t,ref,pos,u", "t,ref,pos,duty",
                                                                1), [], "missing column(s) u"),
    "not a number": (lambda: _edit(lambda r: _set(r, 100, 2, "abc")), [], "is not a number"),
    "nan": (lambda: _edit(lambda r: _set(r, 100, 3, "nan")), [], "NaN or infinite"),
    "inf": (lambda: _edit(lambda r: _set(r, 200, 2, "inf")), [], "NaN or infinite"),
    "short row": (lambda: _edit(lambda r: r[50].pop()), [], "has 3 fields"),
    "time backwards": (lambda: _edit(lambda r: _set(r, 100, 0, r[98][0])), [],
                       "time is not increasing"),
    "time gap": (lambda: _edit(lambda r: r.__delitem__(slice(1000, 1010))), [],
                 "time step is not uniform"),
    "too short": (lambda: _csv(_rows()[:301]), [], "only 300 samples (minimum 500)"),
    "u in ticks": (lambda: _edit(lambda r: [_set(r, i, 3, repr(float(r[i][3]) * 799))
                                            for i in range(1, len(r))]), [],
                   "not in timer ticks"),
    "encoder wrap": (lambda: _edit(_wrap), [], "pos jumps by 65536 counts"),
    "absurd values": (lambda: _csv([["t", "ref", "pos", "u"]] + [
        [f"{k * 0.001:.6f}", "0", repr(1.7e308 * (-1) ** k), "0"] for k in range(600)]), [],
        "pos jumps by -inf counts"),
    "wrong counts_per_rev": (lambda: step_csv("table1-left"), ["--counts-per-rev", "1000"],
                             "not a whole number of counts"),
    "coarser counts_per_rev": (lambda: step_csv("table1-left"), ["--counts-per-rev", "2400"],
                               "does not follow the P law"),
    "wrong kp": (lambda: step_csv("table1-left"), ["--kp", "0.01"], "looks like kp = 0.005"),
    "u one sample late": (lambda: _edit(_shift_u), [], "one sample late"),
    "constant log": (lambda: _csv([["t", "ref", "pos", "u"]] + [[f"{k * 0.001:.6f}", "0", "0",
                                                                 "0"] for k in range(600)]),
                     [], "cannot tell the experiment"),
    "ramp as step log": (lambda: ramp_csv("table1-left"), ["--kind", "step"],
                         "ref never changes"),
    "only up steps": (lambda: _step_text(W, [0.5, 0.5, 0.5, 0.5]), [], "ref only steps up"),
    "no motion": (lambda: _step_text(W, [0.02, -0.04, 0.03, -0.01]), [],
                  "the wheel hardly moved"),
    "saturated": (lambda: _step_text(ip.Wheel(50, 40, 0.1, 0.1), [3.0, -6.0, 6.0, -3.0], 1.5),
                  [], "saturated at +-1 in"),
    "position clipped": (lambda: _edit(_clip), [], "pos is clipped"),
    "wheel blocked": (lambda: _step_text(ip.Wheel(159, 11, 0.06, 0.06, stop_rad=0.5), list(S8)),
                      [], "the wheel did not move for"),
    "ramp never moves": (lambda: ip.to_csv(ip.ramp_log(W, 0.02, 0.04)), [],
                         "the wheel never moved forward"),
    "ramp too fast": (lambda: ip.to_csv(ip.ramp_log(W, 0.2, 0.1, coast_s=0.5)), [],
                      "the ramp is too fast"),
    "ramp one direction": (lambda: ip.to_csv(ip.ramp_log(W, 0.02, 0.1, directions=(1,))), [],
                           "never drives the wheel backward"),
    "poor fit": (lambda: _step_text(ip.Wheel(159, 11, 0.06, 0.06, load_amp=0.3), list(S8)), [],
                 "the reduced model does not reproduce the log"),
    "A not determined": (lambda: _step_text(ip.Wheel(50, 40, 0.12, 0.12), [0.3, -0.6], 1.5),
                         [], "the log does not determine A: A = "),
    "kp too coarse": (lambda: _step_text(W, [0.2 * s for s in S8], kp=0.03), ["--kp", "0.03"],
                      "is too coarse for this wheel"),
    "ramp jumps": (lambda: _csv([["t", "ref", "pos", "u"]] + [
        [f"{k * 0.001:.6f}", "0", "0", "0.2" if k >= 100 else "0"] for k in range(800)]),
        ["--kind", "ramp"], "starts at |u| = 0.2"),
}


def _check_failure(rc: int, err: str, expected: str, want_rc: int = 2) -> None:
    lines = err.splitlines()
    assert rc == want_rc, err
    assert len(lines) == 1 and lines[0].startswith("climbgen: error: "), err
    assert expected in lines[0], lines[0]
    assert "Traceback" not in err


@pytest.mark.parametrize("case", list(BAD_LOGS))
def test_bad_log_is_one_line_and_writes_nothing(case: str, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    make, extra, expected = BAD_LOGS[case]
    log = tmp_path / "log.csv"
    log.write_text(make())  # type: ignore[operator]
    toml, png = tmp_path / "robot.toml", tmp_path / "fit.png"
    toml.write_text(EXISTING)
    rc, out, err = run_cli([str(log), "--out", str(toml), "--plot", str(png), *extra], capsys)
    print(err.strip())
    _check_failure(rc, err, expected)
    assert toml.read_text() == EXISTING and not png.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.csv", "robot.toml"]


BAD_OPTIONS: dict[str, tuple[list[str], str]] = {
    "friction twice": (["--friction-log", "RAMP", "--static-friction", "0.05"],
                       "not both"),
    "ramp and static": (["RAMP", "--static-friction", "0.05"], "is a ramp log already"),
    "two ramps": (["RAMP", "--friction-log", "RAMP"], "more than one ramp log"),
    "out from ramp only": (["--kind", "ramp"], "--out needs a step log"),
    "kp zero": (["--kp", "0"], "--kp = 0.0: must be > 0"),
    "bad axis": (["--axis", "Left"], "--axis = 'Left'"),
    "bad plot suffix": (["--plot", "fit.gif"], "must end in .png, .pdf, .svg"),
    "friction too big": (["--static-friction", "0.9"], "must be 0..0.5 PWM"),
    "missing log": (["NOPE"], "file does not exist"),
}


@pytest.mark.parametrize("case", list(BAD_OPTIONS))
def test_bad_option_is_one_line_and_writes_nothing(case: str, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    args, expected = BAD_OPTIONS[case]
    steps, ramp = tmp_path / "steps.csv", tmp_path / "ramp.csv"
    steps.write_text(step_csv("slow-given"))
    ramp.write_text(ramp_csv("slow-given"))
    toml = tmp_path / "robot.toml"
    toml.write_text(EXISTING)
    subst = {"RAMP": str(ramp), "NOPE": str(tmp_path / "nope.csv"),
             "fit.gif": str(tmp_path / "fit.gif")}
    first = str(ramp) if case == "out from ramp only" else str(steps)
    rc, _, err = run_cli([first, *[subst.get(a, a) for a in args], "--out", str(toml)], capsys)
    _check_failure(rc, err, expected)
    assert toml.read_text() == EXISTING
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ramp.csv", "robot.toml", "steps.csv"]


def test_invalid_existing_out_is_reported_and_kept(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "steps.csv").write_text(step_csv("slow-given"))
    toml = tmp_path / "robot.toml"
    toml.write_text("[axes.left]\nA = -1\n")
    rc, _, err = run_cli([str(tmp_path / "steps.csv"), "--static-friction", "0.03", "--out",
                          str(toml)], capsys)
    _check_failure(rc, err, "required key is missing")
    assert toml.read_text() == "[axes.left]\nA = -1\n"


def test_output_failure_writes_nothing(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    """The plot cannot be written (its directory is a file): robot.toml is not replaced."""
    (tmp_path / "steps.csv").write_text(step_csv("slow-given"))
    toml = tmp_path / "robot.toml"
    toml.write_text(EXISTING)
    (tmp_path / "file").write_text("x")
    rc, _, err = run_cli([str(tmp_path / "steps.csv"), "--static-friction", "0.03", "--out",
                          str(toml), "--plot", str(tmp_path / "file" / "fit.png")], capsys)
    _check_failure(rc, err, "is not a directory", want_rc=1)   # found before the fit
    assert err.startswith("climbgen: error: --plot ")
    assert toml.read_text() == EXISTING
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "robot.toml", "steps.csv"]
    rc, _, err = run_cli([str(tmp_path / "steps.csv"), "--out", str(tmp_path)], capsys)
    _check_failure(rc, err, "is a directory")  # click refuses it as a usage error


@pytest.mark.slow  # a subprocess (make test runs it; make test-fast does not)
def test_subprocess_error_has_no_traceback(tmp_path: Path) -> None:
    """The installed entry point path: a real process prints one line and exits 2."""
    log = tmp_path / "log.csv"
    log.write_text("t,ref,pos\n0,0,0\n")
    proc = subprocess.run([sys.executable, "-m", "climbgen", "identify", str(log)],
                          cwd=ROOT, capture_output=True, text=True, timeout=60,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"climbgen: error: {log}: missing column(s) u (header has 't', 'ref', 'pos'); the first "
        "row must name the columns t,ref,pos,u"]


# --------------------------------------------------------------------------------------------
# The identified static friction reaches the firmware (min_duty) and pays off in case 2


@pytest.mark.slow
def test_identified_min_duty_improves_case2_on_a_sticky_plant(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Both wheels of a sticky robot (static friction 0.15, moving 0.12 PWM) are identified
    from ramp + step logs; robot.toml gets min_duty = the static friction.  The case-2 move
    (0 -> pi/3 in 0.8 s) on a level floor (friction, no gravity preload) against a plant with
    that friction: the firmware with the identified min_duty tracks better on both axes than
    the same robot.toml with min_duty = 0 (measured: 1.62 / 2.33 -> 0.78 / 0.82 counts, the
    first row of docs/identify.md's min_duty table, checked here)."""
    wheels = {"left": ip.Wheel(159, 11, 0.15, 0.15, 0.12, 0.12, vs=0.02),
              "right": ip.Wheel(260, 13, 0.15, 0.15, 0.12, 0.12, vs=0.02)}
    toml = tmp_path / "robot.toml"
    for axis, w in wheels.items():
        ramp, steps = tmp_path / f"ramp-{axis}.csv", tmp_path / f"steps-{axis}.csv"
        ramp.write_text(ip.to_csv(ip.ramp_log(w, 0.02, 0.19, seed=2)))
        steps.write_text(ip.to_csv(ip.step_log(w, list(S8), 1.0, seed=2)))
        rc, _, err = run_cli([str(ramp), str(steps), "--axis", axis, "--out", str(toml)], capsys)
        assert rc == 0, err
    spec = config.load(toml)
    for axis in wheels:
        assert abs(spec.axis_min_duty(spec.axis(axis)) - 0.15) < 0.01
    off = tmp_path / "off.toml"
    off.write_text("min_duty = 0\n" + "".join(
        f"[axes.{a}]\nA = {spec.axis(a).A!r}\nB = {spec.axis(a).B!r}\ncounts_per_rev = {CPR}\n"
        for a in wheels))
    scen = tmp_path / "case2-floor.toml"
    scen.write_text('name = "case2-floor"\nduration_s = 1.5\n[plant]\ninclination_deg = 0\n'
                    + "".join(f"[plant.axes.{a}]\nstatic_duty = 0.15\ncoulomb_duty = 0.12\n"
                              for a in wheels)
                    + "[[moves]]\ntarget_rad = 1.0471975511965976\nduration_s = 0.8\n")
    worst = {}
    for name, cfg in (("on", toml), ("off", off)):
        rc = main(["--config", str(cfg), "sim", "--scenario", str(scen), "--out",
                   str(tmp_path / name)])
        assert rc == 0, capsys.readouterr().err
        axes = json.loads((tmp_path / name / "metrics.json").read_text())["scenarios"][
            "case2-floor"]["axes"]
        worst[name] = {a: m["max_abs_error_rad"] * PER_RAD for a, m in axes.items()}
    print(f"case2 on a level floor, max |error| counts: {worst}")
    for axis in wheels:
        assert worst["on"][axis] < 0.75 * worst["off"][axis], worst
    (row,) = table_rows("docs/identify.md", "level floor, static / moving friction 0.15")
    bad = check("docs/identify.md", "min_duty table (the test)", numbers(row[1]) + numbers(row[2]),
                [worst[k][a] for k in ("off", "on") for a in ("left", "right")])
    assert not bad, "\n".join(bad)
