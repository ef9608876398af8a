"""Tracking and fault metrics of a run, per axis (rad, PWM fraction, s).

The error is the desired trajectory theta*(t) minus the true wheel angle of the plant: not the
encoder count and not the feedforward-shaped reference.
"""

from __future__ import annotations

import numpy as np

from climbgen.codegen.fault_data import names as fault_names
from climbgen.codegen.noise import centred_residual, window

from .trace import AxisTrace, Trace


def axis_metrics(a: AxisTrace, rad_per_count: float, ts: float) -> dict[str, float]:
    """max/rms/final error, command use and noise, overshoot beyond each move's target, lowest
    position."""
    s = a.arrays()
    err = s["desired_rad"] - s["angle_rad"]
    u = s["u"]
    angle = s["angle_rad"]
    targets = s["targets_rad"]
    overshoot = 0.0
    start = 0
    prev_target = 0.0
    for i in range(1, len(targets) + 1):
        if i == len(targets) or targets[i] != targets[start]:
            seg = angle[start:i]
            target = targets[start]
            direction = np.sign(target - prev_target)
            if direction != 0 and seg.size:
                overshoot = max(overshoot, float(np.max(direction * (seg - target))))
            prev_target = target
            start = i
    return {
        "max_abs_error_rad": float(np.max(np.abs(err))),
        "rms_error_rad": float(np.sqrt(np.mean(err**2))),
        "final_error_rad": float(err[-1]),
        "max_abs_u": float(np.max(np.abs(u))),
        "saturated_fraction": float(np.mean(np.abs(u) >= 1.0 - 1e-9)),
        "overshoot_rad": max(0.0, overshoot),
        "min_position_rad": float(np.min(angle)),
        "max_abs_error_counts": float(np.max(np.abs(err)) / rad_per_count),
        "u_noise_rms": u_noise_rms(u, s["desired_rad"], ts),
    }


def u_noise_rms(u: np.ndarray, desired: np.ndarray, ts: float) -> float:
    """RMS (PWM) of u minus its centred 0.02 s moving average, on the ticks where theta* moves.

    The moving average carries the commanded motion; what is left is the command noise that
    encoder quantization causes (climbgen.codegen.noise predicts it as ``u_noise.rms_hp_pwm``).
    """
    n = window(ts)
    res = centred_residual(u, n)
    moving = np.zeros(len(u), dtype=bool)
    moving[1:] = np.diff(desired) != 0.0
    moving = moving[n // 2: len(u) - n // 2]
    if res.size == 0 or not moving.any():
        return 0.0
    return float(np.sqrt(np.mean(res[moving] ** 2)))


def fault_metrics(a: AxisTrace, t_s: list[float]) -> dict[str, object]:
    """The first fault the firmware latched: its code, bit names and time (s), or 0 / None."""
    for t, code in zip(t_s, a.fault):
        if code:
            return {"fault_code": code, "fault_names": fault_names(code),
                    "fault_detected_s": round(t, 9)}
    return {"fault_code": 0, "fault_names": [], "fault_detected_s": None}


def metrics(trace: Trace, rad_per_count: dict[str, float]) -> dict[str, dict[str, object]]:
    """Metrics of every axis, keyed by axis name."""
    ts = trace.t_s[1] - trace.t_s[0] if len(trace.t_s) > 1 else 1.0
    return {n: {**axis_metrics(a, rad_per_count[n], ts), **fault_metrics(a, trace.t_s)}
            for n, a in trace.axes.items()}
