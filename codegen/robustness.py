"""Robustness of the quantized loop to model error: how far A and B may be off.

The controller is held fixed (the integer controller's exact coefficients) while the plant's
A (B fixed) or B (A fixed) is scaled by a factor f.  Two intervals of f around 1 are reported:

* stable: every root of ``R Az(f) + S Bz(f)`` inside the unit circle (Schur-Cohn test in plain
  float arithmetic, no root finding);
* damped: every closed-loop pole also has damping ``zeta = -Re(s)/|s| >= 0.5`` with
  ``s = ln(z)/Ts`` (poles from numpy's companion-matrix eigenvalues).

Each interval is found by stepping outward from f = 1 by the factor STEP until the property
fails (or f reaches FACTOR_LIMITS), then bisecting in log f.  An end that was not reached within
the limits is reported as the limit itself.

:func:`warnings` names what makes a design poor: phase margin < 30 deg, modulus margin < 0.4,
or a stable A range narrower than [0.7, 1.5].
"""

from __future__ import annotations

import cmath
import math
from dataclasses import replace
from typing import Callable

import numpy as np

from .analysis import char_poly
from .config import AxisSpec
from .discrete import zoh_plant

FACTOR_LIMITS = (0.01, 100.0)
STEP = 1.5
BISECTIONS = 17
MIN_DAMPING = 0.5
#: Warning limits (issue #13): phase margin, modulus margin, the A range that must be stable.
PM_LIMIT_DEG = 30.0
MM_LIMIT = 0.4
A_RANGE_LIMIT = (0.7, 1.5)


def schur_stable(coeffs: list[float]) -> bool:
    """All roots strictly inside the unit circle (Schur-Cohn recursion; high powers first)."""
    a = list(coeffs)
    while a and a[0] == 0.0:
        a = a[1:]
    while len(a) > 1:
        lead, last = a[0], a[-1]
        if not (abs(last) < abs(lead)):
            return False
        # a(z) -> (lead a(z) - last a*(z)) / z, a* the reversed polynomial
        a = [lead * x - last * y for x, y in zip(a[:-1], a[::-1][:-1])]
    return True


def damping(z: complex, ts: float) -> float:
    """Damping ratio of a z-plane pole (1 for z = 0 and for poles on the positive real axis)."""
    if abs(z) < 1e-12:
        return 1.0
    s = cmath.log(z) / ts
    return 1.0 if abs(s) == 0 else -s.real / abs(s)


def min_damping(coeffs: list[float], ts: float) -> float:
    """The smallest damping ratio over the roots of ``coeffs``."""
    return min(damping(complex(z), ts) for z in np.roots(coeffs))


def _damped(coeffs: list[float], ts: float) -> bool:
    return schur_stable(coeffs) and min_damping(coeffs, ts) >= MIN_DAMPING


def _interval(ok: Callable[[float], bool]) -> list[float]:
    """The interval of f around 1 where ``ok(f)`` holds, clipped to the limits; [1, 1] if even
    f = 1 fails (the nominal loop itself is unstable or underdamped)."""
    if not ok(1.0):
        return [1.0, 1.0]
    ends = []
    for limit, step in ((FACTOR_LIMITS[0], 1.0 / STEP), (FACTOR_LIMITS[1], STEP)):
        good = 1.0
        bad = None
        while (good * step > limit) if step < 1 else (good * step < limit):
            f = good * step
            if ok(f):
                good = f
            else:
                bad = f
                break
        if bad is None:
            bad = limit
            if ok(limit):
                ends.append(limit)
                continue
        lg, lb = math.log(good), math.log(bad)
        for _ in range(BISECTIONS):
            mid = 0.5 * (lg + lb)
            if ok(math.exp(mid)):
                lg = mid
            else:
                lb = mid
        ends.append(math.exp(lg))
    return ends


def factor_ranges(axis: AxisSpec, ts: float, r: list[float], s: list[float]
                  ) -> dict[str, list[float]]:
    """Stable and damped (zeta >= 0.5) intervals of A and B factors for controller (R, S)."""
    # A enters the ZOH plant as a gain on Bz: R Az + f S Bz, from two fixed products
    plant = zoh_plant(axis, ts)
    ra = char_poly(plant, r, [0.0])
    sb = [x - y for x, y in zip(char_poly(plant, r, s), ra)]

    def poly(which: str, f: float) -> list[float]:
        if which == "A":
            return [x + f * y for x, y in zip(ra, sb)]
        scaled = replace(axis, B=axis.B * f)
        return char_poly(zoh_plant(scaled, ts), r, s)

    out = {}
    for which in ("A", "B"):
        out[f"robust_{which}_factor"] = _interval(lambda f: schur_stable(poly(which, f)))
        out[f"damped_{which}_factor"] = _interval(lambda f: _damped(poly(which, f), ts))
    return out


def warnings(name: str, phase_margin_deg: float, modulus_margin: float,
             robust_a: list[float]) -> list[str]:
    """One short line per poor-margin finding for axis ``name`` (empty when the design is fine)."""
    out = []
    if phase_margin_deg < PM_LIMIT_DEG:
        out.append(f"axis {name}: phase margin {phase_margin_deg:.1f} deg < {PM_LIMIT_DEG:g}")
    if modulus_margin < MM_LIMIT:
        out.append(f"axis {name}: modulus margin {modulus_margin:.2f} < {MM_LIMIT:g}")
    if robust_a[0] > A_RANGE_LIMIT[0] or robust_a[1] < A_RANGE_LIMIT[1]:
        out.append(f"axis {name}: stable for A x [{robust_a[0]:.2f}, {robust_a[1]:.2f}] only, "
                   f"narrower than x [{A_RANGE_LIMIT[0]:g}, {A_RANGE_LIMIT[1]:g}]")
    return out
