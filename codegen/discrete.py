"""Discrete design at the sample time Ts, in encoder counts.

Both methods produce an RST controller ``R(z) u = T(z) r - S(z) y`` with ``y``, ``r`` in counts
and ``u`` in PWM fraction, where

* ``R(z) = (z - 1)(z - zc)``: the exact integrator and the controller's own pole,
* ``T(z) = t0 (z - zo)^2``: the observer polynomial, whose roots the reference path cancels,
* ``S(z) - T(z) = (z - 1)(m0 z + m1)``: the feedback-only part, zero at DC (b0 = 0).

``tustin`` emulates the paper's continuous controller (bilinear transform of n1/d and
(n1 + n2)/d); ``exact`` places the four closed-loop poles of the zero-order-hold plant exactly at
``exp(p Ts)`` by solving the Diophantine equation in z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .config import AxisSpec
from . import design


@dataclass(frozen=True)
class ZohPlant:
    """ZOH discretization of A/(s(s+B)) in counts per PWM: ``Bz(z)/Az(z)`` (high powers first)."""

    num: tuple[float, ...]
    den: tuple[float, ...]


@dataclass(frozen=True)
class DiscreteController:
    """Parameters of the discrete RST controller (units: PWM per count, dimensionless poles)."""

    method: str
    t0: float
    m0: float
    m1: float
    zc: float
    zo: float

    @property
    def R(self) -> np.ndarray:
        """R(z) = (z - 1)(z - zc)."""
        return np.poly([1.0, self.zc])

    @property
    def T(self) -> np.ndarray:
        """T(z) = t0 (z - zo)^2."""
        return self.t0 * np.poly([self.zo, self.zo])

    @property
    def S(self) -> np.ndarray:
        """S(z) = T(z) + (z - 1)(m0 z + m1)."""
        return self.T + np.polymul([1.0, -1.0], [self.m0, self.m1])


def counts_per_rad(axis: AxisSpec) -> float:
    """Encoder counts per wheel radian."""
    return axis.counts_per_rev / (2.0 * math.pi)


def zoh_plant(axis: AxisSpec, ts: float) -> ZohPlant:
    """Exact ZOH discretization of A/(s(s+B)), output in counts, in closed form.

    ``G(z) = K/B^2 ((B T + a - 1) z + (1 - a - a B T)) / ((z - 1)(z - a))``, ``a = exp(-B T)``,
    ``K = A * counts_per_rad``; for B T -> 0 the limit ``K T^2/2 (z + 1)/(z - 1)^2``.
    Closed forms keep the output bit-identical across machines (no LAPACK in the path).
    """
    k = axis.A * counts_per_rad(axis)
    bt = axis.B * ts
    if bt < 1e-6:
        num = (k * ts * ts / 2.0, k * ts * ts / 2.0)
        den = (1.0, -2.0, 1.0)
    else:
        a = math.exp(-bt)
        am1 = math.expm1(-bt)
        b2 = axis.B * axis.B
        num = (k / b2 * (bt + am1), k / b2 * (-am1 - a * bt))
        den = (1.0, -(1.0 + a), a)
    return ZohPlant(num=num, den=den)


def tustin(axis: AxisSpec, ts: float) -> DiscreteController:
    """Bilinear-transform emulation of the continuous controller of Table 2.

    With ``s = c (z - 1)/(z + 1)``, ``c = 2/Ts``: ``n(s) (z + 1)^2`` and
    ``d(s) (z + 1)^2 = c (z - 1)(c (z - 1) + c_a (z + 1))``, normalised so R is monic.
    """
    g = design.evaluate(axis.A, axis.B, axis.pole)
    kc = counts_per_rad(axis)
    c = 2.0 / ts
    zm1_sq, z2m1, zp1_sq = np.array([1.0, -2.0, 1.0]), np.array([1.0, 0.0, -1.0]), \
        np.array([1.0, 2.0, 1.0])

    def num(q2: float, q1: float, q0: float) -> np.ndarray:
        return q2 * c * c * zm1_sq + q1 * c * z2m1 + q0 * zp1_sq

    lead = c * c + g["ca"] * c
    t_num = num(g["a2"], g["a1"], g["a0"]) / lead / kc
    s_num = num(g["a2"] + g["b2"], g["a1"] + g["b1"], g["a0"] + g["b0"]) / lead / kc
    zc = (1.0 - g["ca"] * ts / 2.0) / (1.0 + g["ca"] * ts / 2.0)
    zo = (1.0 + axis.pole * ts / 2.0) / (1.0 - axis.pole * ts / 2.0)
    m0, m1 = _split_n2(s_num - t_num)
    return DiscreteController("tustin", t0=float(t_num[0]), m0=m0, m1=m1, zc=float(zc),
                              zo=float(zo))


def _split_n2(n2: np.ndarray) -> tuple[float, float]:
    """Write S - T = n2 as (z - 1)(m0 z + m1); the remainder n2(1) must vanish (b0 = 0)."""
    m0 = float(n2[0])
    m1 = float(n2[1] + n2[0])
    residual = float(n2[0] + n2[1] + n2[2])
    assert abs(residual) <= 1e-9 * max(1.0, float(np.abs(n2).max())), "S - T must vanish at z=1"
    return m0, m1


@lru_cache(maxsize=1)
def _z_design() -> tuple:
    """Solve the z-domain pole placement symbolically, once: returns (exprs, lambdified)."""
    import sympy as sp  # only the "exact" discretization needs it (0.5 s to import)

    z, rho, s0, s1, s2, a, n1, n0, zp = sp.symbols("z rho s0 s1 s2 a n1 n0 zp")
    lhs = (z - 1) * (z - a) * (z - 1) * (z - rho) + (n1 * z + n0) * (s0 * z**2 + s1 * z + s2)
    eqs = sp.Poly(sp.expand(lhs - (z - zp) ** 4), z).all_coeffs()
    (sol,) = sp.solve(eqs, [rho, s0, s1, s2], dict=True)
    exprs = tuple(sol[v] for v in (rho, s0, s1, s2))
    return exprs, sp.lambdify((a, n1, n0, zp), exprs, "math")


def exact(axis: AxisSpec, ts: float) -> DiscreteController:
    """Pole placement in z for the ZOH plant: closed-loop poles exactly at exp(p Ts).

    Solves ``(z-1)(z-a) (z-1)(z-rho) + (n1 z + n0)(s0 z^2 + s1 z + s2) = (z - zp)^4``
    (sympy, in closed form), then ``T = t0 (z - zp)^2`` with ``T(1) = S(1)``.
    """
    plant = zoh_plant(axis, ts)
    zp = math.exp(axis.pole * ts)
    a = -plant.den[1] - 1.0
    _, fn = _z_design()
    rho, s0, s1, s2 = (float(x) for x in fn(a, plant.num[0], plant.num[1], zp))
    s_poly = np.array([s0, s1, s2])
    t0 = float((s0 + s1 + s2) / (1.0 - zp) ** 2)
    m0, m1 = _split_n2(s_poly - t0 * np.array([1.0, -2.0 * zp, zp * zp]))
    return DiscreteController("exact", t0=t0, m0=m0, m1=m1, zc=rho, zo=zp)


def discretize(axis: AxisSpec, ts: float, method: str) -> DiscreteController:
    """Dispatch on the discretization method name."""
    if method == "tustin":
        return tustin(axis, ts)
    if method == "exact":
        return exact(axis, ts)
    raise ValueError(f"unknown discretization {method!r}")
