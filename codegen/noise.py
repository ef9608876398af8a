"""Command noise from encoder quantization, through the closed loop (analytic).

The encoder reports ``y + n`` with ``n`` the quantization error, modelled as white and uniform
in [-1/2, 1/2] count (variance 1/12).  From ``n`` to the command the closed loop is
``H(z) = -S Az / (R Az + S Bz)``; with its impulse response ``h`` (PWM per count):

* RMS of u: ``sqrt(sum h^2 / 12)``;
* peak of u: ``sum |h| / 2``, the largest |u| any error sequence within +-1/2 count can cause;
* RMS after removing the centred moving average over MA_WINDOW_S (what ``climbgen sim`` measures
  as ``u_noise_rms``): the same with ``h`` replaced by ``h - MA(h)``.
"""

from __future__ import annotations

import math

import numpy as np

from .analysis import char_poly, polymul
from .discrete import ZohPlant

#: Length of the moving average that separates noise from the commanded motion, s.
MA_WINDOW_S = 0.02


def window(ts: float) -> int:
    """Odd number of ticks of the centred moving average (about MA_WINDOW_S)."""
    return 2 * int(round(MA_WINDOW_S / ts / 2.0)) + 1


def centred_residual(x: np.ndarray, n: int) -> np.ndarray:
    """``x`` minus its centred n-point moving average, on the samples where the window fits."""
    x = np.asarray(x, dtype=float)
    if len(x) < n:
        return np.zeros(0)
    return x[n // 2: len(x) - n // 2] - np.convolve(x, np.ones(n) / n, mode="valid")


def filter_response(num: list[float], den: list[float], x: np.ndarray) -> np.ndarray:
    """Output of ``num(z)/den(z)`` (high powers first, causal) for the input ``x``, from rest.

    Direct form in plain float arithmetic, like scipy.signal.lfilter (whose import alone costs
    more than the design takes).
    """
    num = [0.0] * (len(den) - len(num)) + list(num)
    b = [c / den[0] for c in num]
    a = [c / den[0] for c in den[1:]]
    xs = [float(v) for v in x]
    y = [0.0] * len(xs)
    for k in range(len(xs)):
        acc = 0.0
        for i, bi in enumerate(b):
            if k - i >= 0:
                acc += bi * xs[k - i]
        for i, ai in enumerate(a):
            if k - 1 - i >= 0:
                acc -= ai * y[k - 1 - i]
        y[k] = acc
    return np.asarray(y)


def impulse(plant: ZohPlant, r: list[float], s: list[float], ticks: int) -> np.ndarray:
    """Impulse response (PWM per count) from the position error to u, ``ticks`` samples."""
    num = [-x for x in polymul(s, list(plant.den))]
    den = char_poly(plant, r, s)
    num = [0.0] * (len(den) - len(num)) + num
    b = [c / den[0] for c in num]
    a = [c / den[0] for c in den[1:]]
    h: list[float] = []
    for k in range(ticks):           # h[k] = b[k] - sum_i a[i] h[k-1-i]
        acc = b[k] if k < len(b) else 0.0
        for ai, hi in zip(a, reversed(h[-len(a):])):
            acc -= ai * hi
        h.append(acc)
    return np.asarray(h)


def command_noise(plant: ZohPlant, r: list[float], s: list[float], ts: float, pole: float,
                  pwm_top: int) -> dict[str, float]:
    """RMS and peak of u from +-1/2 count quantization, in PWM fraction and PWM steps."""
    ticks = max(2000, int(80.0 / (abs(pole) * ts)))
    h = impulse(plant, r, s, ticks)
    n = window(ts)
    hp = centred_residual(np.concatenate([np.zeros(n - 1), h, np.zeros(n - 1)]), n)
    rms = math.sqrt(float(np.dot(h, h)) / 12.0)
    rms_hp = math.sqrt(float(np.dot(hp, hp)) / 12.0)
    peak = 0.5 * float(np.sum(np.abs(h)))
    return {
        "rms_pwm": rms, "peak_pwm": peak, "rms_hp_pwm": rms_hp,
        "rms_pwm_steps": rms * pwm_top, "peak_pwm_steps": peak * pwm_top,
        "ma_window_ticks": n,
    }
