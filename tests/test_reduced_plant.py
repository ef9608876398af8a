"""The one reduced-plant simulator (codegen/models/reduced_plant.py) against scipy's exact ZOH,
and its sample loops against the one-sample step."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import cont2discrete

from climbgen.codegen.models import reduced_plant as rp
from climbgen.codegen.models.reduced_plant import ReducedWheel

TS = 0.001


@settings(max_examples=30, deadline=None, database=None)
@given(a=st.floats(10, 1000), b=st.sampled_from([0.0, 0.5, 11.0, 13.0, 60.0]),
       load=st.floats(-0.5, 0.5), offset=st.integers(-2**31, 2**31 - 1),
       seed=st.integers(0, 2**16))
def test_frictionless_wheel_is_the_zoh_of_the_reduced_model(a: float, b: float, load: float,
                                                           offset: int, seed: int) -> None:
    """theta'' = A (u - load) - B theta' with u held per sample: the state-space ZOH of scipy
    (B = 0 within the 1e-6 relative of MIN_B), and the encoder is offset + floor(counts)."""
    cpr = 1200
    ad, bd, _, _, _ = cont2discrete((np.array([[0.0, 1.0], [0.0, -b]]), np.array([[0.0], [a]]),
                                     np.eye(2), np.zeros((2, 1))), TS, method="zoh")
    u = np.random.default_rng(seed).uniform(-1, 1, 400)
    u[::7] = 0.0
    wheel = ReducedWheel.linear(a, b, cpr, TS, offset)
    x = np.zeros(2)
    for uk in u:
        wheel.step(float(uk), load)
        x = ad @ x + bd[:, 0] * (uk - load)
        assert math.isclose(wheel.angle_rad, x[0], rel_tol=1e-6, abs_tol=1e-9)
    assert abs(wheel.counts() - offset - x[0] * cpr / (2 * math.pi)) <= 1.0


def _reference(plant: rp.ReducedPlant, seq: np.ndarray, x0: float, kp: float | None,
               cpr: int) -> tuple[np.ndarray, np.ndarray]:
    """closed_loop / open_loop written plainly: every sample through rp._step."""
    k = plant.A * cpr / (2.0 * math.pi)
    b = max(plant.B, rp.MIN_B)
    e_ts, g_ts = math.exp(-b * TS), -math.expm1(-b * TS) / b
    x, v, xs, us = float(x0), 0.0, [], []
    for r in seq.tolist():
        xs.append(x)
        u = r if kp is None else min(1.0, max(-1.0, kp * (r - math.floor(x + 0.5))))
        us.append(u)
        x, v = rp._step(x, v, u, k, b, plant, TS, e_ts, g_ts)
    return np.array(xs), np.array(us)


@settings(max_examples=40, deadline=None, database=None)
@given(a=st.floats(5, 2000), b=st.sampled_from([0.0, 1e-9, 0.5, 11.0, 60.0]),
       fs=st.tuples(st.floats(0, 0.3), st.floats(0, 0.3)),
       kinetic=st.tuples(st.floats(0.3, 1.5), st.floats(0.3, 1.5)),
       kp=st.floats(0.0005, 0.05), x0=st.floats(-3, 3), seed=st.integers(0, 2**16))
def test_sample_loops_are_the_one_sample_step(a: float, b: float, fs: tuple[float, float],
                                              kinetic: tuple[float, float], kp: float,
                                              x0: float, seed: int) -> None:
    """closed_loop and open_loop (the moving wheel stepped inline) give the bits of stepping
    rp._step every sample: friction at rest and in motion, kinetic above static, reversals."""
    plant = rp.ReducedPlant(a, b, fs[0], fs[1], fs[0] * kinetic[0], fs[1] * kinetic[1])
    rng = np.random.default_rng(seed)
    ref = np.repeat(np.cumsum(rng.normal(0, 300, 6)), rng.integers(20, 300, 6))
    x, u = rp.closed_loop(plant, ref, x0, kp, 1200, TS)
    want_x, want_u = _reference(plant, ref, x0, kp, 1200)
    assert x.tobytes() == want_x.tobytes() and u.tobytes() == want_u.tobytes()
    cmd = np.concatenate([rng.uniform(-1.5, 1.5, 200), np.zeros(100), np.linspace(0, 0.4, 200)])
    got = rp.open_loop(plant, cmd, x0, 1200, TS)
    assert got.tobytes() == _reference(plant, np.clip(cmd, -1, 1), x0, None, 1200)[0].tobytes()
