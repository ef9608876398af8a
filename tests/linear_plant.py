"""The reduced linear plant A/(s(s+B)) with exact ZOH and a quantizing encoder, for tests."""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from climbgen.codegen.config import AxisSpec


class LinearWheel:
    """theta'' = A (u - load) - B theta'; u in PWM fraction, load in PWM-equivalent units."""

    def __init__(self, axis: AxisSpec, ts: float, offset_counts: int = 0) -> None:
        m = np.zeros((3, 3))
        m[0, 1] = 1.0
        m[1, 1] = -axis.B
        m[1, 2] = axis.A
        e = expm(m * ts)
        self.ad, self.bd = e[:2, :2], e[:2, 2]
        self.x = np.zeros(2)
        self.kc = axis.counts_per_rev / (2.0 * math.pi)
        self.offset = offset_counts

    def counts(self) -> int:
        return self.offset + math.floor(self.x[0] * self.kc + 1e-9)

    def step(self, u: float, load: float = 0.0) -> None:
        self.x = self.ad @ self.x + self.bd * (u - load)


def run(model, wheel: LinearWheel, ref_counts_q4: int, n: int, load: float = 0.0):
    """Closed loop for n ticks; returns (counts relative to the offset, commands in Q14)."""
    ys, us = [], []
    for _ in range(n):
        y = wheel.counts()
        u = model.step(ref_counts_q4, y)
        wheel.step(u / 16384.0, load)
        ys.append(y - wheel.offset)
        us.append(u)
    return np.array(ys), np.array(us)
