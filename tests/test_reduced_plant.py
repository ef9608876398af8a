"""The one reduced-plant simulator (codegen/models/reduced_plant.py) against scipy's exact ZOH."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import cont2discrete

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
