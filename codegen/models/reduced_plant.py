"""The reduced plant of the paper's section 3.4, simulated sample by sample: the one
reduced-plant simulator (identification's fits, the tests' linear wheel, the PIL vectors'
fallback plant).

Plant, in encoder counts ``x`` (continuous) and PWM fraction ``u``::

    x'' = K (u - F(x', u)) - B x',        K = A * counts_per_rev / (2 pi)

with the friction of eq. (12) as the only nonlinearity: a wheel at rest stays at rest while
``-fs_neg <= u <= fs_pos`` (the static-friction dead zone on ``u``); once moving, a constant
(Coulomb) friction opposes the motion (``F = fc_pos`` moving forward, ``-fc_neg`` moving
backward) until the speed reaches zero again, where the wheel sticks unless ``u`` is outside the
dead zone.  The paper's reduced model is ``fc = fs``: while ``u`` and the speed have the same
sign that is exactly a dead zone on ``u`` (the Simulink block of its Figure 5(a)); unlike that
block it also brakes a wheel that is being reversed, as a friction torque does.

Between samples ``u`` is held (zero-order hold) and the linear part is integrated in closed
form; a stop inside a sample is located exactly (``x' = 0``) and the rest of the sample is
integrated from there.  The closed loop is the identification experiment's P controller::

    count_k = round(x_k),   u_k = clip(kp * (ref_counts_k - count_k), -1, 1)

applied from ``t_k`` to ``t_k + Ts``.  :class:`ReducedWheel` steps one wheel (with an
encoder) one sample at a time for any controller (:func:`run`); without friction it is the
exact ZOH of A/(s(s+B)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

#: Smallest plant pole B (1/s) the closed-form step formulas are used with.
MIN_B = 1e-6


@dataclass(frozen=True)
class ReducedPlant:
    """Parameters of the reduced model, in the units of the log.

    Attributes:
        A: gain, rad/s^2 per unit PWM.
        B: pole, 1/s (> 0).
        fs_pos, fs_neg: static friction (breakaway |u|) forward / backward, PWM fraction.
        fc_pos, fc_neg: friction of a moving wheel forward / backward, PWM fraction.
    """

    A: float
    B: float
    fs_pos: float
    fs_neg: float
    fc_pos: float
    fc_neg: float

    @classmethod
    def paper(cls, A: float, B: float, f_pos: float, f_neg: float) -> "ReducedPlant":
        """The paper's model: the same friction at rest and in motion."""
        return cls(A, B, f_pos, f_neg, f_pos, f_neg)


def _advance(x: float, v: float, c: float, b: float, t: float) -> tuple[float, float]:
    """Exact solution of x'' = b (c - x') after time t: (position, speed)."""
    e = math.exp(-b * t)
    g = -math.expm1(-b * t) / b
    return x + c * t + (v - c) * g, c + (v - c) * e


def _drive(u: float, k: float, b: float, p: ReducedPlant) -> float:
    """The final speed c (counts/s) that ``u`` drives a wheel at rest towards; 0 inside the
    static-friction dead zone."""
    if u > p.fs_pos:
        return k * (u - p.fc_pos) / b
    if u < -p.fs_neg:
        return k * (u + p.fc_neg) / b
    return 0.0


def _step(x: float, v: float, u: float, k: float, b: float, p: ReducedPlant, ts: float,
          e_ts: float, g_ts: float) -> tuple[float, float]:
    """One sample of length ts with u held: returns (x, v) at its end (counts, counts/s)."""
    if v == 0.0:
        c = _drive(u, k, b, p)
        if c == 0.0:
            return x, 0.0
        v1 = c - c * e_ts
        if (c > 0.0) == (u > 0.0):
            return x + c * ts + (-c) * g_ts, v1
        return x, 0.0  # kinetic friction above static: it stops at once
    c = k * (u - p.fc_pos) / b if v > 0.0 else k * (u + p.fc_neg) / b
    v1 = c + (v - c) * e_ts
    if (v > 0.0 and v1 > 0.0) or (v < 0.0 and v1 < 0.0):
        return x + c * ts + (v - c) * g_ts, v1
    # The speed reaches zero inside the sample: at e^{-b t} = -c / (v - c).
    t_stop = -math.log(-c / (v - c)) / b
    t_stop = min(max(t_stop, 0.0), ts)
    x, _ = _advance(x, v, c, b, t_stop)
    rest = ts - t_stop
    c = _drive(u, k, b, p)
    if rest <= 0.0 or c == 0.0 or (c > 0.0) != (u > 0.0):
        return x, 0.0
    return _advance(x, 0.0, c, b, rest)


def closed_loop(plant: ReducedPlant, ref_counts: np.ndarray, x0: float, kp: float,
                counts_per_rev: int, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Simulate the P-controlled experiment from rest at x0 (counts).

    Args:
        plant: the reduced model.
        ref_counts: reference at every sample, counts (float).
        x0: initial position, counts (the first logged count).
        kp: proportional gain, PWM per count.
        counts_per_rev: encoder counts per wheel revolution.
        ts: sample time, s.

    Returns:
        (x, u): the continuous position in counts at every sample instant (before the sample's
        command is applied) and the command applied from that instant, PWM fraction.
    """
    us: list[float] = []
    xs = _simulate(plant, ref_counts.tolist(), x0, kp, counts_per_rev, ts, us)
    return xs, np.array(us)


def open_loop(plant: ReducedPlant, u: np.ndarray, x0: float, counts_per_rev: int,
              ts: float) -> np.ndarray:
    """Position (counts, continuous) at every sample for a logged open-loop command u."""
    return _simulate(plant, np.clip(u, -1.0, 1.0).tolist(), x0, None, counts_per_rev, ts, [])


def _simulate(plant: ReducedPlant, seq: list[float], x0: float, kp: float | None,
              counts_per_rev: int, ts: float, us: list[float]) -> np.ndarray:
    """From rest at x0 (counts): x at every sample under u = the P law on the reference ``seq``
    (counts) with gain ``kp``, appended to ``us``; with ``kp`` None, u = ``seq`` (PWM)."""
    k = plant.A * counts_per_rev / (2.0 * math.pi)
    b = max(plant.B, MIN_B)
    fp, fn = plant.fs_pos, plant.fs_neg
    fcp, fcn = plant.fc_pos, plant.fc_neg
    e_ts = math.exp(-b * ts)
    g_ts = -math.expm1(-b * ts) / b
    closed = kp is not None
    xs: list[float] = []
    put_x, put_u = xs.append, us.append
    x, v = float(x0), 0.0
    floor = math.floor
    for u in seq:
        put_x(x)
        if closed:
            u = kp * (u - floor(x + 0.5))
            u = 1.0 if u > 1.0 else -1.0 if u < -1.0 else u
            put_u(u)
        # A moving wheel that keeps its direction (nearly every sample) and a wheel at rest in
        # the dead zone: _step's own operations in the same order, inlined.
        if v > 0.0:
            c = k * (u - fcp) / b
            d = v - c
            v1 = c + d * e_ts
            if v1 > 0.0:
                x, v = x + c * ts + d * g_ts, v1
                continue
        elif v < 0.0:
            c = k * (u + fcn) / b
            d = v - c
            v1 = c + d * e_ts
            if v1 < 0.0:
                x, v = x + c * ts + d * g_ts, v1
                continue
        elif v == 0.0 and -fn <= u <= fp:
            continue
        x, v = _step(x, v, u, k, b, plant, ts, e_ts, g_ts)
    return np.array(xs)


class ReducedWheel:
    """One wheel of the reduced model, stepped one sample at a time, with its encoder.

    ``theta'' = A (u - load) - B theta'`` (rad, u and load in PWM fraction), the command held
    over each sample of ``ts`` seconds and integrated in closed form: with the friction of
    ``plant`` by :func:`_step` (B at least :data:`MIN_B`), without friction as the exact ZOH of
    A/(s(s+B)) for any B >= 0 (series where B ts is small, so B = 0 is the double integrator).
    The encoder reads ``offset_counts + floor(theta counts_per_rev / 2 pi)`` (+ 1e-9 counts,
    so that a position exactly on a count reads as that count).
    """

    def __init__(self, plant: ReducedPlant, counts_per_rev: int, ts: float,
                 offset_counts: int = 0) -> None:
        self.plant, self.ts, self.offset = plant, ts, offset_counts
        self.kc = counts_per_rev / (2.0 * math.pi)
        self.k = plant.A * self.kc
        self.friction = any((plant.fs_pos, plant.fs_neg, plant.fc_pos, plant.fc_neg))
        self.b = max(plant.B, MIN_B) if self.friction else plant.B
        bt = self.b * ts
        self.e_ts = math.exp(-bt)
        self.g_ts = -math.expm1(-bt) / self.b if self.b > 0 else ts      # int_0^ts e^-bt
        # int_0^ts g(t) dt = (ts - g_ts) / b, by its series where that difference cancels
        self.h_ts = (ts - self.g_ts) / self.b if bt > 1e-3 else \
            ts * ts * (0.5 - bt / 6.0 + bt * bt / 24.0)
        self.x, self.v = 0.0, 0.0     # position (counts, continuous) and speed (counts/s)

    @classmethod
    def linear(cls, A: float, B: float, counts_per_rev: int, ts: float,
               offset_counts: int = 0) -> "ReducedWheel":
        """The frictionless wheel A/(s(s+B))."""
        return cls(ReducedPlant.paper(A, B, 0.0, 0.0), counts_per_rev, ts, offset_counts)

    @classmethod
    def of_axis(cls, axis: Any, ts: float, offset_counts: int = 0) -> "ReducedWheel":
        """The frictionless wheel of an axis (``A``, ``B``, ``counts_per_rev``: an AxisSpec)."""
        return cls.linear(axis.A, axis.B, axis.counts_per_rev, ts, offset_counts)

    @property
    def angle_rad(self) -> float:
        """The wheel angle since the start, rad."""
        return self.x / self.kc

    def counts(self) -> int:
        """The encoder reading, counts."""
        return self.offset + math.floor(self.x + 1e-9)

    def step(self, u: float, load: float = 0.0) -> None:
        """Hold ``u - load`` (PWM fraction) for one sample."""
        if self.friction:
            self.x, self.v = _step(self.x, self.v, u - load, self.k, self.b, self.plant,
                                   self.ts, self.e_ts, self.g_ts)
            return
        f = self.k * (u - load)
        self.x, self.v = self.x + self.v * self.g_ts + f * self.h_ts, \
            self.v * self.e_ts + f * self.g_ts


class Controller(Protocol):
    """What :func:`run` closes the loop with: one command (Q14) per (reference Q4, counts)."""

    def step(self, ref_q4: int, pos: int) -> int: ...


def run(controller: Controller, wheel: ReducedWheel, ref_counts_q4: int, n: int,
        load: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Closed loop for n samples; returns (counts relative to the offset, commands in Q14)."""
    ys, us = [], []
    for _ in range(n):
        y = wheel.counts()
        u = controller.step(ref_counts_q4, y)
        wheel.step(u / 16384.0, load)
        ys.append(y - wheel.offset)
        us.append(u)
    return np.array(ys), np.array(us)
