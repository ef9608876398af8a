"""STM32 peripheral mapping of the Cortex-M port: which timers and pins each axis uses.

``[stm32.<family>]`` in robot.toml (family G0, F1 or F4, as ``-DCLIMBGEN_STM32_<family>``)
chooses the PWM timer and, per axis (``[stm32.<family>.axes.<name>]``), the PWM pin, the
encoder timer with its two pins and the two L298N direction pins.  Every key has a default,
the mapping climbgen used before the keys existed.  The keys, their defaults and ranges as the
docs show them are rows of the one key table (codegen/config_keys.py, scopes ``stm32`` and
``stm32_axis``); this module checks the values against the family's part.  The tables below
are the pins each family's part really has for each timer channel (GPIO ports A and B of the
boards the port is built for: STM32G071RB, STM32F103C8, STM32F411CE; datasheet
alternate-function tables), so a timer or pin the part does not have is refused at generation
time with the allowed set.  F1 parts use the default (not remapped) timer pins only: a remap
would need AFIO and, for PA15/PB3/PB4, switching JTAG off.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping

from .config_keys import key, names
from .errors import ConfigError

#: timer -> channel -> {pin: GPIO alternate function number} (F1: 0, fixed mapping).
TIMER_PINS: dict[str, dict[str, dict[int, dict[str, int]]]] = {
    "G0": {   # STM32G071RB (DS12232 AF tables): TIM1 AF2 (PB3/PB6 AF1), TIM2 AF2, TIM3 AF1
        "TIM1": {1: {"PA8": 2}, 2: {"PA9": 2, "PB3": 1}, 3: {"PA10": 2, "PB6": 1},
                 4: {"PA11": 2}},
        "TIM2": {1: {"PA0": 2, "PA5": 2, "PA15": 2}, 2: {"PA1": 2, "PB3": 2},
                 3: {"PA2": 2, "PB10": 2}, 4: {"PA3": 2, "PB11": 2}},
        "TIM3": {1: {"PA6": 1, "PB4": 1}, 2: {"PA7": 1, "PB5": 1}, 3: {"PB0": 1},
                 4: {"PB1": 1}},
    },
    "F1": {   # STM32F103C8 (RM0008 9.3.7, no remap)
        "TIM1": {1: {"PA8": 0}, 2: {"PA9": 0}, 3: {"PA10": 0}, 4: {"PA11": 0}},
        "TIM2": {1: {"PA0": 0}, 2: {"PA1": 0}, 3: {"PA2": 0}, 4: {"PA3": 0}},
        "TIM3": {1: {"PA6": 0}, 2: {"PA7": 0}, 3: {"PB0": 0}, 4: {"PB1": 0}},
        "TIM4": {1: {"PB6": 0}, 2: {"PB7": 0}, 3: {"PB8": 0}, 4: {"PB9": 0}},
    },
    "F4": {   # STM32F411CE (DS10314 table 9): TIM1/TIM2 AF1, TIM3/TIM4/TIM5 AF2; no PB11
        "TIM1": {1: {"PA8": 1}, 2: {"PA9": 1}, 3: {"PA10": 1}, 4: {"PA11": 1}},
        "TIM2": {1: {"PA0": 1, "PA5": 1, "PA15": 1}, 2: {"PA1": 1, "PB3": 1},
                 3: {"PA2": 1, "PB10": 1}, 4: {"PA3": 1}},
        "TIM3": {1: {"PA6": 2, "PB4": 2}, 2: {"PA7": 2, "PB5": 2}, 3: {"PB0": 2},
                 4: {"PB1": 2}},
        "TIM4": {1: {"PB6": 2}, 2: {"PB7": 2}, 3: {"PB8": 2}, 4: {"PB9": 2}},
        "TIM5": {1: {"PA0": 2}, 2: {"PA1": 2}, 3: {"PA2": 2}, 4: {"PA3": 2}},
    },
}
#: GPIO pins of ports A and B that the part has (F411CE: no PB11).
GPIO_PINS: dict[str, tuple[str, ...]] = {
    f: tuple(f"P{p}{i}" for p in "AB" for i in range(16) if not (f == "F4" and p + str(i) == "B11"))
    for f in TIMER_PINS
}
#: Pins the port never hands out, with the reason (named in the error).
RESERVED: dict[str, dict[str, str]] = {
    f: {"PA2": "the log UART's TX (USART2)", "PA13": "SWDIO", "PA14": "SWCLK",
        **({"PA15": "JTDI after reset (F1: remap not supported)",
            "PB3": "JTDO after reset (F1: remap not supported)",
            "PB4": "NJTRST after reset (F1: remap not supported)"} if f == "F1" else {})}
    for f in TIMER_PINS
}
#: Most axes per family: one encoder-mode timer per axis, one more timer for the PWM.
MAX_AXES = {f: len(t) - 1 for f, t in TIMER_PINS.items()}
#: The advanced-control timer (needs BDTR.MOE for its outputs); the others are general purpose.
ADVANCED_TIMERS = ("TIM1",)
#: RCC enable bit of each timer: (bus, bit).  bus "apb1"/"apb2" as in hal_stm32.c per family.
TIMER_RCC: dict[str, dict[str, tuple[str, int]]] = {
    "G0": {"TIM1": ("apb2", 11), "TIM2": ("apb1", 0), "TIM3": ("apb1", 1)},
    "F1": {"TIM1": ("apb2", 11), "TIM2": ("apb1", 0), "TIM3": ("apb1", 1), "TIM4": ("apb1", 2)},
    "F4": {"TIM1": ("apb2", 0), "TIM2": ("apb1", 0), "TIM3": ("apb1", 1), "TIM4": ("apb1", 2),
           "TIM5": ("apb1", 3)},
}
#: RCC enable bit of GPIO port A (B is the next bit) per family.
GPIO_RCC_BIT = {"G0": 0, "F1": 2, "F4": 0}

#: The defaults (the mapping before these keys existed): PWM on TIM1 CH1..4 = PA8..PA11,
#: encoders per family (TIM5 exists on F4 only and only on PA0/PA1, so there axis 0 takes TIM5
#: and the fourth axis TIM2 on PA15/PB3), direction pins PB12/PB13, PB14/PB15, PB0/PB1, PB8/PB9.
DEFAULT_PWM_TIMER: str = key("stm32", "pwm_timer").default
DEFAULT_ENCODERS: dict[str, tuple[tuple[str, str, str], ...]] = {
    "G0": (("TIM2", "PA0", "PA1"), ("TIM3", "PA6", "PA7")),
    "F1": (("TIM2", "PA0", "PA1"), ("TIM3", "PA6", "PA7"), ("TIM4", "PB6", "PB7")),
    "F4": (("TIM5", "PA0", "PA1"), ("TIM3", "PA6", "PA7"), ("TIM4", "PB6", "PB7"),
           ("TIM2", "PA15", "PB3")),
}
DEFAULT_DIR = (("PB12", "PB13"), ("PB14", "PB15"), ("PB0", "PB1"), ("PB8", "PB9"))

@dataclass(frozen=True)
class AxisPins:
    """One axis on one family: PWM channel and pin, encoder timer and pins, direction pins."""

    pwm_channel: int
    pwm_pin: str
    encoder_timer: str
    encoder_pins: tuple[str, str]
    dir_pins: tuple[str, str]


@dataclass(frozen=True)
class FamilyMap:
    """The peripherals of one STM32 family for the robot's axes (in axis order)."""

    family: str
    pwm_timer: str
    axes: tuple[AxisPins, ...]


def _allowed(values: Any) -> str:
    return ", ".join(values) if values else "none"


def _pin_order(pin: str) -> tuple[str, int]:
    return pin[1], int(pin[2:])


def _channel_of(family: str, timer: str, pin: str) -> int | None:
    for ch, pins in TIMER_PINS[family][timer].items():
        if pin in pins:
            return ch
    return None


def _free_pins(family: str, timer: str, channel: int) -> list[str]:
    reserved = RESERVED[family]
    return [p for p in TIMER_PINS[family][timer][channel] if p not in reserved]


def _pin_value(raw: Any, field: str, source: str) -> str:
    if not isinstance(raw, str):
        raise ConfigError(field, raw, "must be a pin name such as \"PA8\"", source)
    return raw.upper()


def _pin_pair(raw: Any, field: str, source: str) -> tuple[str, str]:
    if not isinstance(raw, list) or len(raw) != 2:
        raise ConfigError(field, raw, "must be a list of two pin names, e.g. [\"PA0\", \"PA1\"]",
                          source)
    return _pin_value(raw[0], f"{field}[0]", source), _pin_value(raw[1], f"{field}[1]", source)


class _Claims:
    """Pins and channels already given out in one family, to refuse a second use."""

    def __init__(self, family: str) -> None:
        self.family = family
        self.owner: dict[str, str] = {}

    def take(self, pin: str, field: str, source: str, shown: Any) -> None:
        reason = RESERVED[self.family].get(pin)
        if reason is not None:
            raise ConfigError(field, shown, f"{pin} is reserved on {self.family}: {reason}",
                              source)
        if pin in self.owner:
            raise ConfigError(field, shown, f"{pin} is already used by {self.owner[pin]}", source)
        self.owner[pin] = field


def _table(raw: Any, field: str, known: Iterable[str], source: str) -> Mapping[str, Any]:
    if raw is None:
        return {}
    if not isinstance(raw, Mapping):
        raise ConfigError(field, raw, "must be a table", source)
    known = tuple(known)
    for name in raw:
        if name not in known:
            raise ConfigError(f"{field}.{name}", raw[name],
                              f"unknown key (known: {_allowed(known)})", source)
    return raw


def _axis(family: str, index: int, name: str, table: Mapping[str, Any], pwm_timer: str,
          claims: _Claims, channels: dict[int, str], encoders: dict[str, str],
          source: str) -> AxisPins:
    prefix = f"stm32.{family}.axes.{name}"

    # PWM: the pin names the channel of pwm_timer
    channel_pins = {ch: _free_pins(family, pwm_timer, ch) for ch in TIMER_PINS[family][pwm_timer]}
    every = sorted((p for ps in channel_pins.values() for p in ps), key=_pin_order)
    field = f"{prefix}.pwm_pin"
    if "pwm_pin" in table:
        pin = _pin_value(table["pwm_pin"], field, source)
        shown: Any = table["pwm_pin"]
    else:
        free = channel_pins.get(index + 1, [])
        if not free:
            raise ConfigError(field, None, f"no default: channel {index + 1} of {pwm_timer} has "
                              f"no free pin on {family}; choose one of {_allowed(every)}", source)
        pin, shown = free[0], f"{free[0]} (default)"
    channel = _channel_of(family, pwm_timer, pin)
    if channel is None or pin not in every:
        raise ConfigError(field, shown, f"not a {pwm_timer} channel pin on {family} (allowed: "
                          f"{_allowed(every)})", source)
    if channel in channels:
        raise ConfigError(field, shown, f"{pwm_timer} CH{channel} already drives "
                          f"{channels[channel]}", source)
    claims.take(pin, field, source, shown)
    channels[channel] = f"axis {name}"
    pwm = pin

    # encoder: a timer in encoder mode, CH1 and CH2 pins
    field = f"{prefix}.encoder_timer"
    timers = [t for t in TIMER_PINS[family] if t != pwm_timer]
    defaults = DEFAULT_ENCODERS[family]
    if "encoder_timer" in table:
        timer = table["encoder_timer"]
        shown = timer
    else:
        timer = defaults[index][0] if index < len(defaults) else None
        if timer == pwm_timer or timer in encoders or timer is None:
            timer = next((t for t in timers if t not in encoders), None)
        shown = f"{timer} (default)"
    if not isinstance(timer, str) or timer.upper() not in timers:
        raise ConfigError(field, shown, f"not an encoder timer on {family} besides pwm_timer "
                          f"{pwm_timer} (allowed: {_allowed(timers)})", source)
    timer = timer.upper()
    if timer in encoders:
        raise ConfigError(field, shown, f"{timer} already counts {encoders[timer]}", source)
    encoders[timer] = f"axis {name}"
    field = f"{prefix}.encoder_pins"
    if "encoder_pins" in table:
        pins = _pin_pair(table["encoder_pins"], field, source)
    elif index < len(defaults) and defaults[index][0] == timer:
        pins = defaults[index][1], defaults[index][2]
    else:
        pins = (next(iter(_free_pins(family, timer, 1)), "-"),
                next(iter(_free_pins(family, timer, 2)), "-"))
    for k, (pin, ch) in enumerate(zip(pins, (1, 2))):
        allowed = _free_pins(family, timer, ch)
        one = table["encoder_pins"][k] if "encoder_pins" in table else f"{pin} (default)"
        if pin not in allowed:
            raise ConfigError(f"{field}[{k}]", one, f"not a {timer} CH{ch} pin on {family} "
                              f"(allowed: {_allowed(allowed)})", source)
        claims.take(pin, f"{field}[{k}]", source, one)

    # direction pins: plain GPIO outputs
    field = f"{prefix}.dir_pins"
    dirs = _pin_pair(table["dir_pins"], field, source) if "dir_pins" in table \
        else DEFAULT_DIR[index]
    for k, pin in enumerate(dirs):
        shown = table["dir_pins"][k] if "dir_pins" in table else f"{pin} (default)"
        if pin not in GPIO_PINS[family]:
            raise ConfigError(f"{field}[{k}]", shown, f"{pin} is not a GPIO pin of the {family} "
                              f"part (allowed: PA0..PA15, PB0..PB15"
                              f"{' except PB11' if family == 'F4' else ''}, not reserved)", source)
        claims.take(pin, f"{field}[{k}]", source, shown)
    return AxisPins(pwm_channel=channel, pwm_pin=pwm, encoder_timer=timer,
                    encoder_pins=pins, dir_pins=dirs)


def parse(raw: Any, axis_names: tuple[str, ...], source: str) -> tuple[FamilyMap, ...]:
    """Validate ``[stm32]`` against the families that can drive ``axis_names``.

    A family whose board drives fewer axes (:data:`MAX_AXES`) is left out of the tree, so a
    table for it is refused.  Returns one map per family that drives
    the axes (defaults where the file says nothing), in TIMER_PINS order.
    """
    top = _table(raw, "stm32", TIMER_PINS, source)
    out = []
    for family in TIMER_PINS:
        table = _table(top.get(family), f"stm32.{family}", names("stm32"), source)
        if len(axis_names) > MAX_AXES[family]:
            if table:
                raise ConfigError(f"stm32.{family}", dict(table), f"the {family} board drives at "
                                  f"most {MAX_AXES[family]} axes and is left out of the tree "
                                  f"(the robot has {len(axis_names)})", source)
            continue
        timer = table.get("pwm_timer", DEFAULT_PWM_TIMER)
        if not isinstance(timer, str) or timer.upper() not in TIMER_PINS[family]:
            raise ConfigError(f"stm32.{family}.pwm_timer", timer, f"not a timer of {family} "
                              f"(allowed: {_allowed(TIMER_PINS[family])})", source)
        timer = timer.upper()
        axes_raw = _table(table.get("axes"), f"stm32.{family}.axes", axis_names, source)
        claims = _Claims(family)
        channels: dict[int, str] = {}
        encoders: dict[str, str] = {}
        axes = tuple(_axis(family, i, name,
                           _table(axes_raw.get(name), f"stm32.{family}.axes.{name}",
                                  names("stm32_axis"), source),
                           timer, claims, channels, encoders, source)
                     for i, name in enumerate(axis_names))
        out.append(FamilyMap(family=family, pwm_timer=timer, axes=axes))
    return tuple(out)


def _port_pin(pin: str) -> tuple[str, int]:
    return pin[1], int(pin[2:])


def _af(family: str, timer: str, pin: str) -> int:
    ch = _channel_of(family, timer, pin)
    assert ch is not None, (family, timer, pin)
    return TIMER_PINS[family][timer][ch][pin]


def render_data(m: FamilyMap) -> dict[str, Any]:
    """The template data of one family's mapping: registers, enable masks, pins, AF numbers."""
    f = m.family
    rcc = {"apb1": 0, "apb2": 0}
    timers = [m.pwm_timer, *(a.encoder_timer for a in m.axes)]
    for t in timers:
        bus, bit = TIMER_RCC[f][t]
        rcc[bus] |= 1 << bit
    pins = [a.pwm_pin for a in m.axes] + [p for a in m.axes for p in (*a.encoder_pins,
                                                                     *a.dir_pins)]
    gpio = 1 << GPIO_RCC_BIT[f]                    # GPIOA always: the log UART's TX is PA2
    for p in pins:
        gpio |= 1 << (GPIO_RCC_BIT[f] + "AB".index(p[1]))
    ccmr = [0, 0]
    ccer = 0
    axes = []
    for i, a in enumerate(m.axes):
        ch = a.pwm_channel
        shift = 4 if ch % 2 == 1 else 12           # OCxM of channels 1/3 and 2/4
        ccmr[(ch - 1) // 2] |= (4 << shift) | (1 << (shift - 1))   # forced low, preload
        ccer |= 1 << (4 * (ch - 1))
        port, pin = _port_pin(a.pwm_pin)
        (ea_port, ea_pin), (eb_port, eb_pin) = (_port_pin(p) for p in a.encoder_pins)
        (d1_port, d1_pin), (d2_port, d2_pin) = (_port_pin(p) for p in a.dir_pins)
        axes.append({
            "index": i, "pwm_channel": ch, "pwm_pin": a.pwm_pin, "pwm_port": port,
            "pwm_peripheral": f"{m.pwm_timer} CH{ch}",
            "pwm_num": pin, "pwm_af": _af(f, m.pwm_timer, a.pwm_pin),
            "pwm_ccmr": f"CCMR{(ch + 1) // 2}", "pwm_shift": shift,
            "enc_timer": a.encoder_timer, "enc_pins": "/".join(a.encoder_pins),
            "a_port": ea_port, "a_pin": ea_pin, "b_port": eb_port, "b_pin": eb_pin,
            "a_af": _af(f, a.encoder_timer, a.encoder_pins[0]),
            "b_af": _af(f, a.encoder_timer, a.encoder_pins[1]),
            "in1_pin": a.dir_pins[0], "in1_port": d1_port, "in1_num": d1_pin,
            "in2_pin": a.dir_pins[1], "in2_port": d2_port, "in2_num": d2_pin,
        })
    return {"pwm_timer": m.pwm_timer, "pwm_advanced": int(m.pwm_timer in ADVANCED_TIMERS),
            "rcc_gpio": gpio, "rcc_apb1": rcc["apb1"], "rcc_apb2": rcc["apb2"],
            "ccmr1": ccmr[0], "ccmr2": ccmr[1], "ccer": ccer, "axes": axes,
            "timers": sorted(set(timers))}


def default_maps(axis_names: tuple[str, ...]) -> tuple[FamilyMap, ...]:
    """The default mapping of every family that drives ``axis_names``."""
    return parse(None, axis_names, "defaults")
