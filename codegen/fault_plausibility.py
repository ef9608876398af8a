"""Integer plan of the model-based encoder plausibility check and of the open-loop hold.

The reduced model of a wheel, per tick of ts, in encoder counts (docs/faults.md)::

    v[k+1] = v[k] + a (u[k] - w) - b v[k],   p[k+1] = p[k] + v[k]
    a = A ts^2 counts_per_rad   (counts/tick^2 at full duty),   b = B ts

with u the applied command and w the load (gravity, friction) as an equivalent duty.  An
observer (position error z = p_hat - pos, speed v_hat, load w_hat; gains of a triple pole at
-bandwidth) follows the wheel; every ``n_window`` ticks a predictor restarts from its state and
runs the model open loop on the applied commands.  The measured travel since the restart must
stay within ``tol = counts + mismatch (F_u + F_b) + load_duty a n^2 / 2`` of the predicted travel,
where F_u, F_b are the double sums of |a (u - u0)| and |b (v - v0)|: what a relative error of A
and B can change.  A frozen encoder, a reversed one or a blocked wheel leave that band within a
few ticks of motion; a wheel that follows a model with A and B within +-mismatch does not.

Everything is Q``F`` counts (F fraction bits, chosen per axis so that every sum fits); the load
is Q(14 + W_BITS) duty.  :func:`plan` returns the integer constants and the proven bound of
every intermediate (checked here, printed as static asserts in fault.c); the model of the C is
:class:`codegen.fault_model.FaultModel`.
"""

from __future__ import annotations

import math
from typing import Any

from . import fixedpoint
from .config import AxisSpec, ConfigError, FaultSpec, fault_ticks

#: Q14 command, extra fraction bits of the observer's load estimate (Q22 duty).
Q14 = 14
W_BITS = 8
#: The load estimate is clamped to +-W_LIM_DUTY (PWM fraction), less one Q14 step.
W_LIM_DUTY = 2
INT16_MAX = 32767
#: The observer's position error enters its corrections as int16_t in Q11 counts (+-16 counts).
E_FRAC_BITS = 11
#: Every sum must stay below 2^30 (a factor 2 of headroom to int32), every single product
#: (the "*_product" bounds) below 2^31.
LIMIT = 1 << 30
PRODUCT_LIMIT = (1 << 31) - 1


def _coef(x: float, max_shift: int = 30) -> tuple[int, int]:
    """(C, S) with C = round(x 2^S) <= INT16_MAX, S as large as possible (0 .. max_shift)."""
    if x < 0:
        raise ValueError("negative coefficient")
    for s in range(max_shift, -1, -1):
        c = int(math.floor(x * 2**s + 0.5))
        if c <= INT16_MAX:
            return c, s
    raise ValueError(f"coefficient {x:g} does not fit int16_t")


def _bits(x: int) -> int:
    """Right shift that brings |x| <= x_max into int16_t."""
    return max(0, int(x).bit_length() - 15)


def plan(axis: AxisSpec, ts: float, where: str = "") -> dict[str, Any]:
    """The integer constants of one axis' plausibility check and open-loop hold (see module)."""
    f: FaultSpec = axis.faults
    kc = axis.counts_per_rev / (2 * math.pi)
    a = axis.A * ts * ts * kc                     # counts/tick^2 at full duty
    b = axis.B * ts
    lam = f.model_bandwidth_rad_s * ts            # observer pole, per tick
    n = fault_ticks(f.model_time_s, ts) if f.model_time_s > 0 else 0
    vmax = 2 * fixedpoint.dy_limit(axis, ts) + 2  # counts/tick: step clamp of the model inputs
    n_eff = max(n, 2)
    for fb in range(16, -1, -1):
        one = 1 << fb
        vlim = vmax * one
        a_f = a * one                             # Q F counts/tick^2 at full duty
        try:
            a_c, sa = _coef(a_f / (1 << Q14))
            sv = _bits(2 * vlim)
            b_c, sb = _coef(b * 2**sv)
            se = max(0, fb - E_FRAC_BITS)         # position error in Q(F - se), int16_t
            l1, sl1 = _coef(3 * lam * 2**se)
            l2, sl2 = _coef(3 * lam * lam * 2**se)
            # load correction, Q22 duty per Q F count of position error
            l3, sl3 = _coef(lam**3 / max(a_f, 1e-300) * 2**(Q14 + W_BITS + se))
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
        km = int(math.floor(f.model_mismatch * 256 + 0.5))
        sdc = int(math.floor(f.model_load_duty * a_f / 2 + 0.5))
        wlim = ((W_LIM_DUTY << Q14) - 1) << W_BITS    # its Q14 value fits int16_t
        # bounds (|x| <=), Q F unless named otherwise
        acc_max = (a_c * (3 << Q14) >> sa) + 1    # |a (u - w)|, |u - w| <= 3 duty
        damp_max = (b_c * INT16_MAX >> sb) + 1
        bounds = {
            "acc_product": a_c * (3 << Q14),
            "damp_product": b_c * INT16_MAX,
            "v": vlim,
            "z_step": 6 * vlim + (l1 * INT16_MAX >> sl1) + 1,
            "v_step": vlim + acc_max + damp_max + (l2 * INT16_MAX >> sl2) + 1,
            "w": wlim,
            "w_product": l3 * INT16_MAX,
            "p": n_eff * vlim,
            "meas": n_eff * vmax * one,
            "r": n_eff * vlim + n_eff * vmax * one,
            "x_rate": n_eff * ((a_c * (2 << Q14) >> sa) + 1 + damp_max),
            "x": n_eff * n_eff * (((a_c * (2 << Q14) >> sa) + 1) + damp_max),
            "tol": qc + (n_eff * n_eff * (((a_c * (2 << Q14) >> sa) + 1) + damp_max) >> 8) * 256
            + sdc * n_eff * n_eff,
            "hold_product": kv * INT16_MAX + kp * INT16_MAX + (1 << sk),
            "hold_p": plim + vlim,
        }
        if all(v < (PRODUCT_LIMIT if k.endswith("_product") else LIMIT)
               for k, v in bounds.items()):
            return {
                "window_ticks": n, "frac_bits": fb, "vmax_counts": vmax, "v_lim": vlim,
                "a_c": a_c, "a_shift": sa, "b_c": b_c, "b_shift": sb, "v_shift": sv,
                "e_shift": se, "l1": l1, "l1_shift": sl1, "l2": l2, "l2_shift": sl2, "l3": l3, "l3_shift": sl3,
                "w_bits": W_BITS, "w_lim": wlim, "p_lim_factor": 64, "q_tol": qc, "k_mismatch_q8": km,
                "load_tol": sdc, "settle_ticks": min(255, int(math.ceil(12 / lam))), "p_lim": plim, "p_shift": sp, "kv": kv, "kp": kp, "k_shift": sk,
                "a_counts_per_tick2": round(a, 9), "b_per_tick": round(b, 9),
                "bounds": bounds,
            }
    raise ConfigError(f"{where}fault_model_time_s", f.model_time_s,
                      f"no integer plan of the plausibility check fits int32 for axis "
                      f"{axis.name} (A = {axis.A:g}, B = {axis.B:g}, counts_per_rev = "
                      f"{axis.counts_per_rev}); shorten the window or set it to 0 (off)")
