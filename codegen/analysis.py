"""Closed-loop poles of the discrete designs, float and quantized, computed reproducibly.

A quadruple pole is ill-conditioned: a perturbation of 1e-16 in the polynomial moves it by about
1e-4.  LAPACK results may then differ in the fifth digit between machines, so the roots here are
computed with mpmath at 60 digits from polynomials built with plain float arithmetic, and the
generated files carry them rounded to 9 significant digits.
"""

from __future__ import annotations

import cmath
import math
from functools import lru_cache

import mpmath

from .discrete import DiscreteController, ZohPlant
from .fixedpoint import Realization

mpmath.mp.dps = 60


def _polymul(a: list[float], b: list[float]) -> list[float]:
    out = [0.0] * (len(a) + len(b) - 1)
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            out[i + j] += x * y
    return out


polymul = _polymul


def _polyadd(a: list[float], b: list[float]) -> list[float]:
    n = max(len(a), len(b))
    a = [0.0] * (n - len(a)) + list(a)
    b = [0.0] * (n - len(b)) + list(b)
    return [x + y for x, y in zip(a, b)]


def _roots(coeffs: list[float]) -> list[complex]:
    while coeffs and coeffs[0] == 0.0:
        coeffs = coeffs[1:]
    if len(coeffs) < 2:
        return []
    return list(_sorted_roots(tuple(coeffs)))


@lru_cache(maxsize=256)
def _sorted_roots(coeffs: tuple[float, ...]) -> tuple[complex, ...]:
    """Memoized: a generation asks for the same loop's poles several times (the plan search,
    then the report; both wheels of the paper's robot are the same loop)."""
    roots = mpmath.polyroots([mpmath.mpf(c) for c in coeffs], maxsteps=400, extraprec=400)
    return tuple(sort_poles([complex(r) for r in roots]))


def sort_poles(poles: list[complex]) -> list[complex]:
    """Deterministic order: ascending real part, then imaginary part."""
    return sorted(poles, key=lambda z: (round(z.real, 9), round(z.imag, 9)))


def float_poles(plant: ZohPlant, ctrl: DiscreteController) -> list[complex]:
    """Roots of Az R + Bz S for the unquantized discrete controller."""
    r, s, _ = float_rst(ctrl)
    return _roots(char_poly(plant, r, s))


def quantized_rst(q: Realization) -> tuple[list[float], list[float], list[float]]:
    """(R, S, T) of the integer controller's exact coefficients: ``R u = T r - S y``.

    The controller, written with the backward difference ``dy = (1 - 1/z) y``, is
    ``F (u - t0 e) = (F - Rq) u - z^-1 (z - 1) Hq y`` with ``F = (z - zo)^2``,
    ``F - Rq = lam (alpha (z - zo) + (1 - alpha) lam)`` and
    ``Hq = m0 F - (alpha g1 + (1 - alpha) g2)(z - zo) - (1 - alpha) lam g1``.  Multiplying out
    by ``z`` gives ``z Rq u = z t0 F r - (z t0 F + (z - 1) Hq) y``: R = z Rq (degree 3),
    S = z t0 F + (z - 1) Hq, T = z t0 F (high powers first; y, r in counts, u in PWM).
    """
    zo = 1.0 - q.lam
    f = [1.0, -2.0 * zo, zo * zo]
    f_minus_r = [q.lam * q.alpha, q.lam * (-q.alpha * zo + (1.0 - q.alpha) * q.lam)]
    rq = _polyadd(f, [-x for x in f_minus_r])
    g = q.alpha * q.gamma1 + (1.0 - q.alpha) * q.gamma2
    hq = _polyadd([q.m0 * x for x in f], [-g, g * zo - (1.0 - q.alpha) * q.lam * q.gamma1])
    zrq = _polymul([1.0, 0.0], rq)
    t = _polymul([q.t0, 0.0], f)
    sy = _polyadd(t, _polymul([1.0, -1.0], hq))
    return zrq, sy, t


def float_rst(ctrl: DiscreteController) -> tuple[list[float], list[float], list[float]]:
    """(R, S, T) of the unquantized discrete controller, high powers first."""
    r = [1.0, -(1.0 + ctrl.zc), ctrl.zc]
    t = [ctrl.t0, -2.0 * ctrl.t0 * ctrl.zo, ctrl.t0 * ctrl.zo * ctrl.zo]
    s = _polyadd(t, _polymul([1.0, -1.0], [ctrl.m0, ctrl.m1]))
    return r, s, t


def char_poly(plant: ZohPlant, r: list[float], s: list[float]) -> list[float]:
    """The loop polynomial ``R Az + S Bz``."""
    return _polyadd(_polymul(list(plant.den), r), _polymul(list(plant.num), s))


def quantized_char_poly(plant: ZohPlant, q: Realization) -> list[float]:
    """Characteristic polynomial of the loop with the integer controller's exact coefficients.

    With (R, S, T) of :func:`quantized_rst` and the plant ``Az y = Bz u`` the loop polynomial
    is ``R Az + S Bz`` (degree 5).
    """
    r, s, _ = quantized_rst(q)
    return _polyadd(_polymul(r, list(plant.den)), _polymul(s, list(plant.num)))


def quantized_poles(plant: ZohPlant, q: Realization) -> list[complex]:
    """Closed-loop poles with the quantized controller (5: the 4 design poles and one near 0)."""
    return _roots(quantized_char_poly(plant, q))


def to_s_plane(z: complex, ts: float) -> complex:
    """Map a z-plane pole to the s-plane, s = ln(z)/Ts."""
    if z == 0:
        return complex(-math.inf, 0.0)
    return cmath.log(z) / ts


def as_pairs(poles: list[complex], digits: int = 9) -> list[list[float]]:
    """[[re, im], ...] rounded to ``digits`` significant digits (for JSON)."""
    return [[sig(p.real, digits), sig(p.imag, digits)] for p in poles]


def sig(x: float, digits: int = 9) -> float:
    """Round to ``digits`` significant digits; tiny values (|x| < 1e-12) become 0."""
    if abs(x) < 1e-12 or not math.isfinite(x):
        return 0.0 if abs(x) < 1e-12 else x
    return float(f"{x:.{digits}g}")
