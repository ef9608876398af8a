"""Discrete designs: exact pole placement in z, Tustin emulation, RST structure."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from climbgen.codegen import analysis, config, design, discrete

SPEC = config.paper_robot()


@pytest.mark.parametrize("axis", SPEC.axes, ids=lambda a: a.name)
@pytest.mark.parametrize("pole", [-10.0, -50.0, -120.0])
def test_exact_places_poles_at_exp_p_ts(axis: config.AxisSpec, pole: float) -> None:
    ax = config.override(SPEC, pole=pole).axis(axis.name)
    c = discrete.exact(ax, SPEC.ts_s)
    plant = discrete.zoh_plant(ax, SPEC.ts_s)
    char = np.polyadd(np.polymul(plant.den, c.R), np.polymul(plant.num, c.S))
    target = np.poly([math.exp(pole * SPEC.ts_s)] * 4)
    assert np.allclose(char, target, rtol=0, atol=1e-12)


@pytest.mark.parametrize("axis", SPEC.axes, ids=lambda a: a.name)
def test_zoh_plant_matches_scipy(axis: config.AxisSpec) -> None:
    kc = discrete.counts_per_rad(axis)
    num, den, _ = signal.cont2discrete(([axis.A * kc], [1.0, axis.B, 0.0]), SPEC.ts_s, "zoh")
    ours = discrete.zoh_plant(axis, SPEC.ts_s)
    assert np.allclose(np.trim_zeros(np.squeeze(num), "f"), ours.num, rtol=1e-9)
    assert np.allclose(den, ours.den, rtol=1e-12)


@pytest.mark.parametrize("axis", SPEC.axes, ids=lambda a: a.name)
def test_tustin_matches_scipy_bilinear(axis: config.AxisSpec) -> None:
    g = design.evaluate(axis.A, axis.B, axis.pole)
    kc = discrete.counts_per_rad(axis)
    t, r = signal.bilinear([g["a2"], g["a1"], g["a0"]], [1, g["ca"], 0], fs=1 / SPEC.ts_s)
    c = discrete.tustin(axis, SPEC.ts_s)
    assert np.allclose(c.R, r / r[0], rtol=1e-10)
    assert np.allclose(c.T, t / r[0] / kc, rtol=1e-9)


@pytest.mark.parametrize("method", config.DISCRETIZATIONS)
def test_rst_structure(method: str) -> None:
    for ax in SPEC.axes:
        c = discrete.discretize(ax, SPEC.ts_s, method)
        assert abs(np.polyval(c.R, 1.0)) < 1e-15            # exact integrator
        assert abs(np.polyval(c.S, 1.0) - np.polyval(c.T, 1.0)) < 1e-12   # b0 = 0
        poles = analysis.float_poles(discrete.zoh_plant(ax, SPEC.ts_s), c)
        assert max(abs(z) for z in poles) < 1.0


def test_tustin_poles_stay_near_design() -> None:
    for ax in SPEC.axes:
        c = discrete.tustin(ax, SPEC.ts_s)
        poles = analysis.float_poles(discrete.zoh_plant(ax, SPEC.ts_s), c)
        s_poles = [analysis.to_s_plane(z, SPEC.ts_s) for z in poles]
        assert all(-70 < sp.real < -30 and abs(sp.imag) < 35 for sp in s_poles), s_poles
