"""Design data of the identification experiments in the firmware (``experiment.{h,c}``).

``experiment_data(spec)`` is ``d["experiment"]`` of the render input: every integer the
experiment module, the log formatting and the log UARTs of the ports need, with the proofs that
the C arithmetic stays in range.  The templates only print these numbers.

The two experiments of the paper's section 3.4, per axis, one sample per tick of Ts:

* ``EXP_RAMP``: open-loop PWM ramp.  rest (u = 0), ramp u = +r t up to ``ramp_max`` or until the
  wheel moved ``ramp_stop_counts``, rest, the same towards negative u, rest.
* ``EXP_STEPS``: rest at ref = 0, then the reference steps (cumulative, whole counts) each held
  ``step_hold_s`` under ``u = kp (ref - pos)``, saturated at +-1.

Integer arithmetic (all unsigned, proven here for every input of the C functions):

* Ramp: ``compare(j) = min(max_compare, (j inc + 2^(q-1)) >> q)`` at tick ``j`` of the ramp,
  ``inc = round(r Ts pwm_top 2^q)``; the ramp ends after ``ramp_ticks`` ticks, and
  ``ramp_ticks inc + 2^(q-1) < 2^32``.
* P law: ``e = ref - pos`` (modulo 2^32, then signed), ``|e|`` clamped to ``e_clamp``,
  ``compare = min(pwm_top, (|e| kq + 2^(ks-1)) >> ks)`` with ``kq = round(kp pwm_top 2^ks)``;
  ``e_clamp kq >= pwm_top 2^ks`` (the clamp is transparent: beyond it the command is saturated)
  and ``e_clamp kq + 2^(ks-1) < 2^32``.
* Log row ``t,ref,pos,u``: ``t = tick t_step`` printed with ``t_decimals`` decimals (s);
  ``ref``, ``pos`` = counts x 2 pi/counts_per_rev (rad) with 9 decimals, from the 64-bit product
  ``|c| rad_q + rad_round`` (``rad_q = round(2 pi/cpr 2^(32+rad_shift)) < 2^32``,
  ``|c| <= 2^31``: below 2^63), built from 16 x 16 bit products; ``u = compare/pwm_top``
  correctly rounded to 6 decimals by decimal long division (remainders below 10 pwm_top).  Every
  number is printed without a divide or a 64-bit operation (the ATmega328P formats a row in
  about a fifth of a 1 ms tick).  ``line_bytes`` is the longest row for *any* input.
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Any

from .config import ConfigError, RobotSpec
from .firmware_data import AVR_F_CPU_HZ, CORTEX_TARGETS, decimal, round_half_up

KIND_RAMP = 1
KIND_STEPS = 2
#: The CSV header of both experiments (units: s, rad, rad, PWM fraction).
HEADER = "t,ref,pos,u"
#: Decimals of ref and pos (rad) and of u (PWM fraction).
POS_DECIMALS = 9
U_DECIMALS = 6
#: Log UART of the AVR and Cortex-M ports: 8N1 at this rate.  A row is at most ~45 bytes at
#: these settings (10 bits per byte): 1 Mbaud carries 100 bytes per 1 ms tick.
LOG_BAUD = 1_000_000
#: Largest accepted deviation of a port's real baud rate, % (asynchronous UART tolerance).
BAUD_TOLERANCE_PERCENT = 2
#: Transmit ring buffers of the ports (bytes, powers of two).
LOG_BUFFER = {"avr": 256, "cortex_m": 512, "host": 16384, "host_avr": 256}
#: APB1 prescaler the cortex-m port's clock setup programs (hal_stm32.c: F1 and F4 divide by 2).
APB1_DIV = {"G0": 1, "F1": 2, "F4": 2}
#: Wait this long after reset before an experiment starts in the port examples, s (time to
#: open the serial port; opening it resets an Arduino Uno).
START_DELAY_S = 2.0
_TWO_PI = 2.0 * math.pi
_U32 = 1 << 32


def _ramp(spec: RobotSpec, ts: Fraction) -> dict[str, Any]:
    e = spec.experiment
    top = spec.pwm_top
    max_compare = max(1, round_half_up(decimal(e.ramp_max) * top))
    per_tick = decimal(e.ramp_rate) * ts * top          # compare ticks per tick
    for q in range(31, 0, -1):
        inc = round_half_up(per_tick * (1 << q))
        if inc < 1:
            continue
        ticks = -(-(max_compare << q) // inc)            # ceil: compare reaches max_compare
        if ticks * inc + (1 << (q - 1)) < _U32:
            break
    else:  # pragma: no cover - config limits make q >= 8 always possible
        raise AssertionError("no ramp format")
    actual = Fraction(inc, 1 << q) / (ts * top)
    err = abs(actual - decimal(e.ramp_rate)) / decimal(e.ramp_rate)
    if err > Fraction(1, 100):
        raise ConfigError("experiment.ramp_rate", e.ramp_rate, f"cannot be realized within "
                          f"1 % at ts = {spec.ts_s:g} s and pwm_top = {top} "
                          f"({float(actual):.4g} PWM/s)", spec.source)
    return {"max_compare": max_compare, "max_duty": max_compare / top, "inc": inc, "q": q,
            "half": 1 << (q - 1), "ticks": ticks, "rate_pwm_s": e.ramp_rate,
            "actual_rate_pwm_s": float(actual), "stop_counts": e.ramp_stop_counts}


def _p_law(spec: RobotSpec) -> dict[str, Any]:
    kp = decimal(spec.experiment.kp)
    top = spec.pwm_top
    for ks in range(24, 0, -1):
        kq = round_half_up(kp * top * (1 << ks))
        if kq < 1:
            continue
        e_clamp = -(-(top << ks) // kq)
        if e_clamp * kq + (1 << (ks - 1)) < _U32:
            break
    else:  # pragma: no cover
        raise AssertionError("no P-law format")
    return {"kp": spec.experiment.kp, "kq": kq, "ks": ks, "half": 1 << (ks - 1),
            "e_clamp": e_clamp, "kp_actual": kq / ((1 << ks) * top)}


def _axis(name: str, index: int, cpr: int, steps: tuple[float, ...]) -> dict[str, Any]:
    p = _TWO_PI / cpr                                     # rad per count, < 1
    shift = 0
    while round(p * 2.0 ** (32 + shift + 1)) < _U32:
        shift += 1
    assert 1 <= shift <= 31, shift
    rad_q = round(p * 2.0 ** (32 + shift))
    assert rad_q < _U32
    rad_round = round(2.0 ** (32 + shift) / (2 * 10 ** POS_DECIMALS))
    per_rad = cpr / _TWO_PI
    refs = [math.floor(sum(steps[: i + 1]) * per_rad + 0.5) for i in range(len(steps))]
    int_digits = len(str(((1 << 31) * rad_q + rad_round) >> (32 + shift)))
    return {"name": name, "index": index, "counts_per_rev": cpr, "rad_q": rad_q,
            "rad_shift": shift, "rad_round": rad_round, "step_ref_counts": refs,
            "pos_chars": 1 + int_digits + 1 + POS_DECIMALS}


def _t_column(ts: Fraction, max_ticks: int) -> dict[str, Any]:
    """Decimals of t (s): the fewest, at most 6, that print every k Ts exactly (or to 1 us)."""
    decimals = next((d for d in range(7) if (ts * 10 ** d).denominator == 1), 6)
    step = round_half_up(ts * 10 ** decimals)
    assert max_ticks * step < _U32, (max_ticks, step)
    return {"decimals": decimals, "step": step, "exact": ts * 10 ** decimals == step,
            "max_units": max_ticks * step}


def _uart(baud: int) -> dict[str, Any]:
    # AVR USART0, normal speed (U2X0 = 0): baud = F_CPU / (16 (UBRR0 + 1)).
    ubrr = max(0, round_half_up(Fraction(AVR_F_CPU_HZ, 16 * baud)) - 1)
    avr_hz = Fraction(AVR_F_CPU_HZ, 16 * (ubrr + 1))
    cortex = []
    for t in CORTEX_TARGETS:
        clk = t.sysclk_hz // APB1_DIV[t.family]
        brr = round_half_up(Fraction(clk, baud))          # oversampling 16: baud = clk / BRR
        cortex.append({"family": t.family, "name": t.name, "usart_clock_hz": clk,
                       "apb1_div": APB1_DIV[t.family], "brr": brr,
                       "actual_baud": clk / brr})
    return {"baud": baud, "tolerance_percent": BAUD_TOLERANCE_PERCENT,
            "avr": {"ubrr": ubrr, "actual_baud": float(avr_hz), "buffer": LOG_BUFFER["avr"],
                    "tx_pin": "D1 (PD1, TXD)"},
            "cortex_m": {"targets": cortex, "buffer": LOG_BUFFER["cortex_m"],
                         "usart": "USART2", "tx_pin": "PA2"},
            "host": {"buffer": LOG_BUFFER["host"], "buffer_avr": LOG_BUFFER["host_avr"]}}


def experiment_data(spec: RobotSpec) -> dict[str, Any]:
    """``d["experiment"]``: the experiments' integers, tables, log format and log UARTs.

    Units: compare values and pwm_top in timer ticks (duty = compare / pwm_top), positions in
    encoder counts, durations in ticks of Ts, rates in PWM fraction per second.
    """
    e = spec.experiment
    ts = decimal(spec.ts_s)
    rest_ticks = max(1, round_half_up(decimal(e.rest_s) / ts))
    hold_ticks = max(1, round_half_up(decimal(e.step_hold_s) / ts))
    ramp = _ramp(spec, ts)
    ramp_total = 3 * rest_ticks + 2 * (ramp["ticks"] + 1)
    steps_total = rest_ticks + len(e.steps_rad) * hold_ticks
    max_ticks = max(ramp_total, steps_total)
    axes = [_axis(ax.name, i, ax.counts_per_rev, e.steps_rad) for i, ax in enumerate(spec.axes)]
    t = _t_column(ts, max_ticks + 1)
    t_chars = max(len(str(_U32 - 1)), t["decimals"] + 1) + (1 if t["decimals"] else 0)
    u_chars = 1 + 1 + 1 + U_DECIMALS                     # "-1.000000"
    pos_chars = max(a["pos_chars"] for a in axes)
    line_bytes = t_chars + 2 * pos_chars + u_chars + 4   # three commas and the newline
    assert line_bytes <= 255
    return {
        "kinds": {"ramp": KIND_RAMP, "steps": KIND_STEPS},
        "header": HEADER,
        "rest_ticks": rest_ticks,
        "rest_s": e.rest_s,
        "hold_ticks": hold_ticks,
        "step_hold_s": e.step_hold_s,
        "steps_rad": list(e.steps_rad),
        "num_steps": len(e.steps_rad),
        "ramp": ramp,
        "p": _p_law(spec),
        "axes": axes,
        "ramp_total_ticks": ramp_total,
        "steps_total_ticks": steps_total,
        "max_ticks": max_ticks,
        "t": t,
        "pos_decimals": POS_DECIMALS,
        "u_decimals": U_DECIMALS,
        "line_bytes": line_bytes,
        "start_delay_ticks": round_half_up(Fraction(START_DELAY_S) / ts),
        "start_delay_s": START_DELAY_S,
        "uart": _uart(LOG_BAUD),
        "host_read_every_ticks": LOG_BUFFER["host"] // line_bytes - 1,
    }
