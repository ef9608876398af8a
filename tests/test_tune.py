"""``climbgen tune``: the selection logic on a synthetic plant model (fast), one real co-simulated
point, the README's numbers against the real case3 sweep (about 20 s), and the CLI's bad
inputs.  The sweep's time is measured by ``make bench`` (``tune_case3_s``), not here."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from climbgen import cli
from climbgen.codegen import config

from claims import check, find, text
from climbgen.sim import scenarios, tune

pytestmark = pytest.mark.slow  # co-simulated sweeps


def _fake_run(spec: config.RobotSpec, scenario, workdir: Path) -> list[tune.Point]:
    """Noise grows with |p|, fastest admissible: left -47, right -63 (noise limit 0.1)."""
    limit = {"left": 47.0, "right": 63.0}
    return [tune.Point(axis=ax.name, pole=ax.pole, max_abs_error_rad=1.0 / abs(ax.pole),
                       max_abs_u=0.5, u_noise_rms=0.1 * abs(ax.pole) / limit[ax.name],
                       u_noise_analytic=0.0, phase_margin_deg=45.0, modulus_margin=0.7,
                       robust_a=(0.05, 20.0), warnings=())
            for ax in spec.axes]


def test_tune_finds_the_fastest_admissible_pole(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setattr(tune, "run_once", _fake_run)
    spec = config.paper_robot()
    lim = tune.Limits()
    res = tune.tune(spec, scenarios.BUILTIN["case3"], lim, tmp_path, workers=2)
    # coarse -45 ok / -60 bad; thirds -50, -55; then -46, -48 (left) ... within 2 rad/s
    assert -47.0 <= res.chosen["left"] <= -45.0
    assert -63.0 <= res.chosen["right"] <= -61.0
    for pt in res.points:
        assert pt.admissible(lim) == (pt.u_noise_rms <= 0.1)
    assert [pt.pole for pt in res.final] == [res.chosen["left"], res.chosen["right"]]
    assert res.runs <= 6 + 2 * 2 + 1
    paths = tune.write(tmp_path / "out", spec, scenarios.BUILTIN["case3"], lim, res)
    assert {p.name for p in paths} == {"tune.json", "tune.md", "robot-poles.toml", "pareto.png"}
    snippet = (tmp_path / "out" / "robot-poles.toml").read_text()
    assert f"[axes.left]\npole = {res.chosen['left']:.1f}" in snippet
    data = json.loads((tmp_path / "out" / "tune.json").read_text())
    assert data["chosen"] == res.chosen and data["runs"] == res.runs
    assert "| left | -45 |" in (tmp_path / "out" / "tune.md").read_text()


def test_no_admissible_pole(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setattr(tune, "run_once", _fake_run)
    res = tune.tune(config.paper_robot(), scenarios.BUILTIN["case3"],
                    tune.Limits(max_noise=0.01), tmp_path, workers=1)
    assert res.chosen == {"left": None, "right": None}
    assert "no admissible pole" in tune.snippet(config.paper_robot(), res)


def test_one_real_point(build_cache: Path) -> None:
    """run_once co-simulates: the measured noise is near the analytic one, margins are filled
    (the paper's poles: its library is the session's, see conftest.build_cache)."""
    pts = tune.run_once(tune.with_poles(config.paper_robot(), {"left": -50.0, "right": -50.0}),
                        scenarios.BUILTIN["case2"], build_cache)
    for pt in pts:
        assert pt.pole == -50.0 and 0 < pt.max_abs_u < 1
        assert pt.u_noise_rms == pytest.approx(pt.u_noise_analytic, rel=0.15)
        assert pt.phase_margin_deg > 40 and not pt.warnings


def test_readme_states_the_case3_sweep(tmp_path: Path) -> None:
    """The README's "Choosing the pole" paragraph is this sweep: the chosen poles, the left
    wheel's noise at -50, the right wheel's at its chosen pole, max |u| and margins at -50."""
    assert cli.main(["tune", "--scenario", "case3", "--out", str(tmp_path), "-q"]) == 0
    result = json.loads((tmp_path / "tune.json").read_text())
    points = {(p["axis"], p["pole"]): p for p in result["points"]}
    doc = text("README.md")
    left, right = find(doc, r"picks \*\*p = (−?-?[0-9]+) for the left wheel and (−?-?[0-9]+) for "
                            r"the right\*\*")
    assert (float(left), float(right)) == (result["chosen"]["left"], result["chosen"]["right"])
    at50 = points[("left", -50.0)], points[("right", -50.0)]
    (u_l, u_r) = find(doc, r"command limit \(max \|u\| ([0-9.]+) / ([0-9.]+)\)")
    (pm, mm) = find(doc, r"ample margins \(([0-9]+)°, ([0-9.]+)\)")
    (noise_l,) = find(doc, r"chatter by ([0-9.]+) PWM RMS")
    (noise_r,) = find(doc, r"before its noise \(([0-9.]+)\) reaches the limit")
    bad = check("README", "tune case3", [u_l, u_r, pm, mm, noise_l, noise_r],
                [at50[0]["max_abs_u"], at50[1]["max_abs_u"], at50[0]["phase_margin_deg"],
                 at50[0]["modulus_margin"], at50[0]["u_noise_rms"],
                 points[("right", result["chosen"]["right"])]["u_noise_rms"]])
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("args, needle", [
    (["--max-u", "0"], "--max-u = 0.0"),
    (["--max-u", "1.5"], "--max-u = 1.5"),
    (["--max-noise", "nan"], "--max-noise = nan"),
    (["--scenario", "nope"], "--scenario = 'nope'"),
])
def test_bad_inputs(tmp_path: Path, capsys, args: list[str], needle: str) -> None:
    base = ["tune", "--scenario", "case3", "--out", str(tmp_path / "t")]
    code = cli.main(base + args)
    err = capsys.readouterr().err
    assert code == cli.EXIT_BAD_INPUT and needle in err and err.count("\n") == 1, err
    assert not (tmp_path / "t").exists()
