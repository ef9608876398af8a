"""Design data of the integer Bezier trajectory generator (``trajectory.c``), with its proofs.

What the firmware computes
--------------------------
A move goes from the previous target ``P0`` to ``P1 = P0 + D`` (counts, ``|D| <= 2^20``) in
``N`` ticks (``1 <= N <= max_ticks``, at most 60 s and at most 65535 ticks).  At tick ``k``
(``tau = k / N``) the exact references are, in Q4 counts (1/16 count)::

    theta*(k)   = 16 P0 + 16 D s(tau)
    theta_ref(k) = 16 P0 + 16 D (s + 2a s' + a^2 s'')(tau),   a = alpha / (N Ts) = A / N

with ``s`` the 10th-order (``tau^5 (252 - 1050 tau + ...)``) or 5th-order
(``10 tau^3 - 15 tau^4 + 6 tau^5``) polynomial, ``A = alpha / Ts = -1 / (pole Ts)`` in ticks and
``'`` the derivative in tau.  At ``k = 0`` and ``k = N`` both are exact by construction
(``s(0) = 0``, ``s(1) = 1``, ``s'`` and ``s''`` vanish at both ends), so a move starts and ends
*exactly* on its targets; in between they are evaluated as follows.

Time variable.  ``sigma = ceil(log2 N)`` and ``v = (2k - N) 2^(16 - sigma)``: an exact integer,
``|v| < 2^16`` for ``0 < k < N``, advanced by the constant ``2^(17 - sigma)`` per tick.  With
``y = 2 tau - 1 = rho v / 2^16`` and ``rho = 2^sigma / N`` in ``[1, 2)``, the polynomial is taken
in the centred variable y, where it is well conditioned (Horner intermediates stay below
1.86 max|s| for order 10, against 1800 in the tau basis):
``s = sum e_j y^j`` with ``eps_j = 2^10 e_j`` integers (:func:`centred_coefficients`).

Per-move coefficients (computed once, in the tick that starts the move, where the output is the
exact start value and no polynomial is evaluated)::

    X_j = D eps_j rho^j                    (Q14 in units of 2^-6 Q4 LSB, int64)
    C*_j = round(X_j)                      theta* coefficients
    Cr_j = round(X_j + (4A / 2^sigma)(j+1) X_{j+1} + (4A^2 / 2^2sigma)(j+1)(j+2) X_{j+2})

(the second line is ``D rho^j (eps_j + 4a (j+1) eps_{j+1} + 4a^2 (j+1)(j+2) eps_{j+2})``, the
y-coefficients of ``s + 2a s' + a^2 s''``, because ``a rho^j = A rho^(j+1) / 2^sigma``).
``rho^j`` is a 64-bit mantissa with an exponent (relative error below ``(j + 1) 2^-62``),
``4A`` and ``4A^2`` are 63-bit mantissas ``a1 / 2^a1_shift``, ``a2 / 2^a2_shift``.

Per tick: Horner ``b = C_deg; b = C_j + sgn(v) floor(b |v| / 2^16)`` on int64, every product
built from three 16 x 16 -> 32 partial products, then ``round(b / 2^6)`` is the Q4 offset, added
modulo 2^32 to ``16 P0`` (references wrap like positions do).

What is guaranteed (checked here for every N, proven below)
-----------------------------------------------------------
Let ``x`` be the exact real value (Q4 LSB) and ``q`` the returned integer.  Before the final
rounding the error is below ``sum_j (1/2 + setup_j) + deg`` units of 2^-6 LSB (each coefficient is
rounded to within 1/2 plus a setup error ``setup_j`` of order 1e-3, each Horner product is off by
less than one unit, and every error reaches the output multiplied by ``|y|^j <= 1``); this is below
``PRE_ROUND_LIMIT_ULP = 32`` units, i.e. below 1/2 LSB, for every accepted move.  Hence
``|q - x| < 1`` LSB: ``q`` is ``floor(x)`` or ``ceil(x)`` (a faithful rounding), and ``q == x``
whenever x is an integer.  This holds for theta* for every move, and for theta_ref for every move
with ``N >= ff_min_ticks`` (per axis).  Shorter moves get no feedforward (theta_ref = theta*):
their shaped reference would leave the int32 range (about 2^31.05 Q4 for N = 6, D = 2^20 with the
paper's alpha = 20 ticks), and they are steps in all but name.

Ranges (no overflow, for every accepted input; ``|D| <= 2^20``, ``2 <= N <= 65535``)
--------------------------------------------------------------------------------------
* ``D eps_j``: ``2^20 * 1680 < 2^31``, int32;  ``|X_j| < 2^20 * 1680 * 2^10 * 2^14 < 2^55``;
  ``(j+1)(j+2) X_j < 90 * 2^55 < 2^62`` (int64); the 128-bit products are shifted back and
  their results, and the sum of the three terms, are bounded by ``TERM_LIMIT = 2^62``
  (checked here per N).
* Horner: ``|b_j| <= sum_{i>=j} |C_i| + (deg - j)`` because ``|v| < 2^16``; required
  ``< HORNER_LIMIT = 2^47`` so that the top 16 bits of b fit an int16 partial product.
* Output offset: ``|q - 16 P0| <= 16 |D| max|r| + 1 < OUT_LIMIT = 2^31 - 2^12``.
theta* satisfies all of these for every N (largest Horner magnitude 2^39.3); theta_ref defines
``ff_min_ticks`` as one more than the largest N that fails any of them.

theta* on 40 bits (the ATmega's assembly, ``DES_HORNER_LIMIT = 2^39``): the bound above uses
only ``|v| < 2^16``; with ``y = rho v / 2^16`` in (-1, 1) the exact Horner value of step j is
``B_j = D rho^j R_j(y)``, ``R_j(y) = sum_{i>=j} eps_i y^(i-j)``, and the computed one differs
from it by at most ``(deg - j + 1)(1/2 + setup) + (deg - j)`` (the rounded coefficients, the
floors, each carried with ``|v / 2^16| < 1``), so
``|b_j| <= |D| rho^j max|R_j| + 2 (deg - j) + 1`` (:func:`des_horner_bound`): 2^37.4 for order
10, checked below 2^39 for every N by :func:`global_data`, and by the model at every step.
"""

from __future__ import annotations

import math
from fractions import Fraction
from math import comb
from typing import Any

import numpy as np

from .config import AxisSpec, RobotSpec

#: tau-basis coefficients (ascending powers) of the Bezier polynomials s(tau).
TAU_POLYNOMIALS: dict[int, tuple[int, ...]] = {
    10: (0, 0, 0, 0, 0, 252, -1050, 1800, -1575, 700, -126),
    5: (0, 0, 0, 10, -15, 6),
}
POLYNOMIAL_TEXT = {
    10: "tau^5 (252 - 1050 tau + 1800 tau^2 - 1575 tau^3 + 700 tau^4 - 126 tau^5)",
    5: "10 tau^3 - 15 tau^4 + 6 tau^5",
}
Q4_BITS = 4                 #: reference format: Q4 counts (1/16 count)
GUARD_BITS = 6              #: Horner accumulators: 2^-6 Q4 LSB ("ulp")
EPS_BITS = Q4_BITS + GUARD_BITS   #: eps_j = 2^10 e_j, so C_j = D eps_j rho^j is already in ulp
X_FRAC_BITS = 14            #: setup values X_j, T1_j, T2_j: Q14 ulp
RHO_BITS = 62               #: rho and rho^j mantissas in [2^62, 2^63)
TIME_BITS = 16              #: v = y 2^16 / rho
MAX_DELTA_COUNTS = 1 << 20  #: largest |target - previous target| accepted
MAX_TICKS_LIMIT = 65535     #: the time variable needs N <= 2^16 - 1
MAX_DURATION_S = 60.0
HORNER_LIMIT = 2.0**47
DES_HORNER_LIMIT = 2.0**39  #: theta*'s Horner values on the ATmega: 40-bit two's complement
TERM_LIMIT = 2.0**62
OUT_LIMIT = 2.0**31 - 2.0**12
PRE_ROUND_LIMIT_ULP = float(1 << (GUARD_BITS - 1))   # 32 ulp = 1/2 LSB
_SAFETY = 1.0 + 1e-9        # float bounds are inflated by this before comparing


def centred_coefficients(order: int) -> list[int]:
    """``eps_j = 2^10 e_j`` with ``s((1 + y)/2) = sum e_j y^j``; exact integers."""
    tau = TAU_POLYNOMIALS[order]
    deg = len(tau) - 1
    out = []
    for j in range(deg + 1):
        e = sum(Fraction(c * comb(i, j), 2**i) for i, c in enumerate(tau) if i >= j)
        scaled = e * 2**EPS_BITS
        if scaled.denominator != 1:
            raise ValueError(f"eps_{j} = {scaled} is not an integer")
        out.append(int(scaled))
    return out


def alpha_ticks(axis: AxisSpec, ts: float) -> Fraction:
    """A = alpha / Ts = -1 / (pole * Ts), exact from the float inputs (ticks)."""
    return Fraction(1) / (-Fraction(axis.pole) * Fraction(ts))


def mantissa63(x: Fraction) -> tuple[int, int]:
    """(m, q) with m = round(x 2^q) in [2^62, 2^63): 63 significant bits (x > 0)."""
    q = RHO_BITS - (math.floor(x).bit_length() - 1) if x >= 1 else RHO_BITS
    while True:
        m = round(x * 2**q)
        if m >= 1 << 63:
            q -= 1
        elif m < 1 << 62:
            q += 1
        else:
            return m, q


def prep_slices(degree: int) -> int:
    """``traj_prepare`` calls that prepare a move of >= 2 ticks: one start slice, one per X_j
    (j = 0 .. degree + 2), one per power rho^(j+1) (j < degree) and two per theta_ref
    coefficient (a 1-tick move takes one call)."""
    return 1 + (degree + 3) + degree + 2 * (degree + 1)


def max_ticks(ts: float) -> int:
    """Longest accepted move, ticks: 60 s, but at most 65535 ticks."""
    return min(MAX_TICKS_LIMIT, int(round(MAX_DURATION_S / ts)))


def _sigma(n: np.ndarray) -> np.ndarray:
    """``(N - 1).bit_length()`` of every N (whole numbers >= 1 as floats), vectorized: frexp's
    exponent of a whole number m >= 1 is exactly m.bit_length() (and 0 for m = 0)."""
    return np.frexp(n - 1.0)[1].astype(np.float64)


def _abs_max_on_unit(coeffs: list[float]) -> float:
    """max over y in [-1, 1] of |sum coeffs[j] y^j| (endpoints and critical points)."""
    poly = np.polynomial.Polynomial(coeffs)
    pts = [-1.0, 1.0]
    for root in poly.deriv().roots():
        if abs(root.imag) < 1e-9 and -1.0 <= root.real <= 1.0:
            pts.append(float(root.real))
    return max(abs(float(poly(p))) for p in pts)


def bounds(eps: list[int], a_ticks: float, n: np.ndarray) -> dict[str, np.ndarray]:
    """Worst-case magnitudes and error bounds for every N in ``n`` at |D| = 2^20.

    ``a_ticks = 0`` gives theta* (no feedforward).  All magnitudes in ulp (2^-6 Q4 LSB) except
    ``terms`` (Q14 ulp).
    """
    deg = len(eps) - 1
    d = float(MAX_DELTA_COUNTS)
    sig = _sigma(n)
    rho = 2.0**sig / n
    k1 = 4.0 * a_ticks / 2.0**sig
    k2 = 4.0 * a_ticks**2 / 2.0**(2 * sig)
    xq = [d * abs(eps[j]) * rho**j * 2.0**X_FRAC_BITS for j in range(deg + 1)]
    zero = np.zeros_like(rho)
    coef = []
    err = []
    terms = zero.copy()
    for j in range(deg + 1):
        t1 = k1 * (j + 1) * xq[j + 1] if j + 1 <= deg else zero
        t2 = k2 * (j + 1) * (j + 2) * xq[j + 2] if j + 2 <= deg else zero
        terms = np.maximum(terms, xq[j] + t1 + t2)
        dx = [1.0 + xq[i] * (i + 2) * 2.0**-62 if i <= deg else zero for i in (j, j + 1, j + 2)]
        e_setup = dx[0]
        if j + 1 <= deg and a_ticks:
            e_setup = e_setup + 1.0 + k1 * (j + 1) * dx[1] + t1 * 2.0**-61
        if j + 2 <= deg and a_ticks:
            e_setup = e_setup + 1.0 + k2 * (j + 1) * (j + 2) * dx[2] + t2 * 2.0**-61
        signed = (eps[j] + (4.0 * a_ticks * n**-1) * (j + 1) * (eps[j + 1] if j + 1 <= deg else 0)
                  + (4.0 * (a_ticks / n) ** 2) * (j + 1) * (j + 2)
                  * (eps[j + 2] if j + 2 <= deg else 0))
        coef.append(d * np.abs(signed) * rho**j + 0.5 + e_setup * 2.0**-X_FRAC_BITS)
        err.append(0.5 + e_setup * 2.0**-X_FRAC_BITS)
    horner = sum(coef) + deg
    return {
        "terms": terms * _SAFETY,
        "horner": horner * _SAFETY,
        "pre_round_error": (sum(err) + deg) * _SAFETY,
    }


def des_horner_bound(eps: list[int], n: np.ndarray) -> np.ndarray:
    """Largest |b_j| (ulp) of theta*'s Horner over every step j and |D| <= 2^20, per N in n:
    ``|D| rho^j max over |y| <= 1 of |sum_{i>=j} eps_i y^(i-j)| + 2 (deg - j) + 1`` (module
    docstring, "theta* on 40 bits")."""
    deg = len(eps) - 1
    rho = 2.0**_sigma(n) / n
    worst = np.zeros_like(rho)
    for j in range(deg + 1):
        peak = _abs_max_on_unit([float(e) for e in eps[j:]])
        step = (MAX_DELTA_COUNTS * rho**j * peak * (1.0 + 1e-6) + 2.0 * (deg - j) + 1.0)
        worst = np.maximum(worst, step)
    return worst * _SAFETY


def _ok(b: dict[str, np.ndarray]) -> np.ndarray:
    return ((b["terms"] < TERM_LIMIT) & (b["horner"] < HORNER_LIMIT)
            & (b["pre_round_error"] < PRE_ROUND_LIMIT_ULP))


def _exact_offset_bound(eps: list[int], a_ticks: float, n_ticks: int) -> float:
    """16 |D| max|s + 2a s' + a^2 s''| + 1 (Q4 LSB), from the extrema of the polynomial."""
    deg = len(eps) - 1
    a = a_ticks / n_ticks
    r = [eps[j] + 4 * a * (j + 1) * (eps[j + 1] if j + 1 <= deg else 0)
         + 4 * a * a * (j + 1) * (j + 2) * (eps[j + 2] if j + 2 <= deg else 0)
         for j in range(deg + 1)]
    peak = _abs_max_on_unit([c / 2.0**EPS_BITS for c in r])
    return (16.0 * MAX_DELTA_COUNTS * peak * (1.0 + 1e-6) + 1.0)


def _derivative_offset_bound(eps: list[int], a_ticks: float, n: np.ndarray) -> np.ndarray:
    """16 |D| (max|S| + 4a max|S'| + 4a^2 max|S''|) + 1 (Q4 LSB), S(y) = s(tau), per N."""
    poly = np.polynomial.Polynomial([c / 2.0**EPS_BITS for c in eps])
    m = [_abs_max_on_unit(list(p.coef)) for p in (poly, poly.deriv(), poly.deriv(2))]
    a = a_ticks / n
    peak = m[0] + 4.0 * a * m[1] + 4.0 * a * a * m[2]
    return 16.0 * MAX_DELTA_COUNTS * peak * (1.0 + 1e-6) + 1.0


def feedforward_limit(eps: list[int], a_ticks: float, n_max: int) -> tuple[int, dict[str, float]]:
    """Smallest ``ff_min_ticks`` such that every N in [ff_min_ticks, n_max] passes all checks.

    Returns (ff_min_ticks, worst-case numbers over that range).  ff_min_ticks = n_max + 1 means
    the feedforward can never be applied.
    """
    n = np.arange(2, n_max + 1, dtype=np.float64)
    b = bounds(eps, a_ticks, n)
    ok = _ok(b)
    offset_ok = _derivative_offset_bound(eps, a_ticks, n) < OUT_LIMIT
    for idx in np.nonzero(ok & ~offset_ok)[0]:
        offset_ok[idx] = _exact_offset_bound(eps, a_ticks, int(n[idx])) < OUT_LIMIT
    ok &= offset_ok
    bad = np.nonzero(~ok)[0]
    first = 2 if bad.size == 0 else int(n[bad[-1]]) + 1
    sel = n >= first
    if not sel.any():
        return n_max + 1, {}
    return first, {
        "horner_log2": float(np.log2(b["horner"][sel].max())),
        "terms_log2": float(np.log2(b["terms"][sel].max())),
        "pre_round_error_lsb": float(b["pre_round_error"][sel].max()) / 2.0**GUARD_BITS,
    }


def global_data(spec: RobotSpec) -> dict[str, Any]:
    """d["trajectory"]: the numbers shared by every axis (order, tables, limits)."""
    eps = centred_coefficients(spec.trajectory_order)
    n_max = max_ticks(spec.ts_s)
    first, worst = feedforward_limit(eps, 0.0, n_max)
    if first != 2:
        raise ValueError(f"theta* does not fit its proven ranges for N = {first - 1}")
    des40 = float(des_horner_bound(eps, np.arange(2, n_max + 1, dtype=np.float64)).max())
    if des40 >= DES_HORNER_LIMIT:
        raise ValueError(f"theta*'s Horner values reach 2^{math.log2(des40):.2f}, "
                         f"limit 2^{math.log2(DES_HORNER_LIMIT):.0f}")
    return {
        "order": spec.trajectory_order,
        "degree": len(eps) - 1,
        "tau_polynomial": list(TAU_POLYNOMIALS[spec.trajectory_order]),
        "polynomial_text": POLYNOMIAL_TEXT[spec.trajectory_order],
        "eps": eps,
        "eps_bits": EPS_BITS,
        "guard_bits": GUARD_BITS,
        "x_frac_bits": X_FRAC_BITS,
        "rho_bits": RHO_BITS,
        "time_bits": TIME_BITS,
        "queue_length": spec.queue_length,
        "prep_slices": prep_slices(len(eps) - 1),
        "prep_slices_short": 1,
        "max_ticks": n_max,
        "max_duration_s": n_max * spec.ts_s,
        "max_delta_counts": MAX_DELTA_COUNTS,
        "feedforward": spec.feedforward,
        "bound_horner_log2": round(worst["horner_log2"], 3),
        "bound_des_horner40_log2": round(math.log2(des40), 3),
        "bound_pre_round_error_lsb": round(worst["pre_round_error_lsb"], 6),
        "limits": {"horner_log2": 47, "des_horner_log2": 39, "terms_log2": 62,
                   "out": int(OUT_LIMIT)},
    }


def axis_data(axis: AxisSpec, spec: RobotSpec) -> dict[str, Any]:
    """d["axes"][name]["trajectory"]: feedforward constants and their validity range."""
    a = alpha_ticks(axis, spec.ts_s)
    a1, a1_shift = mantissa63(4 * a)
    a2, a2_shift = mantissa63(4 * a * a)
    eps = centred_coefficients(spec.trajectory_order)
    n_max = max_ticks(spec.ts_s)
    first, worst = feedforward_limit(eps, float(a), n_max)
    enabled = spec.feedforward and first <= n_max
    out: dict[str, Any] = {
        "alpha_ticks": float(a),
        "a1": a1, "a1_shift": a1_shift,
        "a2": a2, "a2_shift": a2_shift,
        "ff_enabled": enabled,
        "ff_min_ticks": first if enabled else n_max + 1,
    }
    if worst:
        out["ff_bound_horner_log2"] = round(worst["horner_log2"], 3)
        out["ff_bound_pre_round_error_lsb"] = round(worst["pre_round_error_lsb"], 6)
    return out
