"""Integer plan of the model-based encoder plausibility check and of the open-loop hold.

The reduced model of a wheel, per tick of ts, in encoder counts (docs/faults.md)::

    v[k+1] = v[k] + a (u[k] - w) - b s[k],   s[k] = travel of tick k ~ (v[k] + v[k+1]) / 2
    a = A ts^2 counts_per_rad   (counts/tick^2 at full duty),   b = B ts

with u the applied command and w the load (gravity, friction) as an equivalent duty.  The check
is written so that the tick only **adds** (no product, no shift): over a window of ``L`` ticks
it accumulates the sum and the double sum of the applied command, of |u - u0| and of the
measured travel.  Every :data:`CHECK_EVERY` ticks (counted back from the window's end, so the
schedule keeps its phase), the predicted travel since the window's start,

    pred(n) = n v0 - b (PP + n v0 / 2) + a (SSU - (SU + w n^2) / 2)

(v0 the speed at the window's start, PP the double sum of the measured travel, SU and SSU the
sum and double sum of the command; the damping acts on the measured travel), is compared with
the measured travel P: |P - pred| must stay within
``tol = counts + mismatch (a SSX + b |PP - n (n - 1) / 2 v0|) + load_duty a n^2 / 2`` (SSX the
double sum of |u - u0|: what a relative error of A and B can change).  At the window's end the residual
corrects v0 and w (a two-state observer at the window rate, a double pole at
exp(-bandwidth L ts)); that correction runs on the tick after the end, and the second axis'
schedule is two ticks behind the first, so no tick carries two evaluations.

Everything is Q``F`` counts (F = 16, or 8 when the window is long: byte-aligned, the scale is
a byte move); the load is Q(14 + W_BITS) duty.  Products are ``mulq(x, c) = round(x c / 2^16)``
(two 16 x 16 -> 32 bit products, exact) times ``256^k``.  :func:`plan` returns the integer
constants and the proven bound of every intermediate (checked here, listed in design.json); the
model of the C is :class:`climbgen.codegen.models.fault.FaultModel`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import fixedpoint
from .config import AxisSpec, ConfigError, FaultSpec, fault_ticks

#: Q14 command, extra fraction bits of the observer's load estimate (Q22 duty).
Q14 = 14
W_BITS = 8
#: The load estimate is clamped to +-W_LIM_DUTY (PWM fraction), less one Q14 step.
W_LIM_DUTY = 2
INT16_MAX = 32767
#: The window observer's double pole is exp(-bandwidth L ts / OBSERVER_SLOWDOWN): its load
#: estimate averages over about as long as the old per-tick observer's (three poles at
#: -bandwidth), so one window's quantization does not move it much.
OBSERVER_SLOWDOWN = 1.0
#: Ticks between two evaluations of the residual; the window is a multiple of it.
CHECK_EVERY = 4
#: Every sum must stay below 2^30 (a factor 2 of headroom to int32), every single product
#: (the "*_product" bounds) below 2^31.
LIMIT = 1 << 30
PRODUCT_LIMIT = (1 << 31) - 1
#: |u| of the command (the check clamps it to +-GPI_CMD_ONE), |u - u0|; the window's copy of
#: the load is clamped to +-1 duty too.
U_MAX = 1 << Q14
DU_MAX = 2 * U_MAX


def _gain(x: float) -> tuple[int, int]:
    """(c, k): x ~ c 256^k / 2^16 with c <= INT16_MAX, k = -1 .. 2 as small as possible."""
    if x < 0:
        raise ValueError("negative coefficient")
    for k in range(-1, 3):
        c = int(math.floor(x * 65536 / 256**k + 0.5))
        if c <= INT16_MAX:
            return c, k
    raise ValueError(f"coefficient {x:g} does not fit int16_t")


def _bits(x: int) -> int:
    """Right shift that brings |x| <= x_max into int16_t."""
    return max(0, int(x).bit_length() - 15)


def _gain_bound(x: int, c: int, k: int) -> int:
    """|mulq(x, c) 256^k| for |x| <= x."""
    return ((x * c >> 16) + 1) * 256**k if k >= 0 else (x * c >> 24) + 1


def window_ticks(f: FaultSpec, ts: float) -> int:
    """The window in ticks: fault_model_time_s rounded up to a multiple of CHECK_EVERY."""
    n = fault_ticks(f.model_window_s(ts), ts)
    return max(CHECK_EVERY, -(-n // CHECK_EVERY) * CHECK_EVERY)


def observer_gains(a: float, b: float, n: int, z: float) -> tuple[float, float]:
    """(Lv, Lw) of the window-rate observer with a double pole at z: Lv in speed per count of
    residual, Lw in duty per count.  Errors of (v0, w) enter the window's residual as
    c = (-n (1 - b/2), a n^2/2) and map to the next window's start as F = [[1, -a n], [0, 1]]
    (its end speed uses the measured travel for the damping); v0 += Lv r, w -= Lw r places
    both eigenvalues of F + (Lv, -Lw) c at z (trace 2z, determinant z^2, both linear in L)."""
    c = np.array([-n * (1 - b / 2), a * n * n / 2])
    f = np.array([[1.0, -a * n], [0.0, 1.0]])
    cf = c @ np.linalg.inv(f)                     # det(F + L c) = det(F) (1 + c F^-1 L)
    l1, l2 = np.linalg.solve(np.array([c, cf]), np.array([2 * z - 2, z * z - 1]))
    m = f + np.outer([l1, l2], c)
    if max(abs(np.linalg.eigvals(m))) >= 1:
        raise ValueError("window observer not stable")
    return float(l1), float(-l2)


def plan(axis: AxisSpec, ts: float, index: int = 0, where: str = "") -> dict[str, Any]:
    """The integer constants of one axis' plausibility check and open-loop hold (see module);
    ``index`` is the axis' position in the firmware (it sets the phase of the schedule)."""
    f: FaultSpec = axis.faults
    kc = axis.counts_per_rev / (2 * math.pi)
    a = axis.A * ts * ts * kc                     # counts/tick^2 at full duty
    b = axis.B * ts
    lam = f.model_bandwidth(ts) * ts            # observer pole, per tick
    n = window_ticks(f, ts)
    tn = n * (n + 1) // 2
    vmax = 2 * fixedpoint.dy_limit(axis, ts) + 2  # counts/tick: step clamp of the model inputs
    z = math.exp(-f.model_bandwidth(ts) * n * ts / OBSERVER_SLOWDOWN)
    phase = 2 * (index % 2)
    if b * 65536 + 0.5 >= INT16_MAX + 1:
        # the model's damping per tick is a Q16 int16_t: it needs B ts < 1/2
        raise ConfigError("ts", ts, f"must be < 0.5/B = {0.5 / axis.B:.6g} s for axis "
                          f"{axis.name} (B = {axis.B:g} 1/s): the plausibility model's damping "
                          f"B*ts = {b:.6g} per tick must stay below 0.5")
    for f_bytes in (2, 1):
        one = 1 << (8 * f_bytes)
        vlim = vmax * one
        a_f = a * one                             # Q F counts/tick^2 at full duty
        try:
            if n > 252 or n * vmax > INT16_MAX:
                raise ValueError("window too long")
            c_a, k_a = _gain(a_f / (1 << Q14))
            c_b = int(math.floor(b * 65536 + 0.5))
            if c_b > INT16_MAX:
                raise ValueError("b >= 0.5 per tick")
            c_k, k_k = _gain(f.model_mismatch)
            lv, lw = observer_gains(a, b, n, z)
            c_lv, k_lv = _gain(lv)
            c_lw, k_lw = _gain(lw * (1 << (Q14 + W_BITS)) / one)
            sv = _bits(2 * vlim)
            plim = 64 * vlim                      # open-loop hold: model position clamp
            sp = _bits(plim)
            kv_x = 2 * lam * (1 << Q14) / max(a_f, 1e-300)
            kp_x = lam * lam * (1 << Q14) / max(a_f, 1e-300)
            sk = 30
            while sk > 0 and (kv_x * 2**(sv + sk) > INT16_MAX or kp_x * 2**(sp + sk) > INT16_MAX):
                sk -= 1
            kv = int(math.floor(kv_x * 2**(sv + sk) + 0.5))
            kp = int(math.floor(kp_x * 2**(sp + sk) + 0.5))
            if kv > INT16_MAX or kp > INT16_MAX:
                raise ValueError("hold gains do not fit int16_t")
        except ValueError:
            continue
        qc = max(1, int(math.floor(f.model_counts * one + 0.5)))
        sdc = int(math.floor(f.model_load_duty * a_f / 2 + 0.5))
        wlim = ((W_LIM_DUTY << Q14) - 1) << W_BITS    # its Q14 value fits int16_t
        wq = U_MAX
        # bounds (|x| <=), Q F unless named otherwise
        pp = tn * vmax                                # double sum of the travel, counts
        nv = n * vlim
        x_acc = tn * U_MAX + (n * U_MAX + wq * n * n) // 2 + 1
        acc = _gain_bound(x_acc, c_a, k_a)
        dmp_arg = pp * one + nv // 2 + 1
        pred = nv + _gain_bound(dmp_arg, c_b, 0) + acc
        r = n * vmax * one + pred
        d = pp * one + tn * vlim
        k_arg = _gain_bound(tn * DU_MAX, c_a, k_a) + _gain_bound(d, c_b, 0)
        # sx: the sum of |u - u0|, after the window's last tick its residual (for the close)
        ve = (vlim + _gain_bound(n * vmax * one, c_b, 0)
              + _gain_bound(n * U_MAX + n * wq, c_a, k_a))
        bounds = {
            "su": n * U_MAX, "ssu": tn * U_MAX, "sx": max(n * DU_MAX, r), "ssx": tn * DU_MAX,
            "p": n * vmax, "pp": pp, "pp_q": pp * one, "nv": nv, "v": vlim,
            "w_nn": wq * n * n, "acc_arg": x_acc, "acc": acc, "damp_arg": dmp_arg, "pred": pred,
            "r": r, "d": d, "mismatch_arg": k_arg,
            "tol": qc + _gain_bound(k_arg, c_k, k_k) + sdc * n * n,
            "v_end": ve + _gain_bound(r, c_lv, k_lv),
            "w": wlim + _gain_bound(r, c_lw, k_lw),
            "hold_product": kv * INT16_MAX + kp * INT16_MAX + (1 << sk),
            "hold_v": vlim + _gain_bound(2 * wq, c_a, k_a) + _gain_bound(vlim, c_b, 0),
            "hold_p": plim + vlim,
        }
        if all(v < (PRODUCT_LIMIT if k.endswith("_product") else LIMIT)
               for k, v in bounds.items()):
            return {
                "window_ticks": n, "first_ticks": n - phase, "check_every": CHECK_EVERY,
                "frac_bits": 8 * f_bytes, "f_bytes": f_bytes, "vmax_counts": vmax,
                "v_lim": vlim, "c_a": c_a, "k_a": k_a, "c_b": c_b, "c_k": c_k, "k_k": k_k,
                "c_lv": c_lv, "k_lv": k_lv, "c_lw": c_lw, "k_lw": k_lw,
                "observer_pole": round(z, 9), "observer_lv": round(lv, 9),
                "observer_lw_duty_per_count": round(lw, 9),
                "w_bits": W_BITS, "w_lim": wlim, "p_lim_factor": 64, "q_tol": qc,
                "load_tol": sdc, "settle_ticks": min(255, int(math.ceil(12 / lam))),
                "p_lim": plim, "v_shift": sv, "p_shift": sp, "kv": kv, "kp": kp, "k_shift": sk,
                "a_counts_per_tick2": round(a, 9), "b_per_tick": round(b, 9),
                "bounds": bounds,
            }
    raise ConfigError(f"{where}fault_model_time_s", f.model_window_s(ts),
                      f"no integer plan of the plausibility check fits int32 for axis "
                      f"{axis.name} (A = {axis.A:g}, B = {axis.B:g}, counts_per_rev = "
                      f"{axis.counts_per_rev}, window {n} ticks); shorten the window or set it "
                      f"to 0 (off)")
