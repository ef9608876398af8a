"""Fixed-point plan: the integer realization of the discrete GPI controller, with proofs.

Realization (all states are stable filters of *clamped* inputs, so no state can wind up and none
grows with absolute position)::

    v  = t0 e + w,            u = sat(v) in [-1, 1]
    w  = x2 + alpha (x1 - x2) - m0 dy
    x1 <- x1 + lambda (u  - x1) + gamma1 dy
    x2 <- x2 + lambda (x1 - x2) + gamma2 dy

with ``e`` the tracking error (counts, from ``ref - pos``), ``dy`` the position increment per tick
(counts), ``lambda = 1 - zo``.  Unsaturated, this is exactly ``R u = T e - (S - T) y`` of
:mod:`climbgen.codegen.discrete`; saturated, it is the Astrom-Wittenmark anti-windup form with the
observer polynomial ``(z - zo)^2``: the states follow the *applied* command.  The u -> w path has DC
gain exactly 1 in integers (each state is an accumulator that stops only when its input equals its
output), so the integral action is exact: at rest with any constant load, ``e = 0``.

Integer formats (chosen automatically, per axis):

* ``u``: Q14 (``1.0 == 16384``), int16; ``e``: Q4 counts (1/16 count), int16, clamped to
  ``+-e_max``; ``dy``: counts per tick, int16, clamped to ``+-dy_max``;
* ``y1, y2`` (rounded states): Q``q_w`` PWM, int16; ``acc1, acc2`` (states): Q``q_w + s`` PWM,
  int32; ``v``: Q``q_v`` PWM, int32;
* every product is int16 x int16 -> int32, scaled by an exact power of two.

Every state and intermediate value has a worst-case bound, from the l1 norms of the impulse
responses of the *quantized* filters (rounding errors included as bounded inputs) and the triangle
inequality, and each bound is checked against its C type.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from .config import AxisSpec
from .discrete import DiscreteController, counts_per_rad

Q_U = 14
U_ONE = 1 << Q_U
E_FRAC_BITS = 4
INT16_MAX = 32767
INT32_MAX = 2**31 - 1
#: Minimum mantissa of the state-update coefficient lambda (relative precision 1/256).
MIN_LAMBDA_MANTISSA = 256


class FixedPointError(ValueError):
    """The design cannot be represented in the integer formats; names the value and limit."""


@dataclass(frozen=True)
class Realization:
    """Float coefficients of the realization (PWM units; e and dy in counts)."""

    t0: float
    m0: float
    lam: float
    alpha: float
    gamma1: float
    gamma2: float


@dataclass(frozen=True)
class Term:
    """An integer product ``coef * signal * 2**k`` in the accumulator's units."""

    coef: int
    k: int

    def value(self, signal: int) -> int:
        """The exact integer contribution, as C computes it."""
        return self.coef * signal * (1 << self.k)


@dataclass(frozen=True)
class FixedPointPlan:
    """Everything the C template and the bit-exact model need for one axis."""

    q_w: int
    s: int
    q_v: int
    e_max: int
    dy_max: int
    lam: int
    gamma1: Term
    gamma2: Term
    alpha: Term
    m0: Term
    t0: Term
    e_clamp_transparent: bool
    bounds: dict[str, int]

    def to_json(self) -> dict[str, object]:
        """Plain data for design.json."""
        return asdict(self)


def realize(ctrl: DiscreteController) -> Realization:
    """Map the RST parameters onto the cascade realization above."""
    zo, zc, m0, m1 = ctrl.zo, ctrl.zc, ctrl.m0, ctrl.m1
    lam = 1.0 - zo
    alpha1 = (1.0 + zc - 2.0 * zo) / lam
    alpha2 = 1.0 - alpha1
    if abs(alpha2) < 1e-6:
        raise FixedPointError(f"degenerate realization: 1 - alpha = {alpha2:g} (need != 0)")
    # (m0 z^2 + m1 z)/(z - zo)^2 = m0 + beta1 lam/(z - zo) + beta2 lam^2/(z - zo)^2
    c1 = m1 + 2.0 * m0 * zo
    c0 = -m0 * zo**2
    beta1 = c1 / lam
    beta2 = (c0 + beta1 * lam * zo) / lam**2
    gamma1 = -beta2 * lam / alpha2
    gamma2 = (-beta1 * lam - alpha1 * gamma1) / alpha2
    return Realization(t0=ctrl.t0, m0=m0, lam=lam, alpha=alpha1, gamma1=gamma1, gamma2=gamma2)


def _term(value: float, scale_log2: int) -> Term:
    """Represent ``value * 2**scale_log2`` as int16 mantissa times 2**k, k >= 0, best precision."""
    target = value * 2.0**scale_log2
    k = 0
    while abs(round(target / 2**k)) > INT16_MAX:
        k += 1
    if scale_log2 - k < -60:
        raise FixedPointError(f"coefficient {value:g} out of range")
    return Term(coef=int(round(target / 2**k)), k=k)


def _l1_geometric(r: float, p: float, q: float) -> float:
    """Exact sum over k >= 0 of |r^k (p + q k)|, for 0 <= r < 1.

    ``p + q k`` changes sign at most once, at k0 = -p/q; on each side the sum has a closed form
    ``T(a) = sum_{k>=a} r^k (p + q k) = r^a (p + q a)/(1 - r) + q r^(a+1)/(1 - r)^2``.
    """
    def tail(a: int) -> float:
        ra = r**a
        return ra * (p + q * a) / (1.0 - r) + q * ra * r / (1.0 - r) ** 2

    if q == 0.0:
        return abs(p) / (1.0 - r)
    k0 = -p / q
    split = max(0, math.ceil(k0)) if k0 > 0 else 0
    if split == 0:
        return abs(tail(0))
    return abs(tail(0) - tail(split)) + abs(tail(split))


def _l1_states(lam: float, g1: float, g2: float) -> dict[str, tuple[float, float, float]]:
    """l1 norms of the impulse responses from each input to (x1, x2, x1 - x2).

    Inputs: u (applied command), dy, eps1, eps2 (rounding errors of y1, y2), entering the state
    update as ``(b1, b2)``.  With both poles at r = 1 - lam the responses are
    ``x1[k] = r^k b1``, ``x2[k] = r^k (b2 + k lam b1 / r)``: geometric times linear, summed in
    closed form by :func:`_l1_geometric` (no truncation).
    """
    r = 1.0 - lam
    inputs = {"u": (lam, 0.0), "dy": (g1, g2), "eps1": (-lam, lam), "eps2": (0.0, -lam)}
    out = {}
    for name, (b1, b2) in inputs.items():
        out[name] = (_l1_geometric(r, b1, 0.0),
                     _l1_geometric(r, b2, lam * b1 / r),
                     _l1_geometric(r, b1 - b2, -lam * b1 / r))
    return out


def dy_limit(axis: AxisSpec, ts: float) -> int:
    """Largest accepted position increment per tick (counts): max_speed_rad_s, rounded up."""
    return max(2, int(math.ceil(axis.max_speed_rad_s * ts * counts_per_rad(axis))))


def candidates(axis: AxisSpec, ctrl: DiscreteController, ts: float,
               min_q_w: int = 9) -> list[FixedPointPlan]:
    """Every feasible plan, one per command format q_w (with the finest lambda scaling s)."""
    real = realize(ctrl)
    dy_max = dy_limit(axis, ts)
    found: list[FixedPointPlan] = []
    last_error = "no format found"
    for q_w in range(Q_U, min_q_w - 1, -1):
        for s in range(24, 5, -1):
            lam = int(round(real.lam * 2**s))
            if lam > INT16_MAX:
                continue
            if lam < MIN_LAMBDA_MANTISSA:
                last_error = (f"lambda = 1 - zo = {real.lam:g} would need 2^{s} scaling, but "
                              "the accumulators overflow first")
                break
            try:
                found.append(_plan_with(axis, real, q_w, s, lam, dy_max))
                break
            except _DoesNotFit as exc:
                last_error = str(exc)
    if not found:
        raise FixedPointError(f"axes.{axis.name}: pole = {axis.pole:g} rad/s cannot be "
                              f"represented in 16/32-bit integers ({last_error})")
    return found


class _DoesNotFit(Exception):
    pass


#: scalings S that an 8-bit CPU shifts by moving bytes (no one-bit shift loop)
BYTE_ALIGNED_S = (24, 16, 8)


def byte_aligned(axis: AxisSpec, ctrl: DiscreteController, ts: float,
                 finest: list[FixedPointPlan]) -> list[FixedPointPlan]:
    """For each plan of ``finest`` (from :func:`candidates`) whose S is not byte-aligned, the
    plan of the same q_w with the finest byte-aligned S below it (:data:`BYTE_ALIGNED_S`), if
    one fits."""
    real = realize(ctrl)
    dy_max = dy_limit(axis, ts)
    out = []
    for plan in finest:
        if plan.s in BYTE_ALIGNED_S:
            continue
        for s in BYTE_ALIGNED_S:
            lam = int(round(real.lam * 2**s))
            if s > plan.s or lam > INT16_MAX or lam < MIN_LAMBDA_MANTISSA:
                continue
            try:
                out.append(_plan_with(axis, real, plan.q_w, s, lam, dy_max))
                break
            except _DoesNotFit:
                continue
    return out


#: the command shift V_SHIFT = q_v - Q_U that an 8-bit CPU does by moving one byte
BYTE_ALIGNED_V_SHIFT = 8


def byte_aligned_v(axis: AxisSpec, ctrl: DiscreteController, ts: float,
                   plan: FixedPointPlan) -> FixedPointPlan | None:
    """``plan`` with q_v lowered to Q_U + :data:`BYTE_ALIGNED_V_SHIFT` (the command shift moves
    one byte instead of looping bit by bit), proven like every plan; None if ``plan`` already has
    that q_v, has a coarser one, or the coarser v does not fit (t0 rounding to zero)."""
    q_v = Q_U + BYTE_ALIGNED_V_SHIFT
    if plan.q_v <= q_v:
        return None
    try:
        return _plan_with(axis, realize(ctrl), plan.q_w, plan.s, plan.lam, dy_limit(axis, ts),
                          q_v_max=q_v)
    except _DoesNotFit:
        return None


def _fit(name: str, bound: int, limit: int) -> int:
    if bound > limit:
        raise _DoesNotFit(f"{name} bound {bound} > {limit}")
    return bound


def _plan_with(axis: AxisSpec, real: Realization, q_w: int, s: int, lam_i: int,
               dy_max: int, q_v_max: int = 30) -> FixedPointPlan:
    acc_q = q_w + s
    g1 = _term(real.gamma1, acc_q)
    g2 = _term(real.gamma2, acc_q)
    lam_q = lam_i / 2**s
    g1q = g1.coef * 2**g1.k / 2**s      # in q_w LSB per count
    g2q = g2.coef * 2**g2.k / 2**s
    l1 = _l1_states(lam_q, g1q, g2q)
    u_w_max = 1 << q_w
    lin = [l1["u"][i] * u_w_max + l1["dy"][i] * dy_max + (l1["eps1"][i] + l1["eps2"][i]) * 0.5
           for i in range(3)]
    margin = 1.0 + 1e-9
    x1b = lin[0] * margin + 1.0
    x2b = lin[1] * margin + 1.0
    b: dict[str, int] = {}
    b["acc1"] = _fit("acc1", math.ceil(x1b * 2**s), INT32_MAX - (1 << (s - 1)))
    b["acc2"] = _fit("acc2", math.ceil(x2b * 2**s), INT32_MAX - (1 << (s - 1)))
    b["y1"] = _fit("y1", math.ceil(x1b + 0.5), INT16_MAX)
    b["y2"] = _fit("y2", math.ceil(x2b + 0.5), INT16_MAX)
    b["u_w"] = u_w_max
    b["u_minus_y1"] = _fit("u_minus_y1", u_w_max + b["y1"], INT16_MAX)
    b["y1_minus_y2"] = _fit("y1_minus_y2", b["y1"] + b["y2"], INT16_MAX)
    b["dy"] = dy_max
    b["acc1_update"] = _fit("acc1_update", b["acc1"] + lam_i * b["u_minus_y1"]
                            + abs(g1.coef) * dy_max * 2**g1.k, INT32_MAX)
    b["acc2_update"] = _fit("acc2_update", b["acc2"] + lam_i * b["y1_minus_y2"]
                            + abs(g2.coef) * dy_max * 2**g2.k, INT32_MAX)
    # v accumulator: pick the finest q_v <= q_v_max that leaves room for 1 + |w| twice (e term
    # included).
    w_real = (x2b + abs(real.alpha) * (x1b + x2b + 1.0)) / u_w_max + abs(real.m0) * dy_max
    q_v = q_v_max
    while q_v > Q_U and (2.0 * (1.0 + w_real) + 0.01) * 2**q_v >= INT32_MAX / 2:
        q_v -= 1
    if q_v < Q_U + 4:
        raise _DoesNotFit(f"v needs q_v = {q_v} < {Q_U + 4}")
    alpha = _term(real.alpha, q_v - q_w)
    m0 = _term(-real.m0, q_v)
    t0 = _term(real.t0 / 2**E_FRAC_BITS, q_v)
    if t0.coef == 0:
        raise _DoesNotFit("t0 rounds to zero")
    b["term_y2"] = b["y2"] * 2 ** (q_v - q_w)
    b["term_alpha"] = abs(alpha.coef) * b["y1_minus_y2"] * 2**alpha.k
    b["term_m0"] = abs(m0.coef) * dy_max * 2**m0.k
    b["w"] = b["term_y2"] + b["term_alpha"] + b["term_m0"]
    t0_per_lsb = abs(t0.coef) * 2**t0.k
    e_needed = -(-((1 << q_v) + b["w"]) // t0_per_lsb) + 1
    e_max = min(e_needed, INT16_MAX)
    b["e"] = e_max
    b["term_t0"] = t0_per_lsb * e_max
    round_v = 1 << (q_v - Q_U - 1)
    b["v"] = _fit("v", b["w"] + b["term_t0"], INT32_MAX - round_v)
    for key in ("term_y2", "term_alpha", "term_m0", "w"):
        _fit(key, b[key], INT32_MAX)
    b["u"] = U_ONE
    return FixedPointPlan(q_w=q_w, s=s, q_v=q_v, e_max=e_max, dy_max=dy_max, lam=lam_i,
                          gamma1=g1, gamma2=g2, alpha=alpha, m0=m0, t0=t0,
                          e_clamp_transparent=e_needed <= INT16_MAX, bounds=b)


def quantized_realization(p: FixedPointPlan) -> Realization:
    """The realization that the integer coefficients actually implement (floats, PWM units)."""
    acc_q = p.q_w + p.s
    return Realization(
        t0=p.t0.coef * 2.0**p.t0.k / 2**p.q_v * 2**E_FRAC_BITS,
        m0=-p.m0.coef * 2.0**p.m0.k / 2**p.q_v,
        lam=p.lam / 2**p.s,
        alpha=p.alpha.coef * 2.0**p.alpha.k / 2 ** (p.q_v - p.q_w),
        gamma1=p.gamma1.coef * 2.0**p.gamma1.k / 2**acc_q,
        gamma2=p.gamma2.coef * 2.0**p.gamma2.k / 2**acc_q,
    )
