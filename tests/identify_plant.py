"""A compact nonlinear wheel plant that writes identification logs, for tests/test_identify.py.

It is deliberately *not* the reduced model the fit uses:

* integrated with ``substeps`` sub-samples per controller sample, friction evaluated per
  sub-sample (stick-slip located per sub-sample);
* Stribeck friction: ``sgn(w) (Fc + (Fs - Fc) exp(-|w| / vs))`` while moving, static friction
  ``Fs`` at rest, both per direction (``fs_pos``/``fs_neg``, ``fc_pos``/``fc_neg``);
* optional first-order electrical lag ``tau_e`` between the PWM and the torque;
* optional position-dependent load ``load_amp * sin(theta)`` (PWM; an unbalanced wheel, which
  the reduced model cannot represent) and a hard stop at ``stop_rad`` (a blocked wheel);
* random torque disturbance (``torque_noise``, PWM fraction, white per sub-sample);
* PWM quantized to ``1/pwm_top``;
* encoder with a random phase (the wheel starts anywhere inside a count), quantized to
  ``counts_per_rev``, and random +-1 count glitches (``glitch_prob`` per sample).

Units follow the log: rad, rad/s, PWM fraction in [-1, 1]; A in rad/s^2 per PWM, B in 1/s.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Wheel:
    """True parameters of one simulated wheel (the fit never sees these)."""

    A: float
    B: float
    fs_pos: float
    fs_neg: float
    fc_pos: float | None = None
    fc_neg: float | None = None
    vs: float = 0.05
    tau_e: float = 0.0
    torque_noise: float = 0.0
    glitch_prob: float = 0.0
    load_amp: float = 0.0
    stop_rad: float | None = None
    pwm_top: int = 799
    counts_per_rev: int = 1200
    substeps: int = 8


class _Sim:
    """State of the nonlinear plant; one call of :meth:`sample` is one controller period."""

    def __init__(self, w: Wheel, ts: float, rng: np.random.Generator) -> None:
        self.w, self.ts, self.rng = w, ts, rng
        self.theta = 0.0
        self.omega = 0.0
        self.torque_u = 0.0  # lagged command (PWM) when tau_e > 0
        self.delta = 2.0 * math.pi / w.counts_per_rev
        self.phase = float(rng.uniform(0.0, 1.0))
        self.fc_pos = w.fs_pos if w.fc_pos is None else w.fc_pos
        self.fc_neg = w.fs_neg if w.fc_neg is None else w.fc_neg
        # Per sub-sample constants (the same expressions sample() would evaluate every time).
        self.h = h = ts / w.substeps
        self.lag = -math.expm1(-h / w.tau_e) if w.tau_e > 0.0 else 0.0
        self.e_h = math.exp(-w.B * h)
        self.g_h = -math.expm1(-w.B * h)
        self.quiet = [0.0] * w.substeps

    def count(self) -> int:
        """The encoder reading (with glitches)."""
        c = math.floor(self.theta / self.delta + self.phase)
        if self.w.glitch_prob and self.rng.uniform() < self.w.glitch_prob:
            c += 1 if self.rng.uniform() < 0.5 else -1
        return c

    def sample(self, u: float) -> None:
        """Advance one controller period with the PWM command u held."""
        w = self.w
        a, b, fs_pos, fs_neg, vs = w.A, w.B, w.fs_pos, w.fs_neg, w.vs
        fc_pos, fc_neg = self.fc_pos, self.fc_neg
        h, lag, e, g_h = self.h, self.lag, self.e_h, self.g_h
        lagged, load, stop = w.tau_e > 0.0, w.load_amp, w.stop_rad
        exp = math.exp
        theta, om, tu = self.theta, self.omega, self.torque_u
        noise = (self.rng.normal(0.0, w.torque_noise, w.substeps).tolist() if w.torque_noise
                 else self.quiet)
        for n in noise:
            if lagged:
                tu += (u - tu) * lag
                drive = tu + n
            else:
                drive = u + n
            if load:
                drive -= load * math.sin(theta)
            if om == 0.0:
                if drive > fs_pos:
                    net = drive - fs_pos
                elif drive < -fs_neg:
                    net = drive + fs_neg
                else:
                    continue
            elif om > 0.0:
                net = drive - (fc_pos + (fs_pos - fc_pos) * exp(-om / vs))
            else:
                net = drive + (fc_neg + (fs_neg - fc_neg) * exp(om / vs))
            c = a * net / b
            om1 = c + (om - c) * e
            if om != 0.0 and (om > 0.0) != (om1 > 0.0):
                t = -math.log(-c / (om - c)) / b
                theta += c * t + (om - c) * (-math.expm1(-b * t)) / b
                om = 0.0
                continue
            theta += c * h + (om - c) * g_h / b
            om = om1
            if stop is not None and theta > stop:
                theta, om = stop, 0.0
        self.theta, self.omega, self.torque_u = theta, om, tu


def _pwm(w: Wheel, u: float) -> float:
    u = min(1.0, max(-1.0, u))
    return round(u * w.pwm_top) / w.pwm_top


def step_log(w: Wheel, steps_rad: list[float], hold_s: float, kp: float = 0.005,
             ts: float = 0.001, seed: int = 0, settle_s: float = 0.05) -> np.ndarray:
    """Closed-loop P experiment: rows (t, ref, pos, u); each step held hold_s."""
    rng = np.random.default_rng(seed)
    sim = _Sim(w, ts, rng)
    c0 = sim.count()
    refs: list[float] = []
    level = 0.0
    refs += [0.0] * int(round(settle_s / ts))
    for s in steps_rad:
        level += s
        refs += [level] * int(round(hold_s / ts))
    rows = []
    cpr_rad = w.counts_per_rev / (2.0 * math.pi)
    for k, r in enumerate(refs):
        c = sim.count() - c0
        u = _pwm(w, kp * (r * cpr_rad - c))
        rows.append((k * ts, r, c / cpr_rad, u))
        sim.sample(u)
    return np.array(rows).reshape(len(refs), 4)


def ramp_log(w: Wheel, rate: float, peak: float, ts: float = 0.001, seed: int = 0,
             settle_s: float = 0.2, coast_s: float = 1.0,
             directions: tuple[int, ...] = (1, -1)) -> np.ndarray:
    """Open-loop experiment: per direction, ramp |u| from 0 to peak at `rate` PWM/s, then u = 0
    for coast_s (the wheel coasts to rest).  ref column 0."""
    rng = np.random.default_rng(seed)
    sim = _Sim(w, ts, rng)
    c0 = sim.count()
    ramp = np.arange(int(round(peak / rate / ts))) * rate * ts
    parts = [np.zeros(int(round(settle_s / ts)))]
    for s in directions:
        parts += [s * ramp, np.zeros(int(round(coast_s / ts)))]
    u_seq = np.concatenate(parts)
    rows = []
    cpr_rad = w.counts_per_rev / (2.0 * math.pi)
    for k, u_cmd in enumerate(u_seq.tolist()):
        u = _pwm(w, u_cmd)
        rows.append((k * ts, 0.0, (sim.count() - c0) / cpr_rad, u))
        sim.sample(u)
    return np.array(rows).reshape(len(u_seq), 4)


def to_csv(rows: np.ndarray) -> str:
    """The log as CSV text with the header t,ref,pos,u."""
    buf = io.StringIO()
    buf.write("t,ref,pos,u\n")
    for t, r, p, u in rows.tolist():
        buf.write(f"{t:.6f},{r:.9g},{p:.12g},{u:.9g}\n")
    return buf.getvalue()
