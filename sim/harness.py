"""Load the generated firmware's host port (``libclimbgen.so``) and drive it with ctypes.

Nothing here re-implements the controller: every tick calls the real ``climbgen_tick()`` of the
generated C, built by the generated Makefile (``make host``), exactly as it will be flashed.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from climbgen.codegen.output import OutputError

FORMAT_VERSION = 1


class BuildError(OutputError):
    """The generated firmware did not build (or does not match); carries the compiler output."""


def build_arg(firmware: Path, build: Path) -> str:
    """``BUILD=<dir>`` for ``make -C firmware``: ``build`` relative to the firmware directory.

    make splits target names at spaces, so a BUILD path is never absolute: relative to the tree
    it leaves out the directories the two share (which may well hold spaces or non-ASCII
    letters).  OutputError if the relative path itself has a space (see :func:`build_host`).
    """
    rel = os.path.relpath(build.resolve(), firmware.resolve())
    if any(ch.isspace() for ch in rel):
        raise OutputError(f"{build}: make cannot build into a directory whose path relative to "
                          f"the firmware ({rel}) contains a space; use one beside the firmware")
    return f"BUILD={rel}"


def build_host(firmware: Path, build: Path) -> Path:
    """``make -C firmware BUILD=build <build>/host/libclimbgen.so`` (the library only, not the
    host example); returns the path of the shared library.

    A ``build`` whose path relative to the firmware has a space is built in a temporary
    directory and copied there (make cannot name such targets).
    """
    build = build.resolve()
    rel = os.path.relpath(build, firmware.resolve())
    if not any(ch.isspace() for ch in rel):
        _make_lib(firmware, build)
    else:
        with tempfile.TemporaryDirectory(prefix="climbgen-build-") as tmp:
            _make_lib(firmware, Path(tmp))
            shutil.copytree(tmp, build, dirs_exist_ok=True)
    return build / "host" / "libclimbgen.so"


def _make_lib(firmware: Path, build: Path) -> None:
    arg = build_arg(firmware, build)
    target = arg.removeprefix("BUILD=") + "/host/libclimbgen.so"
    r = subprocess.run(["make", "-s", "-C", str(firmware), target, arg],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise BuildError(f"make host failed in {firmware}:\n{r.stdout}{r.stderr}")


@dataclass(frozen=True)
class Outputs:
    """The bridge pins of one axis after a tick."""

    compare: int
    in1: int
    in2: int
    enable: int


class HostFirmware:
    """The firmware in this process; one robot per loaded library file."""

    def __init__(self, lib_path: Path) -> None:
        lib = ctypes.CDLL(str(lib_path))
        u8, u16, i16, i32, u32 = (ctypes.c_uint8, ctypes.c_uint16, ctypes.c_int16,
                                  ctypes.c_int32, ctypes.c_uint32)
        sig = {
            "host_hal_reset": (None, []), "host_init": (None, []), "host_tick": (None, []),
            "host_move": (u8, [u8, i32, u32, u32]), "host_idle": (u8, [u8]),
            "host_set_counter": (None, [u8, u16]), "host_compare": (u16, [u8]),
            "host_in1": (u8, [u8]), "host_in2": (u8, [u8]), "host_enable": (u8, [u8]),
            "host_position": (i32, [u8]), "host_reference_q4": (i32, [u8]),
            "host_desired_q4": (i32, [u8]), "host_command_q14": (i16, [u8]),
            "host_num_axes": (u8, []), "host_pwm_top": (u16, []), "host_ts_us": (u32, []),
            "host_counts_per_rev": (i32, [u8]), "host_format_version": (u16, []),
            "host_fault": (u8, [u8]), "host_fault_clear": (u8, [u8]),
            "host_quad_init": (None, [u8, u8, u8]), "host_feed_ab": (None, [u8, u8, u8]),
            "host_encoder_errors": (u16, [u8]),
        }
        for name, (res, args) in sig.items():
            fn = getattr(lib, name)
            fn.restype = res
            fn.argtypes = args
        if lib.host_format_version() != FORMAT_VERSION:
            raise BuildError(f"{lib_path}: format version {lib.host_format_version()} "
                             f"!= {FORMAT_VERSION}")
        self.lib = lib
        self.num_axes = int(lib.host_num_axes())
        self.pwm_top = int(lib.host_pwm_top())
        self.ts_s = lib.host_ts_us() * 1e-6

    def start(self, counters: list[int], levels: list[tuple[int, int]] | None = None) -> None:
        """Reset the HAL, present the initial counters (or, ISR mode, restart the decoders at
        the A/B ``levels``, count 0), run ``climbgen_init()``."""
        self.lib.host_hal_reset()
        for i, c in enumerate(counters):
            self.lib.host_set_counter(i, c & 0xFFFF)
        for i, (a, b) in enumerate(levels or []):
            self.lib.host_quad_init(i, a, b)
        self.lib.host_init()

    def move(self, axis: int, target: int, duration: int, dwell: int) -> bool:
        """``climbgen_move``: target in counts, durations in ticks."""
        return bool(self.lib.host_move(axis, target, duration, dwell))

    def tick(self, counters: list[int | None]) -> list[Outputs]:
        """Feed the 16-bit counters (None: leave that axis' counter, e.g. ISR mode), run one
        tick, return each axis' bridge outputs."""
        lib = self.lib
        for i, c in enumerate(counters):
            if c is not None:
                lib.host_set_counter(i, c & 0xFFFF)
        lib.host_tick()
        return [Outputs(lib.host_compare(i), lib.host_in1(i), lib.host_in2(i),
                        lib.host_enable(i)) for i in range(self.num_axes)]

    def feed_edges(self, axis: int, edges: list[tuple[int, int]]) -> None:
        """ISR mode: one pin-change event per (A, B) pair, in order (``enc_isr_feed``)."""
        for a, b in edges:
            self.lib.host_feed_ab(axis, a, b)

    def encoder_errors(self, axis: int) -> int:
        """ISR mode: invalid transitions the axis' decoder has counted."""
        return int(self.lib.host_encoder_errors(axis))

    def fault(self, axis: int) -> int:
        """``climbgen_fault``: the axis' latched fault code (0 = none)."""
        return int(self.lib.host_fault(axis))

    def fault_clear(self, axis: int) -> int:
        """``climbgen_fault_clear``: bumpless restart; returns the code that was cleared."""
        return int(self.lib.host_fault_clear(axis))

    def internals(self, axis: int) -> tuple[int, int, int, int]:
        """(position counts, reference Q4, desired Q4, command Q14) of the last tick."""
        lib = self.lib
        return (lib.host_position(axis), lib.host_reference_q4(axis),
                lib.host_desired_q4(axis), lib.host_command_q14(axis))
