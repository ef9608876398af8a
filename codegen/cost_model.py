"""Estimated cost of the generated control tick per port, without a toolchain.

Plain generation stays fast and toolchain-free, so the CPU load that REPORT.md states and the
generator's overload warning come from this linear model, calibrated by the exact measurements of
``climbgen cost`` (simavr cycles, QEMU instructions; docs/pil.md) on the paper's robot:

    tick = axes * (idle_axis + plausibility_axis + moving_axis_extra)   (worst: every axis moving)
    moving_axis_extra = output_extra + horner_step * degree * (2 with feedforward, 1 without)
    mean = axes * (idle_axis + plausibility_axis_mean - (1 - moving) * rest_axis)
           + moving * axes * moving_axis_extra                           (moving: MOVING_FRACTION)

``idle_axis`` is the measured idle tick (no move queued) per axis: encoder, controller, output,
fault checks, HAL calls and the trajectory's hold path; ``horner_step`` the measured cost of one
Horner step with its share of the look-ahead's bookkeeping; ``plausibility_axis`` what the
fault module's plausibility check (issue #12) adds per axis to the worst period (its sums run
every tick, its residuals and window closes on some), ``plausibility_axis_mean`` to the mean;
``rest_axis`` what a tick at rest saves per axis since the bridge is written on change (no
``l298n_map`` and HAL writes while the controller is skipped, docs/firmware.md).  The estimate is the total work of a period: since the look-ahead
(``climbgen_lookahead()``) the Horner steps of a moving axis run in the main loop just before the
tick that takes their result (or in the tick when the sample is not ready), so the tick alone is
about ``idle_axis`` per axis; the load and the warning count both parts (measured: the
``<t>_period_*`` keys of ``make bench``).  The mean is the load of the paper's case 3 (moving 0.8 s of every
1.2 s).  Units: cycles on the ATmega328P, instructions on Cortex-M (one per cycle, a lower bound).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: fraction of time the axes move in the paper's case 3 (0.8 s move, 0.4 s rest)
MOVING_FRACTION = 0.8 / 1.2
#: the generator warns when the estimated worst tick exceeds this fraction of Ts
WARN_LOAD = 0.70


@dataclass(frozen=True)
class PortCost:
    """Calibration of one port (measured on the paper's two-axis design, order 10)."""

    name: str
    tree_port: str          # the generated tree's port (ports/<tree_port>), for left-out ports
    clock_hz: float
    measure: str
    idle_axis: float
    output_extra: float
    horner_step: float
    plausibility_axis: float
    plausibility_axis_mean: float
    rest_axis: float


#: calibrated by sim/pil/cost.py on `climbgen --pole -50` (docs/pil.md, "Measured"): idle tick
#: 4497 / 634 / 819 halved per axis; the worst period (tick + look-ahead, both axes moving with
#: feedforward: keys <t>_period_*_max) 10676 / 1666 / 2853 (AVR: with the `mul`-step assembly
#: Horner; 14586 with the C), its Horner steps with the look-ahead's bookkeeping; the output's
#: extra cost while moving from the l298n_map probe.  The plausibility check: half the
#: difference the check makes to the worst period (AVR 12171 - 10676, M3 1985 - 1693, M0+
#: 3264 - 2888) and, for the mean, to the case-3 mean period on AVR (8773 - 7701) and to the
#: idle tick on Cortex-M (760 - 518, 981 - 691; QEMU has no case-3 run).  AVR horner_step
#: recalibrated after the assembly Horner rounds its result in registers and the look-ahead
#: adds a pre-shifted start (docs/pil.md, "Trimming the look-ahead"): the
#: worst period with the check fell by 516 cycles (12171 -> 11655) over its 40 Horner steps,
#: 143.2 - 516 / 40 = 130.3.  rest_axis (issue #10's at-rest tick, docs/pil.md): on AVR the
#: case-3 mean period's drop 8440 -> 7975 over the axes' rest third, 465 / (2 / 3) = 697.5; on
#: Cortex-M the idle tick's drop halved per axis (QEMU has no case-3 run): (750 - 598) / 2,
#: (982 - 818) / 2.  AVR horner_step again after issue #10's cheaper ATmega evaluation
#: (docs/pil.md, "One asm statement per sample": the shared first product, theta* on 40 bits,
#: the unrolled Horner, the small traj_step): the worst period fell by 730 cycles
#: (11587 -> 10857), all of it counted to the 40 Horner steps, 130.3 - 730 / 40 = 112.1
PORTS: tuple[PortCost, ...] = (
    PortCost("ATmega328P (16 MHz)", "avr", 16e6, "cycles", idle_axis=2248.5, output_extra=225.0,
             horner_step=112.1, plausibility_axis=747.5, plausibility_axis_mean=536.0,
             rest_axis=697.5),
    PortCost("Cortex-M3 (72 MHz)", "cortex-m", 72e6, "instructions", idle_axis=317.0, output_extra=18.0,
             horner_step=24.9, plausibility_axis=146.0, plausibility_axis_mean=121.0,
             rest_axis=76.0),
    PortCost("Cortex-M0+ (48 MHz)", "cortex-m", 48e6, "instructions", idle_axis=409.5, output_extra=23.0,
             horner_step=49.7, plausibility_axis=188.0, plausibility_axis_mean=145.0,
             rest_axis=82.0),
)


def estimate(d: dict[str, Any]) -> list[dict[str, Any]]:
    """Per port: estimated worst and mean tick (cycles or instructions) and load (fraction of
    Ts) of the design data ``d`` (``pipeline.build``)."""
    axes = len(d["axis_order"])
    degree = int(d["trajectory"]["degree"])
    ff_axes = sum(1 for a in d["axis_order"] if d["axes"][a]["trajectory"]["ff_enabled"])
    ts = float(d["ts"])
    out = []
    for p in PORTS:
        idle = axes * p.idle_axis
        moving = (axes * p.output_extra
                  + p.horner_step * degree * (axes + ff_axes))
        worst = idle + axes * p.plausibility_axis + moving
        mean = (idle + axes * (p.plausibility_axis_mean - (1 - MOVING_FRACTION) * p.rest_axis)
                + MOVING_FRACTION * moving)
        budget = p.clock_hz * ts
        out.append({"port": p.name, "measure": p.measure, "worst": round(worst),
                    "mean": round(mean), "worst_load": round(worst / budget, 4),
                    "mean_load": round(mean / budget, 4)})
    return out


def warning(d: dict[str, Any]) -> str | None:
    """One line naming every port whose estimated worst period (the tick and its look-ahead)
    exceeds WARN_LOAD of Ts, or None."""
    left_out = {o["port"] for o in d.get("firmware", {}).get("left_out", [])}
    names = {p.name for p in PORTS if p.tree_port in left_out}   # not in the tree: no warning
    over = [e for e in d.get("cost_estimate") or estimate(d)
            if e["worst_load"] > WARN_LOAD and e["port"] not in names]
    if not over:
        return None
    ports = ", ".join(f"{e['port']} {e['worst']} {e['measure']} = "
                      f"{100 * e['worst_load']:.0f} %" for e in over)
    return (f"climbgen: warning: estimated worst period (tick + look-ahead) above "
            f"{100 * WARN_LOAD:.0f} % of ts = {float(d['ts']) * 1e3:g} ms on {ports} "
            f"(REPORT.md section 11)")
