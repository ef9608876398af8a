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

import numpy as np
from scipy import signal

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
    """Exact ZOH discretization of A/(s(s+B)), output in counts."""
    kc = counts_per_rad(axis)
    num, den, _ = signal.cont2discrete(([axis.A * kc], [1.0, axis.B, 0.0]), ts, method="zoh")
    num = np.trim_zeros(np.squeeze(num), "f")
    return ZohPlant(num=tuple(float(x) for x in num), den=tuple(float(x) for x in den))


def tustin(axis: AxisSpec, ts: float) -> DiscreteController:
    """Bilinear-transform emulation of the continuous controller of Table 2."""
    g = design.evaluate(axis.A, axis.B, axis.pole)
    kc = counts_per_rad(axis)
    d = [1.0, g["ca"], 0.0]
    t_num, r_den = signal.bilinear([g["a2"], g["a1"], g["a0"]], d, fs=1.0 / ts)
    s_num, _ = signal.bilinear([g["a2"] + g["b2"], g["a1"] + g["b1"], g["a0"] + g["b0"]], d,
                               fs=1.0 / ts)
    t_num = np.asarray(t_num) / r_den[0] / kc
    s_num = np.asarray(s_num) / r_den[0] / kc
    zc = (1.0 - g["ca"] * ts / 2.0) / (1.0 + g["ca"] * ts / 2.0)
    zo = (1.0 + axis.pole * ts / 2.0) / (1.0 - axis.pole * ts / 2.0)
    n2 = s_num - t_num
    quotient, remainder = np.polydiv(n2, [1.0, -1.0])
    assert abs(remainder[-1]) <= 1e-9 * max(1.0, abs(n2).max()), "S - T must vanish at z = 1"
    return DiscreteController("tustin", t0=float(t_num[0]), m0=float(quotient[0]),
                              m1=float(quotient[1]), zc=float(zc), zo=float(zo))


def exact(axis: AxisSpec, ts: float) -> DiscreteController:
    """Pole placement in z for the ZOH plant: closed-loop poles exactly at exp(p Ts)."""
    plant = zoh_plant(axis, ts)
    zp = math.exp(axis.pole * ts)
    az = np.asarray(plant.den)
    bz = np.asarray(plant.num)
    if bz.size == 1:
        bz = np.array([0.0, bz[0]])
    # A(z)(z-1)(z-rho) + B(z)(s0 z^2 + s1 z + s2) = (z - zp)^4, linear in rho, s0, s1, s2.
    a1_ = np.polymul(az, [1.0, -1.0])           # A(z)(z-1): the part multiplying z
    target = np.poly([zp] * 4)
    base = np.polymul(a1_, [1.0, 0.0])          # rho = 0 contribution: A(z)(z-1) z
    cols = [
        -np.pad(a1_, (1, 0)),                   # d/d rho: -A(z)(z-1)
        np.polymul(bz, [1.0, 0.0, 0.0]),
        np.pad(np.polymul(bz, [1.0, 0.0]), (1, 0)),
        np.pad(bz, (2, 0)),
    ]
    m = np.column_stack([c[-4:] for c in cols])
    rhs = (target - base)[-4:]
    rho, s0, s1, s2 = np.linalg.solve(m, rhs)
    s_poly = np.array([s0, s1, s2])
    t0 = float(np.polyval(s_poly, 1.0) / (1.0 - zp) ** 2)
    n2 = s_poly - t0 * np.poly([zp, zp])
    quotient, remainder = np.polydiv(n2, [1.0, -1.0])
    assert abs(remainder[-1]) <= 1e-9 * max(1.0, abs(n2).max())
    return DiscreteController("exact", t0=t0, m0=float(quotient[0]), m1=float(quotient[1]),
                              zc=float(rho), zo=zp)


def discretize(axis: AxisSpec, ts: float, method: str) -> DiscreteController:
    """Dispatch on the discretization method name."""
    if method == "tustin":
        return tustin(axis, ts)
    if method == "exact":
        return exact(axis, ts)
    raise ValueError(f"unknown discretization {method!r}")


def closed_loop_poles(plant: ZohPlant, ctrl: DiscreteController) -> np.ndarray:
    """Roots of Az R + Bz S for the float controller, sorted by angle then magnitude."""
    char = np.polyadd(np.polymul(plant.den, ctrl.R), np.polymul(plant.num, ctrl.S))
    return sort_poles(np.roots(char))


def sort_poles(poles: np.ndarray) -> np.ndarray:
    """Deterministic order: by real part, then imaginary part."""
    poles = np.asarray(poles, dtype=complex)
    return np.array(sorted(poles, key=lambda z: (round(z.real, 12), round(z.imag, 12))))
