"""Stability margins of the discrete loop that runs, broken at the plant input.

The loop gain is ``L(z) = S(z) Bz(z) / (R(z) Az(z))``: the RST controller (float, or the
integer controller's exact coefficients, :func:`climbgen.codegen.analysis.quantized_rst`) times the
ZOH plant in counts per PWM.  It is evaluated on the unit circle ``z = exp(j w Ts)`` for
``0 < w <= pi/Ts``; crossings found on a log grid are refined by bisection, the modulus margin by golden-section
search (no scipy.optimize: its import alone would double the generation time).

* gain margins (dB): the factors ``k`` on the loop gain where ``k L = -1``; the nearest one
  above 1 (upper) and below 1 (lower: the loop needs at least that much gain), ``None`` where
  the Nyquist curve never crosses the negative real axis on that side;
* phase margin (deg) and delay margin (s and ticks, ``pm / wc``) at the gain crossovers (the
  smallest over all crossovers);
* modulus margin ``1/Ms = min |1 + L|``, the distance of the Nyquist curve from -1.

All numbers here are plain float arithmetic (no LAPACK), so the design data stay bit-identical.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Callable

import numpy as np

#: Points of the log frequency grid between W_LOW_FRACTION * pi/Ts and pi/Ts.
GRID_POINTS = 800
W_LOW_FRACTION = 1e-5


@dataclass(frozen=True)
class Loop:
    """Loop gain S Bz / (R Az) of one axis (polynomials in z, high powers first), Ts in s."""

    r: tuple[float, ...]
    s: tuple[float, ...]
    num: tuple[float, ...]
    den: tuple[float, ...]
    ts: float

    @cached_property
    def loop_num(self) -> np.ndarray:
        """S Bz."""
        return np.polymul(self.s, self.num)

    @cached_property
    def loop_den(self) -> np.ndarray:
        """R Az."""
        return np.polymul(self.r, self.den)

    def gain(self, w: np.ndarray) -> np.ndarray:
        """L(exp(j w Ts)) for frequencies w in rad/s."""
        z = np.exp(1j * np.asarray(w, dtype=float) * self.ts)
        return np.polyval(self.loop_num, z) / np.polyval(self.loop_den, z)

    def gain_at(self, w: float) -> complex:
        """L(exp(j w Ts)) at one frequency (plain complex arithmetic, Horner)."""
        z = cmath.exp(1j * w * self.ts)
        num = den = 0j
        for c in self.loop_num:
            num = num * z + float(c)
        for c in self.loop_den:
            den = den * z + float(c)
        return num / den

    def grid(self, points: int = GRID_POINTS) -> np.ndarray:
        """The log frequency grid, rad/s, ending exactly at the Nyquist frequency pi/Ts."""
        w_n = math.pi / self.ts
        return np.geomspace(W_LOW_FRACTION * w_n, w_n, points)


@dataclass(frozen=True)
class Margins:
    """Margins of one loop (dB, deg, s, ticks, dimensionless, rad/s); None: not finite.

    Without a gain crossover (not possible for this type-2 loop, whose gain is unbounded at
    low frequency) the phase and delay margins are infinite; design.json then holds null."""

    gain_margin_db: tuple[float | None, float | None]     # (lower, upper)
    phase_crossover_rad_s: tuple[float | None, float | None]
    phase_margin_deg: float
    crossover_rad_s: float
    delay_margin_s: float
    delay_margin_ticks: float
    modulus_margin: float
    modulus_rad_s: float

    @property
    def gain_factors(self) -> tuple[float, float]:
        """The stable interval of a factor on the loop gain, (0 or low, inf or high)."""
        lo, hi = self.gain_margin_db
        return (0.0 if lo is None else 10 ** (lo / 20), math.inf if hi is None else
                10 ** (hi / 20))

    def to_json(self, sig) -> dict[str, Any]:
        """design.json form, numbers rounded with ``sig(x, digits)``."""
        def opt(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else sig(x, 5)
        return {
            "gain_margin_db": [opt(x) for x in self.gain_margin_db],
            "phase_crossover_rad_s": [opt(x) for x in self.phase_crossover_rad_s],
            "phase_margin_deg": opt(self.phase_margin_deg),
            "crossover_rad_s": opt(self.crossover_rad_s),
            "delay_margin_s": opt(self.delay_margin_s),
            "delay_margin_ticks": opt(self.delay_margin_ticks),
            "modulus_margin": opt(self.modulus_margin),
            "modulus_rad_s": opt(self.modulus_rad_s),
        }


REFINE_STEPS = 52


def _refine(f: Callable[[float], float], a: float, b: float) -> float:
    """A root of ``f`` in [a, b] (signs differ at the ends), by bisection to float precision."""
    a, b = float(a), float(b)
    fa = f(a)
    for _ in range(REFINE_STEPS):
        m = 0.5 * (a + b)
        fm = f(m)
        if fm == 0.0:
            return m
        if (fm < 0.0) == (fa < 0.0):
            a, fa = m, fm
        else:
            b = m
    return 0.5 * (a + b)


def _minimize(f: Callable[[float], float], a: float, b: float) -> float:
    """The minimizer of a unimodal ``f`` on [a, b] (golden-section search)."""
    a, b = float(a), float(b)
    g = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(REFINE_STEPS):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return 0.5 * (a + b)


def _wrap_deg(x: float) -> float:
    """Angle in (-180, 180]."""
    y = math.fmod(x + 180.0, 360.0)
    if y <= 0.0:
        y += 360.0
    return y - 180.0


def margins(loop: Loop) -> Margins:
    """Gain, phase, delay and modulus margins of ``loop`` (see the module docstring)."""
    w = loop.grid()
    lw = loop.gain(w)
    mag = np.log(np.abs(lw))
    im = lw.imag

    # gain crossovers: |L| = 1
    wc_list = []
    for i in np.flatnonzero(np.sign(mag[:-1]) != np.sign(mag[1:])):
        wc_list.append(_refine(lambda x: math.log(abs(loop.gain_at(x))), w[i], w[i + 1]))
    pm_best, wc_best, dm_best = math.inf, math.nan, math.inf
    for wc in wc_list:
        pm = _wrap_deg(math.degrees(cmath.phase(loop.gain_at(wc))) + 180.0)
        dm = math.radians(pm) / wc if pm > 0 else 0.0
        if pm < pm_best:
            pm_best, wc_best = pm, wc
        dm_best = min(dm_best, dm)

    # phase crossovers: Im L = 0 with Re L < 0 (the Nyquist frequency is one if L(-1) < 0)
    crit: list[tuple[float, float]] = []
    for i in np.flatnonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0):
        x = _refine(lambda v: loop.gain_at(v).imag, w[i], w[i + 1])
        re = loop.gain_at(x).real
        if re < 0:
            crit.append((-1.0 / re, x))
    re_n = float(lw[-1].real)
    if re_n < 0:
        crit.append((-1.0 / re_n, float(w[-1])))
    above = [c for c in crit if c[0] > 1.0]
    below = [c for c in crit if c[0] < 1.0]
    hi = min(above) if above else None
    lo = max(below) if below else None

    # modulus margin: min |1 + L|
    d = np.abs(1.0 + lw)
    k = int(np.argmin(d))
    a, b = w[max(k - 1, 0)], w[min(k + 1, len(w) - 1)]
    wm = _minimize(lambda v: abs(1.0 + loop.gain_at(v)), a, b)
    mm = abs(1.0 + loop.gain_at(wm))
    if mm > d[k]:
        mm, wm = float(d[k]), float(w[k])

    return Margins(
        gain_margin_db=(None if lo is None else 20 * math.log10(lo[0]),
                        None if hi is None else 20 * math.log10(hi[0])),
        phase_crossover_rad_s=(None if lo is None else lo[1], None if hi is None else hi[1]),
        phase_margin_deg=pm_best if wc_list else math.inf,
        crossover_rad_s=wc_best,
        delay_margin_s=dm_best,
        delay_margin_ticks=dm_best / loop.ts,
        modulus_margin=mm,
        modulus_rad_s=wm,
    )
