"""Firmware I/O data: what the encoder, L298N, control-tick, HAL and port templates need.

``firmware_data(spec)`` returns plain, JSON-ready data (``d["firmware"]`` of the render input):
the PWM mapping in integer timer ticks, per-axis encoder/motor configuration, the file lists of
the generated tree, the compiler flags, and for each port the timer settings (prescalers, reload
values) computed here for the port's clock, with the frequency each one really achieves.  Every
choice is made here; the templates only print it.  The C static asserts recompute the same
relations from the printed primary numbers, so a port built for another clock (or with a hand
edit) fails to compile instead of running at the wrong rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

from . import stm32_map
from .config import RobotSpec

#: Q14 command scale of the controller (1.0 == full PWM), see :mod:`climbgen.codegen.fixedpoint`.
CMD_ONE = 1 << 14

#: Core sources of every build, in link order.  ``trajectory.c`` comes from the trajectory
#: templates; the list is the architecture's contract, not a render result.
CORE_SOURCES = ("climbgen.c", "encoder.c", "fault.c", "gpi_controller.c", "l298n.c",
                "trajectory.c", "experiment.c")
CORE_HEADERS = ("climbgen.h", "climbgen_config.h", "encoder.h", "fault.h", "gpi_controller.h",
                "hal.h", "l298n.h", "trajectory.h", "experiment.h")

#: The warning set every generated C file must pass, on every compiler, as errors.
WARN_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wsign-conversion",
              "-Wshadow", "-Wdouble-promotion", "-Werror")

#: Library build flags of the PlatformIO manifests: the warning set without -std (the
#: framework chooses the dialect; the sources are C99) and without -Werror (a user's compiler).
PIO_FLAGS = tuple(f for f in WARN_FLAGS if f not in ("-std=c99", "-Werror"))
#: The Arduino library's example sketches (ports/avr/examples/<name>/<name>.ino).
ARDUINO_EXAMPLES = ("climbgen_controller", "climbgen_experiment", "climbgen_move")

#: Largest allowed deviation of a port's real PWM frequency from ``pwm_frequency_hz``.
PWM_TOLERANCE_PERCENT = 1
#: Largest allowed deviation of a port's real tick period from ``ts`` (the design assumes Ts).
TICK_TOLERANCE_PPM = 100

#: Example motion of the generated example programs: one wheel revolution out and back.
EXAMPLE_MOVE_S = 2.0
EXAMPLE_DWELL_S = 0.5
EXAMPLE_PRINT_EVERY = 100
#: The AVR port drives at most this many axes (Timer1 has two PWM outputs, OC1A/OC1B).
AVR_MAX_AXES = 2

AVR_F_CPU_HZ = 16_000_000
AVR_TIMER1_PRESCALERS = {1: 1, 8: 2, 64: 3, 256: 4, 1024: 5}          # N -> CS12:0
AVR_TIMER2_PRESCALERS = {1: 1, 8: 2, 32: 3, 64: 4, 128: 5, 256: 6, 1024: 7}  # N -> CS22:0


@dataclass(frozen=True)
class CortexTarget:
    """One Cortex-M board the port is built for (STM32, register level).

    The clock comes from the internal RC oscillator (HSI) through the PLL, so no crystal is
    assumed: ``pll`` holds the divider/multiplier values written to RCC, ``sysclk_hz`` what they
    give (checked in :func:`_check_clock` here and by static asserts in the C).
    """

    name: str          # also the build directory and linker script name
    cpu: str           # -mcpu
    family: str        # G0 | F1 | F4 (RCC/GPIO flavour)
    board: str
    hsi_hz: int
    pll: tuple[tuple[str, int], ...]
    sysclk_hz: int     # core clock after clock_init
    pwm_timer_hz: int  # timer kernel clock: sysclk (APB2 undivided; APB1 timers at 2 x PCLK1)
    flash_latency: int
    flash: tuple[int, int]
    ram: tuple[int, int]
    openocd_target: str
    max_axes: int      # encoder-mode timers besides the PWM timer (stm32_map.MAX_AXES)


CORTEX_TARGETS = (
    # HSI16 / M 1 * N 8 = 128 MHz VCO, / R 2 = 64 MHz; 2 wait states (range 1, <= 64 MHz)
    CortexTarget("stm32g071", "cortex-m0plus", "G0", "NUCLEO-G071RB", 16_000_000,
                 (("m", 1), ("n", 8), ("r", 2)), 64_000_000, 64_000_000, 2,
                 (0x08000000, 128 * 1024), (0x20000000, 36 * 1024), "target/stm32g0x.cfg",
                 2),                                      # TIM2, TIM3 (TIM15/16/17: no encoder mode)
    # HSI 8 MHz / 2 * PLLMUL 16 = 64 MHz (the most without a crystal); 2 wait states; APB1 / 2
    CortexTarget("stm32f103", "cortex-m3", "F1", "Blue Pill (STM32F103C8)", 8_000_000,
                 (("mul", 16),), 64_000_000, 64_000_000, 2,
                 (0x08000000, 64 * 1024), (0x20000000, 20 * 1024), "target/stm32f1x.cfg",
                 3),                                      # TIM2, TIM3, TIM4
    # HSI16 / M 8 * N 96 = 192 MHz VCO, / P 2 = 96 MHz, / Q 4 = 48 MHz; 3 wait states; APB1 / 2
    CortexTarget("stm32f411", "cortex-m4", "F4", "Black Pill (STM32F411CE)", 16_000_000,
                 (("m", 8), ("n", 96), ("p", 2), ("q", 4)), 96_000_000, 96_000_000, 3,
                 (0x08000000, 512 * 1024), (0x20000000, 128 * 1024), "target/stm32f4x.cfg",
                 4),                                      # TIM2, TIM3, TIM4, TIM5
)


def _check_clock(t: CortexTarget) -> None:
    """The PLL settings of ``t`` give its sysclk_hz (a wrong table entry is a climbgen bug)."""
    pll = dict(t.pll)
    if t.family == "F1":
        hz = t.hsi_hz // 2 * pll["mul"]
    elif t.family == "G0":
        hz = t.hsi_hz // pll["m"] * pll["n"] // pll["r"]
    else:
        hz = t.hsi_hz // pll["m"] * pll["n"] // pll["p"]
    assert hz == t.sysclk_hz, (t.name, hz)


#: Input filter of the encoder timers (ICxF): 3 = 8 samples at the timer clock (125 ns at 64 MHz).
ENCODER_FILTER = 3

#: QEMU machines that run the host example on each CPU (semihosting), with their memory maps.
QEMU_TARGETS = (
    {"name": "m0plus", "cpu": "cortex-m0plus", "machine": "microbit", "ld": "qemu_microbit.ld"},
    {"name": "m3", "cpu": "cortex-m3", "machine": "mps2-an385", "ld": "qemu_mps2.ld"},
    {"name": "m4", "cpu": "cortex-m4", "machine": "mps2-an386", "ld": "qemu_mps2.ld"},
)
QEMU_MEMORY = {
    "qemu_microbit.ld": ((0x00000000, 256 * 1024), (0x20000000, 16 * 1024)),
    "qemu_mps2.ld": ((0x00000000, 4 * 1024 * 1024), (0x20000000, 4 * 1024 * 1024)),
}
#: The generated linker memory maps (one template, ports/cortex-m/memory.ld.j2, per path).
MEMORY_SCRIPTS = (*(f"ports/cortex-m/{t.name}.ld" for t in CORTEX_TARGETS),
                  *(f"ports/cortex-m/{name}" for name in QEMU_MEMORY))


def round_half_up(x: Fraction) -> int:
    """round(x), ties towards +infinity, exactly."""
    return math.floor(x + Fraction(1, 2))


def min_compare(min_duty: float, pwm_top: int) -> int:
    """Smallest compare value of a nonzero command (timer ticks); 0 = no deadband compensation."""
    return round_half_up(decimal(min_duty) * pwm_top)


def _error_ppm(actual: Fraction, wanted: Fraction) -> int:
    return round_half_up(abs(actual - wanted) / wanted * 1_000_000)


def decimal(x: float) -> Fraction:
    """The exact value of a number as the user wrote it (0.001 is 1/1000, not a binary float)."""
    return Fraction(repr(x))


def pwm_timer(clock_hz: int, pwm_top: int, freq_hz: int,
              prescalers: list[int] | range) -> dict[str, Any]:
    """The prescaler N (of ``prescalers``) whose PWM frequency clock/(N (top+1)) is closest.

    ``prescalers`` is a list of allowed values or a ``range`` (every value allowed); for a
    range only the two neighbours of the ideal N are candidates (frequency is monotonic in N).
    """
    wanted = Fraction(freq_hz)

    def actual(n: int) -> Fraction:
        return Fraction(clock_hz, n * (pwm_top + 1))

    if isinstance(prescalers, range):
        ideal = math.floor(Fraction(clock_hz, pwm_top + 1) / wanted)
        lo, hi = prescalers[0], prescalers[-1]
        candidates = sorted({min(max(k, lo), hi) for k in (ideal, ideal + 1)})
    else:
        candidates = sorted(prescalers)
    n = min(candidates, key=lambda k: (abs(actual(k) - wanted), k))
    err = _error_ppm(actual(n), wanted)
    return {"prescaler": n, "actual_hz": float(actual(n)), "error_ppm": err,
            "ok": err <= PWM_TOLERANCE_PERCENT * 10_000}


def tick_timer(clock_hz: int, ts: Fraction, prescalers: list[int],
               max_counts: int) -> dict[str, Any]:
    """Prescaler N and period (counts, 1..max_counts) whose tick N*counts/clock is closest to ts.

    Among equally good choices the smallest prescaler wins (finest resolution).
    """
    wanted = ts * clock_hz                      # timer input clocks per tick
    best: tuple[Fraction, int, int] | None = None
    for n in sorted(prescalers):
        counts = min(max(round_half_up(wanted / n), 1), max_counts)
        err = abs(Fraction(n * counts) - wanted)
        if best is None or err < best[0]:
            best = (err, n, counts)
    assert best is not None
    _, n, counts = best
    actual = Fraction(n * counts, clock_hz)
    err = _error_ppm(actual, ts)
    return {"prescaler": n, "counts": counts, "actual_s": float(actual), "error_ppm": err,
            "ok": err <= TICK_TOLERANCE_PPM}


def toy_wheel(a: float, b: float, counts_per_rev: int, ts: Fraction) -> dict[str, int]:
    """The host example's integer wheel: speed' = A duty - B speed, Euler at Ts.

    acc_full_q16: A Ts^2 in counts/tick^2 at full duty, Q16, clamped to 32767 (so that the C
    product with a duty in compare ticks fits int32); decay_q16: B Ts, Q16, clamped to 65536.
    """
    counts_per_rad = Fraction(counts_per_rev) / Fraction(2 * math.pi)
    acc = round_half_up(decimal(a) * ts * ts * counts_per_rad * 65536)
    decay = round_half_up(decimal(b) * ts * 65536)
    return {"acc_full_q16": min(acc, 32767), "decay_q16": min(decay, 65536)}


def _axes(spec: RobotSpec, ts: Fraction) -> list[dict[str, Any]]:
    return [{"name": ax.name, "index": i, "counts_per_rev": ax.counts_per_rev,
             "invert_encoder": int(ax.invert_encoder), "invert_motor": int(ax.invert_motor),
             "min_compare": min_compare(spec.axis_min_duty(ax), spec.pwm_top),
             "toy": toy_wheel(ax.A, ax.B, ax.counts_per_rev, ts)}
            for i, ax in enumerate(spec.axes)]


#: Cycle budget of one climbgen_service() slice on the ATmega328P: the main loop starts a slice
#: only while at least this many cycles remain before the next tick compare, so preparing a move
#: never delays a tick.  Measured worst slice 4,247 cycles (PIL probe "service", `make bench
#: BENCH=pil_cost`: a preparation slice of about 3,640 (T2) after the look-ahead found nothing
#: to do; one look-ahead sample is about 2,800), plus 12.5 % margin, rounded up to 64 cycles
#: (a Timer2 count at the 1 ms tick); tests/test_emulate.py holds it (zero late ticks in case3
#: on the image).
AVR_SERVICE_SLICE_CYCLES = 4800


def _avr(spec: RobotSpec, ts: Fraction, freq_hz: int) -> dict[str, Any]:
    """ATmega328P (Arduino Uno): Timer1 fast PWM (mode 14, TOP = ICR1), Timer2 CTC tick."""
    pwm = pwm_timer(AVR_F_CPU_HZ, spec.pwm_top, freq_hz, sorted(AVR_TIMER1_PRESCALERS))
    pwm["cs_bits"] = AVR_TIMER1_PRESCALERS[pwm["prescaler"]]
    tick = tick_timer(AVR_F_CPU_HZ, ts, sorted(AVR_TIMER2_PRESCALERS), 256)
    tick["cs_bits"] = AVR_TIMER2_PRESCALERS[tick["prescaler"]]
    tick["ocr"] = tick["counts"] - 1
    tick["service_slice_cycles"] = AVR_SERVICE_SLICE_CYCLES
    tick["service_window_counts"] = -(-AVR_SERVICE_SLICE_CYCLES // tick["prescaler"])  # ceil
    # Pins: encoder A/B on PD2/PD3 (D2/D3) and PD4/PD5 (D4/D5), all on PCINT2; PWM on OC1A
    # (PB1, D9) and OC1B (PB2, D10); IN1..IN4 on PC0..PC3 (A0..A3).
    pins = []
    for i, ax in enumerate(spec.axes[:AVR_MAX_AXES]):
        pins.append({
            "axis": ax.name, "index": i,
            "enc_a_bit": 2 + 2 * i, "enc_b_bit": 3 + 2 * i,
            "enc_a_pcint": 18 + 2 * i, "enc_b_pcint": 19 + 2 * i,
            "enc_a_pin": f"D{2 + 2 * i}", "enc_b_pin": f"D{3 + 2 * i}",
            "oc": "AB"[i], "pwm_bit": 1 + i, "pwm_pin": f"D{9 + i}",
            "enable_name": "ENA" if i == 0 else "ENB",
            "in1_bit": 2 * i, "in2_bit": 2 * i + 1,
            "in1_pin": f"A{2 * i}", "in2_pin": f"A{2 * i + 1}",
            "in1_name": f"IN{2 * i + 1}", "in2_name": f"IN{2 * i + 2}",
        })
    return {"f_cpu_hz": AVR_F_CPU_HZ, "pwm": pwm, "tick": tick, "pins": pins,
            "fits": len(spec.axes) <= AVR_MAX_AXES, "max_axes": AVR_MAX_AXES,
            "pcint_mask": sum((1 << p["enc_a_bit"]) | (1 << p["enc_b_bit"]) for p in pins),
            "in_mask": sum((1 << p["in1_bit"]) | (1 << p["in2_bit"]) for p in pins),
            "pwm_mask": sum(1 << p["pwm_bit"] for p in pins),
            "mcu": "atmega328p", "avrdude_part": "m328p", "avrdude_programmer": "arduino",
            "avrdude_baud": 115200}


def _summary(maps: dict[str, dict[str, Any]], i: int, key: str) -> str:
    """One wiring value of axis i over the families: "PA8" or "F4: PA0, G0/F1: PA5"."""
    by_value: dict[str, list[str]] = {}
    for family, m in maps.items():
        if i < len(m["axes"]):
            by_value.setdefault(str(m["axes"][i][key]), []).append(family)
    if len(by_value) == 1:
        return next(iter(by_value))
    return "; ".join(f"{'/'.join(fs)}: {v}" for v, fs in by_value.items())


def port_capacity(spec: RobotSpec) -> list[dict[str, Any]]:
    """Ports (and STM32 targets) that cannot drive the robot's axes: they are left out of the
    generated tree, each with one warning line (``message``)."""
    n = len(spec.axes)
    out = []
    if n > AVR_MAX_AXES:
        out.append({"port": "avr", "max_axes": AVR_MAX_AXES, "axes": n, "message":
                    f"port avr (ATmega328P) drives at most {AVR_MAX_AXES} axes, the robot has "
                    f"{n}: left out of the tree (ports/avr)"})
    for t in CORTEX_TARGETS:
        if n > t.max_axes:
            out.append({"port": t.name, "max_axes": t.max_axes, "axes": n, "message":
                        f"port cortex-m target {t.name} ({t.board}) drives at most "
                        f"{t.max_axes} axes, the robot has {n}: left out of the tree"})
    return out


def _cortex(spec: RobotSpec, ts: Fraction, freq_hz: int) -> dict[str, Any]:
    """STM32 targets that can drive the axes: encoder-mode timers, TIM1 PWM, SysTick tick."""
    targets = []
    memory: dict[str, dict[str, int]] = {}
    n = len(spec.axes)
    # robot.toml's mapping; the defaults for a spec built without one (or for other axes)
    maps = {m.family: m for m in stm32_map.default_maps(tuple(a.name for a in spec.axes))}
    maps.update((m.family, m) for m in spec.stm32 if len(m.axes) == n)
    for t in CORTEX_TARGETS:
        if n > t.max_axes:
            continue
        _check_clock(t)
        assert t.max_axes == stm32_map.MAX_AXES[t.family], t.name
        pins = stm32_map.render_data(maps[t.family])
        pwm = pwm_timer(t.pwm_timer_hz, spec.pwm_top, freq_hz, range(1, 65537))
        pwm["psc"] = pwm["prescaler"] - 1
        tick = tick_timer(t.sysclk_hz, ts, [1], 1 << 24)
        tick["reload"] = tick["counts"] - 1
        targets.append({"name": t.name, "cpu": t.cpu, "family": t.family, "board": t.board,
                        "sysclk_hz": t.sysclk_hz, "pwm_timer_hz": t.pwm_timer_hz, "pwm": pwm,
                        "systick": tick, "openocd_target": t.openocd_target,
                        "ld": f"{t.name}.ld", "hsi_hz": t.hsi_hz, "pll": dict(t.pll),
                        "flash_latency": t.flash_latency, "max_axes": t.max_axes,
                        "map": pins})
        memory[f"ports/cortex-m/{t.name}.ld"] = {
            "flash_origin": t.flash[0], "flash_length": t.flash[1],
            "ram_origin": t.ram[0], "ram_length": t.ram[1], "what": f"{t.name} ({t.board})"}
    for name, (flash, ram) in QEMU_MEMORY.items():
        machines = ", ".join(q["machine"] for q in QEMU_TARGETS if q["ld"] == name)
        memory[f"ports/cortex-m/{name}"] = {
            "flash_origin": flash[0], "flash_length": flash[1],
            "ram_origin": ram[0], "ram_length": ram[1], "what": f"QEMU {machines}"}
    # Pins: per family from robot.toml [stm32.<family>] (climbgen.codegen.stm32_map); the summary
    # rows list a value once when every family uses it.
    maps = {t["family"]: t["map"] for t in targets}
    pins = []
    for i, ax in enumerate(spec.axes[:max((t["max_axes"] for t in targets), default=0)]):
        pins.append({"axis": ax.name, "index": i,
                     "enc_timer": _summary(maps, i, "enc_timer"),
                     "enc_pins": _summary(maps, i, "enc_pins"),
                     "pwm": _summary(maps, i, "pwm_peripheral"),
                     "pwm_pin": _summary(maps, i, "pwm_pin"),
                     "enable_name": f"EN{'ABCD'[i]}",
                     "in1_pin": _summary(maps, i, "in1_pin"),
                     "in2_pin": _summary(maps, i, "in2_pin"),
                     "in1_name": f"IN{2 * i + 1}", "in2_name": f"IN{2 * i + 2}"})
    names = [t["name"] for t in targets]
    default = CORTEX_TARGETS[1].name if CORTEX_TARGETS[1].name in names else \
        (names[0] if names else "")
    return {"targets": targets, "memory": memory, "qemu": list(QEMU_TARGETS), "pins": pins,
            "encoder_filter": ENCODER_FILTER, "flash_default": default}


def firmware_data(spec: RobotSpec) -> dict[str, Any]:
    """``d["firmware"]``: all numbers and flags of the firmware around the controller.

    Units: compare values and pwm_top in timer ticks (duty = compare / pwm_top at the ends,
    within one tick in between, see the port READMEs), frequencies in Hz, ticks in Ts.
    """
    ts = decimal(spec.ts_s)
    freq_hz = round_half_up(decimal(spec.pwm_frequency_hz))
    top = spec.pwm_top
    lo = min_compare(spec.min_duty, top)
    n_ticks = round_half_up(Fraction(EXAMPLE_MOVE_S) / ts)
    n_dwell = round_half_up(Fraction(EXAMPLE_DWELL_S) / ts)
    return {
        "pwm_frequency_hz": freq_hz,
        "pwm_period_ticks": top + 1,
        "pwm_tolerance_percent": PWM_TOLERANCE_PERCENT,
        "tick_tolerance_ppm": TICK_TOLERANCE_PPM,
        "zero_brake": int(spec.zero_command == "brake"),
        "zero_command": spec.zero_command,
        "min_compare": lo,
        "cmd_one": CMD_ONE,
        "axes": _axes(spec, ts),
        "left_out": port_capacity(spec),
        "example": {"duration_ticks": n_ticks,
                    "dwell_ticks": n_dwell,
                    "duration_s": EXAMPLE_MOVE_S, "dwell_s": EXAMPLE_DWELL_S,
                    "ticks": 2 * (n_ticks + n_dwell),
                    "print_every": EXAMPLE_PRINT_EVERY},
        "core_sources": list(CORE_SOURCES),
        "core_headers": list(CORE_HEADERS),
        "warn_flags": list(WARN_FLAGS),
        "pio_flags": list(PIO_FLAGS),
        "arduino_examples": list(ARDUINO_EXAMPLES),
        "ports": {"avr": _avr(spec, ts, freq_hz), "cortex_m": _cortex(spec, ts, freq_hz)},
    }
