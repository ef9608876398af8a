"""The design pipeline: RobotSpec -> plain, JSON-ready design data (the render input).

Stages (each takes and returns plain data): symbolic gains (:mod:`design`), discrete controller
(:mod:`discrete`), fixed-point plan (:mod:`fixedpoint`), closed-loop poles (:mod:`analysis`).
Numbers are rounded to a fixed number of significant digits here, once, so that every
generated file is byte-identical across machines.
"""

from __future__ import annotations

import math
from typing import Any

from . import __version__, analysis, cost_model, deviations, design, discrete, experiment_data, \
    fault_data, fixedpoint, margins, noise, robustness, trajectory_data
from .firmware_data import firmware_data
from .config import AxisSpec, RobotSpec

FORMAT_VERSION = 1
SIG = analysis.sig
#: a byte-aligned plan is preferred when its closed-loop poles are this close (relative to
#: |pole|) to the design's: 0.1 %, e.g. 0.05 rad/s for pole = -50 rad/s
BYTE_ALIGNED_POLE_TOL = 1e-3


def _pole_error(plan: fixedpoint.FixedPointPlan, plant: discrete.ZohPlant,
                reference: list[complex], ts: float) -> float:
    """Largest distance (rad/s, s-plane) between quantized and float closed-loop poles."""
    q = analysis.quantized_poles(plant, fixedpoint.quantized_realization(plan))
    qs = sorted((analysis.to_s_plane(z, ts) for z in q if abs(z) > 1e-3), key=lambda c: c.real)
    rs = sorted((analysis.to_s_plane(z, ts) for z in reference), key=lambda c: c.real)
    if len(qs) != len(rs):
        return math.inf
    return max(abs(a - b) for a, b in zip(qs, rs))


def _byte_aligned_shifts(plan: fixedpoint.FixedPointPlan) -> int:
    """How many of the plan's two per-tick shifts (S, V_SHIFT) an 8-bit CPU does by moving
    bytes (0, 1 or 2)."""
    return (int(plan.s in fixedpoint.BYTE_ALIGNED_S)
            + int(plan.q_v - fixedpoint.Q_U == fixedpoint.BYTE_ALIGNED_V_SHIFT))


def choose_plan(axis: AxisSpec, ctrl: discrete.DiscreteController, plant: discrete.ZohPlant,
                ts: float) -> tuple[fixedpoint.FixedPointPlan, float]:
    """Among the feasible integer formats, the one whose loop poles are closest to the design;
    but byte-aligned shifts (a byte-aligned S, V_SHIFT = 8: cheap on 8-bit CPUs) when the
    poles stay within BYTE_ALIGNED_POLE_TOL * |pole| of the design (or as close as the best):
    the most byte-aligned shifts first, then the smallest pole error."""
    reference = analysis.float_poles(plant, ctrl)
    finest = fixedpoint.candidates(axis, ctrl, ts)
    pool = finest + fixedpoint.byte_aligned(axis, ctrl, ts, finest)
    pool += [p for p in (fixedpoint.byte_aligned_v(axis, ctrl, ts, c) for c in pool) if p]
    scored = [(cand, _pole_error(cand, plant, reference, ts)) for cand in pool]
    best_err = min(err for _, err in scored[:len(finest)])
    tol = max(best_err, BYTE_ALIGNED_POLE_TOL * abs(axis.pole)) + 1e-9
    best = None
    for cand, err in scored:        # pool order breaks ties: deterministic
        if err > tol:
            continue
        key = (_byte_aligned_shifts(cand), -err)
        if best is None or key > best[0]:
            best = (key, cand, err)
    assert best is not None
    return best[1], best[2]


def _term(t: fixedpoint.Term, signal_bound: int) -> dict[str, int]:
    """A product ``coef * signal * 2^k`` for the templates; ``pre`` (8-bit CPUs) is the part of
    k (the bits below a byte) applied to the int16 signal before the 16 x 16 product, when
    |signal| 2^pre is proven to fit int16 (else 0)."""
    pre = t.k % 8
    if (signal_bound << pre) > fixedpoint.INT16_MAX:
        pre = 0
    return {"coef": t.coef, "k": t.k, "scale": 1 << t.k, "pre": pre}


def loops(plant: discrete.ZohPlant, ctrl: discrete.DiscreteController,
          qreal: fixedpoint.Realization, ts: float) -> dict[str, margins.Loop]:
    """The loop gains broken at the plant input: quantized and float controller."""
    qr, qs, _ = analysis.quantized_rst(qreal)
    fr, fs, _ = analysis.float_rst(ctrl)
    return {"quantized": margins.Loop(tuple(qr), tuple(qs), plant.num, plant.den, ts),
            "float": margins.Loop(tuple(fr), tuple(fs), plant.num, plant.den, ts)}


def robustness_data(axis: AxisSpec, spec: RobotSpec, plant: discrete.ZohPlant,
                    qloop: margins.Loop, floop: margins.Loop) -> dict[str, Any]:
    """Margins, A/B factor ranges, quantization noise and warnings of one axis."""
    mq, mf = margins.margins(qloop), margins.margins(floop)
    ranges = robustness.factor_ranges(axis, spec.ts_s, list(qloop.r), list(qloop.s))
    un = noise.command_noise(plant, list(qloop.r), list(qloop.s), spec.ts_s, axis.pole,
                             spec.pwm_top)
    return {
        "margins": {**mq.to_json(SIG), "float": mf.to_json(SIG)},
        **{k: [SIG(x, 4) for x in v] for k, v in ranges.items()},
        "u_noise": {k: v if isinstance(v, int) else SIG(v, 4) for k, v in un.items()},
        "warnings": robustness.warnings(axis.name, mq.phase_margin_deg, mq.modulus_margin,
                                        ranges["robust_A_factor"]),
    }


def axis_data(axis: AxisSpec, spec: RobotSpec) -> dict[str, Any]:
    """Everything about one axis that the templates and the report need."""
    ts = spec.ts_s
    gains = design.evaluate(axis.A, axis.B, axis.pole)
    ctrl = discrete.discretize(axis, ts, spec.discretization)
    plant = discrete.zoh_plant(axis, ts)
    plan, pole_err = choose_plan(axis, ctrl, plant, ts)
    real = fixedpoint.realize(ctrl)
    qreal = fixedpoint.quantized_realization(plan)
    fpoles = analysis.float_poles(plant, ctrl)
    qpoles = analysis.quantized_poles(plant, qreal)
    noise_gain = qreal.t0 + qreal.m0
    loop = loops(plant, ctrl, qreal, ts)
    return {
        "A": axis.A,
        "B": axis.B,
        "pole": axis.pole,
        "counts_per_rev": axis.counts_per_rev,
        "max_speed_rad_s": SIG(axis.max_speed_rad_s),
        "alpha_s": SIG(-1.0 / axis.pole),
        "gains": {k: SIG(v) for k, v in gains.items()},
        "discretization": spec.discretization,
        "plant_zoh": {"num": [SIG(x) for x in plant.num], "den": [SIG(x) for x in plant.den]},
        "discrete": {
            "t0": SIG(ctrl.t0), "m0": SIG(ctrl.m0), "m1": SIG(ctrl.m1),
            "zc": SIG(ctrl.zc), "zo": SIG(ctrl.zo),
            "R": [SIG(x) for x in ctrl.R], "S": [SIG(x) for x in ctrl.S],
            "T": [SIG(x) for x in ctrl.T],
        },
        "realization": {k: SIG(v) for k, v in vars(real).items()},
        "quantized_realization": {k: SIG(v) for k, v in vars(qreal).items()},
        "fixed_point": {
            "q_u": fixedpoint.Q_U, "q_w": plan.q_w, "s": plan.s, "q_acc": plan.q_w + plan.s,
            "q_v": plan.q_v, "e_frac_bits": fixedpoint.E_FRAC_BITS,
            "e_max": plan.e_max, "dy_max": plan.dy_max,
            "e_clamp_transparent": plan.e_clamp_transparent,
            "lam": plan.lam, "gamma1": _term(plan.gamma1, plan.dy_max),
            "gamma2": _term(plan.gamma2, plan.dy_max),
            "alpha": _term(plan.alpha, plan.bounds["y1_minus_y2"]),
            "m0": _term(plan.m0, plan.dy_max), "t0": _term(plan.t0, plan.e_max),
            "y_round": 1 << (plan.s - 1), "acc_one": 1 << plan.s,
            "y2_shift": plan.q_v - plan.q_w, "y2_scale": 1 << (plan.q_v - plan.q_w),
            "v_shift": plan.q_v - fixedpoint.Q_U, "v_round": 1 << (plan.q_v - fixedpoint.Q_U - 1),
            "uw_shift": fixedpoint.Q_U - plan.q_w,
        },
        "bounds": dict(sorted(plan.bounds.items())),
        "closed_loop_poles": analysis.as_pairs(qpoles),
        "closed_loop_poles_s": analysis.as_pairs(
            [analysis.to_s_plane(z, ts) for z in qpoles if abs(z) > 1e-3], 6),
        "closed_loop_poles_float": analysis.as_pairs(fpoles),
        "closed_loop_poles_float_s": analysis.as_pairs(
            [analysis.to_s_plane(z, ts) for z in fpoles], 6),
        "pole_error_rad_s": SIG(pole_err, 4),
        "noise_gain": {
            "pwm_per_count": SIG(noise_gain, 6),
            "pwm_steps_per_count": SIG(noise_gain * spec.pwm_top, 6),
        },
        **robustness_data(axis, spec, plant, loop["quantized"], loop["float"]),
        "trajectory": trajectory_data.axis_data(axis, spec),
    }


def build(spec: RobotSpec) -> dict[str, Any]:
    """The complete render input for one robot, JSON-ready and deterministic."""
    faults = fault_data.fault_data(spec)
    data = {
        "climbgen_version": __version__,
        "format_version": FORMAT_VERSION,
        "ts": spec.ts_s,
        "discretization": spec.discretization,
        "pwm_top": spec.pwm_top,
        "derivation": design.derivation(),
        "axis_order": [ax.name for ax in spec.axes],
        "axes": {ax.name: axis_data(ax, spec) for ax in spec.axes},
        "firmware": firmware_data(spec),
        "trajectory": trajectory_data.global_data(spec),
        "faults": faults,
        "experiment": experiment_data.experiment_data(spec),
        "static_analysis": deviations.report_data(check=faults["check_any"]),
    }
    data["cost_estimate"] = cost_model.estimate(data)
    return data
