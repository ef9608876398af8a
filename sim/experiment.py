"""Co-simulate the firmware's identification experiments (``experiment.c``) on the plant.

The generated firmware's host port runs ``exp_tick()`` once per Ts against one axis of
:class:`climbgen.sim.plant.Plant`; the CSV log the firmware writes through ``hal_log_write()`` is
collected from the host port's FIFO (``host_log_read``), exactly the bytes a robot would send
on its log UART.  Optional disturbances the plant itself does not model (see
:class:`BenchNoise`) are added here, between the firmware's pins and the plant.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass

import numpy as np

from .harness import BuildError, HostFirmware
from .plant import BridgeInput, Plant

#: Experiment kinds (experiment.h).
KINDS = {"ramp": 1, "steps": 2}
#: Read the log FIFO every this many ticks (it holds 16 KiB, a row is at most 64 bytes).
READ_EVERY = 64


@dataclass(frozen=True)
class BenchNoise:
    """Disturbances between the firmware and the plant, per tick of Ts.

    Attributes:
        torque_noise: white torque noise, as a PWM fraction (standard deviation per tick):
            the plant receives u + n, n ~ N(0, torque_noise), i.e. a torque K_u n (brake and
            drive have the same damping in the plant, so u = 0 + n is a pure torque too).
        glitch_prob: probability per tick that the counter the firmware reads is off by +-1
            count for that tick (a jittering encoder edge); the plant is not affected.
        phase: where inside its first count the wheel starts, in counts (0 <= phase < 1);
            None draws it uniformly.
        seed: of numpy.random.default_rng.
    """

    torque_noise: float = 0.0
    glitch_prob: float = 0.0
    phase: float | None = None
    seed: int = 0


def _declare(lib: ctypes.CDLL) -> None:
    u8, i32, u32 = ctypes.c_uint8, ctypes.c_int32, ctypes.c_uint32
    sig = {
        "host_exp_start": (u8, [u8, u8]), "host_exp_tick": (u8, []),
        "host_exp_stop": (None, []), "host_exp_running": (u8, []),
        "host_exp_position": (i32, []), "host_exp_reference": (i32, []),
        "host_exp_command": (i32, []),
        "host_log_read": (u32, [ctypes.c_char_p, u32]), "host_log_pending": (u32, []),
        "host_log_dropped": (u32, []), "host_log_reset": (None, []),
    }
    for name, (res, args) in sig.items():
        try:
            fn = getattr(lib, name)
        except AttributeError:
            raise BuildError(f"the host library has no {name}: regenerate the firmware") from None
        fn.restype = res
        fn.argtypes = args


def read_log(lib: ctypes.CDLL, buf: ctypes.Array) -> str:
    """Everything pending in the host port's log FIFO, as text."""
    parts = []
    while True:
        n = lib.host_log_read(buf, len(buf))
        if n == 0:
            return "".join(parts)
        parts.append(buf.raw[:n].decode("ascii"))


def run(fw: HostFirmware, plant: Plant, axis: str, index: int, kind: str,
        noise: BenchNoise = BenchNoise(), max_ticks: int = 10_000_000) -> str:
    """Run experiment ``kind`` ('ramp' or 'steps') on firmware axis ``index`` = plant axis
    ``axis`` until the firmware ends it; returns the CSV log the firmware wrote.

    The plant must have exactly this one axis; the firmware's other axes read a still
    counter.  Raises RuntimeError if the firmware dropped log chunks or never finished.
    """
    if kind not in KINDS:
        raise ValueError(f"kind = {kind!r}: 'ramp' or 'steps'")
    if plant.axes != (axis,):
        raise ValueError(f"the plant must have exactly the axis {axis!r} (has {plant.axes})")
    if not 0 <= index < fw.num_axes:
        raise ValueError(f"firmware axis {index} out of range (0..{fw.num_axes - 1})")
    lib = fw.lib
    _declare(lib)
    rng = np.random.default_rng(noise.seed)
    phase = float(rng.uniform()) if noise.phase is None else noise.phase
    k_counts = plant.params[axis].counts_per_rev / (2.0 * math.pi)
    plant.set_state(axis, phase / k_counts, 0.0)
    counters = [0] * fw.num_axes
    counters[index] = plant.counter16(axis)
    fw.start(counters)
    lib.host_log_reset()
    if not lib.host_exp_start(index, KINDS[kind]):
        raise RuntimeError(f"host_exp_start({index}, {kind}) refused")
    buf = ctypes.create_string_buffer(1 << 14)
    parts: list[str] = []
    top = fw.pwm_top
    set_counter, tick = lib.host_set_counter, lib.host_exp_tick
    compare, in1, in2, enable = lib.host_compare, lib.host_in1, lib.host_in2, lib.host_enable
    block = 4096
    n = 0
    while n < max_ticks:
        torque = (rng.normal(0.0, noise.torque_noise, block) if noise.torque_noise > 0
                  else np.zeros(block))
        glitch = np.zeros(block, dtype=np.int64)
        if noise.glitch_prob > 0:
            hit = rng.uniform(size=block) < noise.glitch_prob
            glitch[hit] = np.where(rng.uniform(size=int(hit.sum())) < 0.5, 1, -1)
        for j in range(block):
            set_counter(index, (plant.counts(axis) + int(glitch[j])) & 0xFFFF)
            if not tick():
                parts.append(read_log(lib, buf))
                if lib.host_log_dropped():
                    raise RuntimeError(f"the firmware dropped {lib.host_log_dropped()} log "
                                       "chunks")
                return "".join(parts)
            if enable(index) and in1(index) != in2(index):
                u = compare(index) / top * (1.0 if in1(index) else -1.0)
                b = BridgeInput.signed(u + float(torque[j]))
            elif enable(index):                      # brake: u = 0 (+ the torque noise)
                b = BridgeInput.signed(float(torque[j]))
            else:                                    # coast: no torque path through the bridge
                b = BridgeInput(0.0, False, False, enable=False)
            plant.step({axis: b})
            n += 1
            if n % READ_EVERY == 0:
                parts.append(read_log(lib, buf))
    raise RuntimeError(f"the experiment did not end within {max_ticks} ticks")
