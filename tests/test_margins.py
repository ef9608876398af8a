"""Margins, A/B robustness and quantization noise of the loop that runs, checked independently.

The margins are compared with python-control's ``stability_margins`` on the same discrete
transfer functions; the robust intervals with numpy's roots; the analytic command noise with a
Monte-Carlo run of the linear loop fed with uniform +-1/2 count noise.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import control                      # python-control: a test dependency (pyproject [test])
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.signal import lfilter

from climbgen.codegen import config, discrete, fixedpoint, margins, noise, pipeline, robustness
from climbgen.codegen.analysis import char_poly


def _loops(spec: config.RobotSpec, axis: config.AxisSpec):
    ts = spec.ts_s
    ctrl = discrete.discretize(axis, ts, spec.discretization)
    plant = discrete.zoh_plant(axis, ts)
    plan, _ = pipeline.choose_plan(axis, ctrl, plant, ts)
    return plant, pipeline.loops(plant, ctrl, fixedpoint.quantized_realization(plan), ts)


SPECS = [config.paper_robot(),
         config.override(config.paper_robot(), pole=-120.0, ts=None, discretization="exact"),
         config.override(config.paper_robot(), pole=-20.0, ts=0.002, discretization=None)]


@pytest.mark.parametrize("spec", SPECS, ids=["paper", "exact-120", "ts2ms-20"])
@pytest.mark.parametrize("kind", ["quantized", "float"])
def test_margins_match_python_control(spec: config.RobotSpec, kind: str) -> None:
    for axis in spec.axes:
        _, loops = _loops(spec, axis)
        lp = loops[kind]
        m = margins.margins(lp)
        sys = control.tf(list(lp.s), list(lp.r), lp.ts) * \
            control.tf(list(lp.num), list(lp.den), lp.ts)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # "falling back to the frd method"
            gm, pm, sm, wpc, wgc, wms = control.stability_margins(sys, returnall=True)
        # python-control's polynomial method also reports spurious crossings next to the double
        # pole at z = 1 (w < 1e-2 rad/s, below our grid): leave those out
        real = [(g, w) for g, w in zip(gm, wpc) if w > 1e-2]
        hi = min((g for g, _ in real if g > 1), default=None)
        lo = max((g for g, _ in real if g < 1), default=None)
        assert (hi is None) == (m.gain_margin_db[1] is None)
        assert (lo is None) == (m.gain_margin_db[0] is None)
        if hi is not None:
            assert m.gain_margin_db[1] == pytest.approx(20 * math.log10(hi), abs=1e-4)
        if lo is not None:
            assert m.gain_margin_db[0] == pytest.approx(20 * math.log10(lo), abs=1e-4)
        assert m.phase_margin_deg == pytest.approx(min(pm), abs=1e-4)
        assert m.crossover_rad_s == pytest.approx(wgc[int(np.argmin(pm))], rel=1e-5)
        assert m.modulus_margin == pytest.approx(min(sm), rel=1e-5)
        assert m.delay_margin_s == pytest.approx(math.radians(min(pm)) / m.crossover_rad_s,
                                                 rel=1e-6)


def _stable_by_roots(coeffs: list[float]) -> bool:
    return bool(np.max(np.abs(np.roots(coeffs))) < 1.0)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-3, 3, allow_nan=False), min_size=2, max_size=6))
def test_schur_cohn_agrees_with_roots(tail: list[float]) -> None:
    coeffs = [1.0, *tail]
    roots = np.abs(np.roots(coeffs))
    if roots.size and abs(float(np.max(roots)) - 1.0) < 1e-6:
        return                               # on the circle: either answer is honest
    assert robustness.schur_stable(coeffs) == _stable_by_roots(coeffs)


def test_robust_intervals_are_stability_boundaries(paper_spec: config.RobotSpec) -> None:
    ts = paper_spec.ts_s
    for axis in paper_spec.axes:
        _, loops = _loops(paper_spec, axis)
        q = loops["quantized"]
        ranges = robustness.factor_ranges(axis, ts, list(q.r), list(q.s))
        # A enters the ZOH plant as a gain: the stable A range is the gain-margin range
        lo, hi = margins.margins(q).gain_factors
        assert ranges["robust_A_factor"][1] == pytest.approx(hi, rel=1e-5)
        assert ranges["robust_A_factor"][0] == pytest.approx(
            max(lo, robustness.FACTOR_LIMITS[0]), rel=1e-5)
        for key, which in (("robust_A_factor", "A"), ("robust_B_factor", "B"),
                           ("damped_A_factor", "A"), ("damped_B_factor", "B")):
            for end, outside in zip(ranges[key], (0.99, 1.01)):
                if end in robustness.FACTOR_LIMITS:
                    continue
                for f, want in ((end / outside, True), (end * outside, False)):
                    scaled = discrete.zoh_plant(
                        replace(axis, **{which: getattr(axis, which) * f}), ts)
                    poly = char_poly(scaled, list(q.r), list(q.s))
                    ok = _stable_by_roots(poly)
                    if key.startswith("damped"):
                        ok = ok and robustness.min_damping(poly, ts) >= robustness.MIN_DAMPING
                    assert ok == want, (axis.name, key, f)


def test_noise_matches_monte_carlo(paper_spec: config.RobotSpec) -> None:
    """The analytic RMS within 3 % of 200 000 ticks of the linear loop with uniform noise."""
    rng = np.random.default_rng(1)
    n_ticks = 200_000
    for axis in paper_spec.axes:
        plant, loops = _loops(paper_spec, axis)
        q = loops["quantized"]
        got = noise.command_noise(plant, list(q.r), list(q.s), paper_spec.ts_s, axis.pole,
                                  paper_spec.pwm_top)
        e = rng.uniform(-0.5, 0.5, n_ticks)
        u = lfilter([-x for x in np.polymul(q.s, plant.den)], char_poly(plant, list(q.r),
                                                                       list(q.s)), e)[5000:]
        assert float(np.sqrt(np.mean(u**2))) == pytest.approx(got["rms_pwm"], rel=0.03)
        hp = noise.centred_residual(u, noise.window(paper_spec.ts_s))
        assert float(np.sqrt(np.mean(hp**2))) == pytest.approx(got["rms_hp_pwm"], rel=0.03)
        assert float(np.max(np.abs(u))) <= got["peak_pwm"]
        assert got["rms_pwm_steps"] == pytest.approx(got["rms_pwm"] * paper_spec.pwm_top)


def test_warnings_name_each_poor_margin() -> None:
    assert robustness.warnings("left", 45.0, 0.7, [0.05, 20.0]) == []
    found = robustness.warnings("left", 25.0, 0.3, [0.8, 1.4])
    assert len(found) == 3
    assert "phase margin 25.0 deg < 30" in found[0]
    assert "modulus margin 0.30 < 0.4" in found[1]
    assert "[0.80, 1.40]" in found[2]


def test_design_json_has_the_margins(paper_data: dict) -> None:
    for name in paper_data["axis_order"]:
        a = paper_data["axes"][name]
        m = a["margins"]
        for key in ("gain_margin_db", "phase_margin_deg", "delay_margin_s", "modulus_margin",
                    "crossover_rad_s"):
            assert key in m and key in m["float"]
        assert len(a["robust_A_factor"]) == 2 and len(a["robust_B_factor"]) == 2
        assert a["robust_A_factor"][0] < 1.0 < a["robust_A_factor"][1]
        assert a["damped_A_factor"][0] >= a["robust_A_factor"][0]
        assert m["phase_margin_deg"] > robustness.PM_LIMIT_DEG and a["warnings"] == []


def test_cli_warns_in_one_line_per_poor_axis(capsys) -> None:
    from climbgen import cli

    data = {"axis_order": ["left", "right"],
            "axes": {"left": {"warnings": robustness.warnings("left", 25.0, 0.3, [0.8, 1.4])},
                     "right": {"warnings": []}}}
    cli.warn_margins(data)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("climbgen: warning: axis left: phase margin")
