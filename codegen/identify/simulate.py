"""The reduced plant of the paper's section 3.4, simulated sample by sample.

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

applied from ``t_k`` to ``t_k + Ts``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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


def _step(x: float, v: float, u: float, k: float, b: float, p: ReducedPlant, ts: float,
          e_ts: float, g_ts: float) -> tuple[float, float]:
    """One sample of length ts with u held: returns (x, v) at its end (counts, counts/s)."""
    if v == 0.0:
        if u > p.fs_pos:
            c = k * (u - p.fc_pos) / b
        elif u < -p.fs_neg:
            c = k * (u + p.fc_neg) / b
        else:
            return x, 0.0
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
    if u > p.fs_pos:
        c = k * (u - p.fc_pos) / b
    elif u < -p.fs_neg:
        c = k * (u + p.fc_neg) / b
    else:
        return x, 0.0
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
    k = plant.A * counts_per_rev / (2.0 * math.pi)
    b = max(plant.B, MIN_B)
    fp, fn = plant.fs_pos, plant.fs_neg
    e_ts = math.exp(-b * ts)
    g_ts = -math.expm1(-b * ts) / b
    n = len(ref_counts)
    xs = [0.0] * n
    us = [0.0] * n
    x, v = float(x0), 0.0
    floor = math.floor
    for i, r in enumerate(ref_counts.tolist()):
        xs[i] = x
        u = kp * (r - floor(x + 0.5))
        u = 1.0 if u > 1.0 else -1.0 if u < -1.0 else u
        us[i] = u
        if v == 0.0 and -fn <= u <= fp:
            continue
        x, v = _step(x, v, u, k, b, plant, ts, e_ts, g_ts)
    return np.asarray(xs), np.asarray(us)


def open_loop(plant: ReducedPlant, u: np.ndarray, x0: float, counts_per_rev: int,
              ts: float) -> np.ndarray:
    """Position (counts, continuous) at every sample for a logged open-loop command u."""
    k = plant.A * counts_per_rev / (2.0 * math.pi)
    b = max(plant.B, MIN_B)
    e_ts = math.exp(-b * ts)
    g_ts = -math.expm1(-b * ts) / b
    xs = [0.0] * len(u)
    x, v = float(x0), 0.0
    for i, ui in enumerate(np.clip(u, -1.0, 1.0).tolist()):
        xs[i] = x
        x, v = _step(x, v, ui, k, b, plant, ts, e_ts, g_ts)
    return np.asarray(xs)
