"""Static friction from an open-loop PWM ramp log (the first experiment of section 3.4).

The PWM command ramps slowly from 0 towards +peak and (in the same log, before or after) from 0
towards -peak, with the wheel at rest at the start of each ramp; what u does after the wheel has
started (ramp down, drop to 0) does not matter.  In each direction the static friction is the
|u| at which the wheel starts to move.

1. Breakaway sample: the first sample from which the encoder stays at least one count ahead of
   its resting count, on a motion that reaches ``MOVE_COUNTS`` counts (single-count glitches at
   rest are ignored).  |u| there is an upper bound of the friction: the wheel started a little
   earlier, somewhere inside its resting count.  For a ramp of ``r`` PWM/s and a distance
   ``d`` (rad) to the next count edge that delay is worth about ``r (6 d / (A r))^(1/3)`` PWM
   for a small B and no Stribeck drop, more for a large B: up to 0.014 PWM for A = 50, B = 40
   at 0.02 PWM/s in the tests.
2. Onset fit: the times at which the wheel first reaches 1, 2, ... ``ONSET_COUNTS`` counts from
   rest are fitted (least squares in time) by the reduced model driven by the logged u, from
   rest, with the friction F, A, B and the unknown place of the wheel inside its resting count
   free.  F is the reported friction; A and B of this short fit are discarded.  On the tests'
   nonlinear plants this brings the error from up to 0.02 to below 0.002 PWM.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .errors import IdentifyError
from .logs import Log
from ..models.reduced_plant import ReducedPlant, open_loop

#: A motion counts once the wheel has travelled this many counts from rest.
MOVE_COUNTS = 3
#: Count crossings fitted by the onset fit (at least MOVE_COUNTS are needed).
ONSET_COUNTS = 12
#: Rest before the breakaway included in the onset fit, s.
ONSET_REST_S = 1.0
#: Fastest ramp accepted, PWM fraction per second.
MAX_RAMP_RATE = 0.05
#: Largest |u| at the start of a ramp (the wheel must start from rest below its friction).
MAX_START_DUTY = 0.01
#: The ramp rate is measured over this long before the breakaway, s.
RATE_WINDOW_S = 1.0
#: Largest static friction that can be reported, PWM fraction.
MAX_FRICTION = 0.5


@dataclass(frozen=True)
class RampResult:
    """Static friction per direction, PWM fraction, and where it was found.

    Attributes:
        f_pos: |u| at which the wheel started forward (onset fit).
        f_neg: |u| at which the wheel started backward (onset fit).
        raw_pos, raw_neg: |u| at the first count of each motion (upper bounds).
        i_pos, i_neg: sample index of the first count of each motion.
        rate_pos, rate_neg: ramp rate at the breakaway, PWM/s.
    """

    source: str
    f_pos: float
    f_neg: float
    raw_pos: float
    raw_neg: float
    i_pos: int
    i_neg: int
    rate_pos: float
    rate_neg: float

    @property
    def mean(self) -> float:
        """Mean of the two directions, PWM fraction."""
        return 0.5 * (self.f_pos + self.f_neg)


def _onset_fit(log: Log, pos_c: np.ndarray, s: int, i: int, counts_per_rev: int) -> float:
    """Friction F (PWM) from the count crossing times after the breakaway at sample i."""
    ts = log.ts
    su = s * log.u
    sp = s * pos_c
    rest = sp[i - 1]
    w0 = max(0, i - int(round(ONSET_REST_S / ts)))
    ahead = sp[i:] - rest
    levels = np.arange(1, min(ONSET_COUNTS, int(ahead.max())) + 1)
    ks = i + np.array([int(np.argmax(ahead >= m)) for m in levels])
    t_meas = log.t[ks] - 0.5 * ts
    end = min(len(log), int(ks[-1] + (ks[-1] - w0) // 2 + 2))
    u_win = su[w0:end]
    t_win = log.t[w0:end]

    def residual(x: np.ndarray) -> np.ndarray:
        plant = ReducedPlant.paper(math.exp(x[0]), math.exp(x[1]), x[2], x[2])
        y = open_loop(plant, u_win, 0.0, counts_per_rev, ts) + x[3]
        out = np.empty(len(levels))
        for n, (m, tm) in enumerate(zip(levels.tolist(), t_meas.tolist())):
            j = int(np.argmax(y >= m))
            if y[j] < m:  # never reached inside the window: a smooth penalty
                out[n] = t_win[-1] + (m - y[-1]) * 0.05 - tm
            else:
                frac = (m - y[j - 1]) / (y[j] - y[j - 1]) if j > 0 else 0.0
                out[n] = t_win[j - 1] + frac * ts - tm if j > 0 else t_win[0] - tm
        return out

    lo_f, hi_f = float(max(su[w0], 0.0)), float(su[i])
    f0 = min(max(hi_f - 0.002, lo_f), hi_f)
    if hi_f - lo_f < 1e-9:
        return hi_f
    x0 = np.array([math.log(150.0), math.log(10.0), f0, 0.5])
    lo = np.array([math.log(0.1), math.log(0.1), lo_f, 0.0])
    hi = np.array([math.log(1e6), math.log(1e3), hi_f, 1.0])
    fit = least_squares(residual, np.clip(x0, lo + 1e-9, hi - 1e-9), bounds=(lo, hi),
                        x_scale=np.array([1.0, 1.0, 0.01, 0.3]), diff_step=1e-4)
    return float(fit.x[2])


def _breakaway(log: Log, pos_c: np.ndarray, s: int) -> tuple[int, float, float]:
    """(index, |u|, ramp rate) of the first breakaway in direction s (+1 or -1)."""
    src = log.source
    word = "forward (u > 0)" if s > 0 else "backward (u < 0)"
    su = s * log.u
    drive = su > 0
    runs = np.flatnonzero(np.diff(np.concatenate([[0], drive.astype(np.int8), [0]])))
    fix = ("ramp the PWM slowly from 0 in both directions, from rest, past the point where the "
           "wheel starts to move (to about +-0.2)")
    if runs.size == 0:
        raise IdentifyError(src, f"the ramp never drives the wheel {word}", fix)
    for a, b in zip(runs[::2].tolist(), runs[1::2].tolist()):
        if su[a] > MAX_START_DUTY:
            raise IdentifyError(src, f"the {word} ramp starts at |u| = {su[a]:.3g}, not near 0",
                                fix)
        sp = s * pos_c[a:b]
        ahead = np.flatnonzero(sp - np.minimum.accumulate(sp) >= MOVE_COUNTS)
        if ahead.size == 0:
            continue
        j = int(ahead[0])
        seg = sp[: j + 1]
        vals, cnt = np.unique(seg, return_counts=True)
        rest = vals[int(np.argmax(cnt))]
        behind = np.flatnonzero(seg <= rest)
        k = int(behind[-1]) + 1 if behind.size else 0
        i = a + k
        lo = max(a, i - int(round(RATE_WINDOW_S / log.ts)))
        if i - lo < 2:
            raise IdentifyError(src, f"the wheel moved {word} as soon as the ramp started "
                                f"(t = {log.t[i]:.4g} s)", "start each ramp from rest at u = 0")
        rate = float(su[i] - su[lo]) / ((i - lo) * log.ts)
        if rate <= 0:
            raise IdentifyError(src, f"the wheel started {word} at t = {log.t[i]:.4g} s while "
                                "|u| was not rising", fix)
        if rate > MAX_RAMP_RATE * 1.02:
            raise IdentifyError(src, f"the ramp is too fast: {rate:.3g} PWM/s at the breakaway "
                                f"(maximum {MAX_RAMP_RATE:g}; faster ramps overestimate the "
                                "friction)", f"ramp at {MAX_RAMP_RATE / 2:g} PWM/s or slower")
        f = float(su[i])
        if f > MAX_FRICTION:
            raise IdentifyError(src, f"the wheel started {word} only at |u| = {f:.3g} (more "
                                f"than {MAX_FRICTION:g})", "check that the wheel is free and "
                                "the motor supply is on")
        return i, f, rate
    top = float(su.max())
    raise IdentifyError(src, f"the wheel never moved {word} (|u| reached {top:.3g})",
                        "ramp further, until the wheel turns")


def static_friction(log: Log, pos_c: np.ndarray, counts_per_rev: int) -> RampResult:
    """Analyse a ramp log (position in counts from :func:`logs.counts`)."""
    i_p, raw_p, r_p = _breakaway(log, pos_c, +1)
    i_n, raw_n, r_n = _breakaway(log, pos_c, -1)
    f_p = _onset_fit(log, pos_c, +1, i_p, counts_per_rev)
    f_n = _onset_fit(log, pos_c, -1, i_n, counts_per_rev)
    return RampResult(source=log.source, f_pos=f_p, f_neg=f_n, raw_pos=raw_p, raw_neg=raw_n,
                      i_pos=i_p, i_neg=i_n, rate_pos=r_p, rate_neg=r_n)
