"""Shared helpers of the firmware tests: generate a tree into a scratch directory and build it.

Everything is written below the directory the caller passes (a pytest tmp_path).
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

from climbgen import cli
from climbgen.codegen import arduino_library, config, output, pipeline, render
from climbgen.codegen.firmware_data import WARN_FLAGS  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
WARN = list(WARN_FLAGS)   # the one warning set (codegen/firmware_data.py)

def design(spec: config.RobotSpec | None = None) -> dict[str, Any]:
    """The render input of ``spec`` (default: the paper's robot, pole -50)."""
    return pipeline.build(spec or config.paper_robot())


def robot(left: dict[str, Any] | None = None, right: dict[str, Any] | None = None,
          axes: dict[str, Any] | None = None, **top: Any) -> dict[str, Any]:
    """The render input of the paper's two axes with extra keys (robot.toml semantics)."""
    if axes is None:
        axes = {"left": {"A": 159.0, "B": 11.0, "counts_per_rev": 1200, **(left or {})},
                "right": {"A": 260.0, "B": 13.0, "counts_per_rev": 1200, **(right or {})}}
    return pipeline.build(config.from_mapping({**top, "axes": axes}))


def generate(out: Path, data: dict[str, Any] | None = None) -> dict[str, Any]:
    """Render ``data`` (default: the paper's design) into ``out``; returns the data."""
    data = data if data is not None else design()
    output.write_tree(out, render.render(data))
    return data


def climbgen(*args: str) -> tuple[int, str, str]:
    """``climbgen ARGS`` in this process: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main(list(args))
    return status, out.getvalue(), err.getvalue()


def run(cmd: list[str], cwd: Path | None = None, timeout: float = 120) -> str:
    """Run a command; on failure raise with its full output."""
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise AssertionError(f"{' '.join(map(str, cmd))} failed ({proc.returncode}):\n"
                             f"{proc.stdout}\n{proc.stderr}")
    return proc.stdout


def shared_lib(tree: Path, extra_c: str = "", name: str = "libtest.so",
               extra_flags: tuple[str, ...] = ()) -> ctypes.CDLL:
    """Build the core sources + host port (+ ``extra_c``, a test shim) into a loadable library."""
    srcs = [tree / s for s in json.loads((tree / "design.json").read_text())["firmware"][
        "core_sources"]] + [tree / "ports" / "host" / "hal_host.c"]
    if extra_c:
        shim = tree / f"{name}.shim.c"
        shim.write_text(extra_c)
        srcs.append(shim)
    lib = tree / name
    run(["gcc", *WARN, "-O2", "-fPIC", "-shared", *extra_flags, f"-I{tree}",
         f"-I{tree / 'ports' / 'host'}", "-o", str(lib), *map(str, srcs)])
    return ctypes.CDLL(str(lib))


def have(tool: str) -> bool:
    """Is ``tool`` on PATH?"""
    return shutil.which(tool) is not None


UBSAN = ("-fsanitize=undefined", "-fno-sanitize-recover=all")
_TREES: dict[str, tuple[Path, dict[str, Any]]] = {}


def cached_tree(factory: Any, key: str = "default",
                data: dict[str, Any] | None = None) -> tuple[Path, dict[str, Any]]:
    """A generated tree per ``key``, once per test session (``factory``: tmp_path_factory)."""
    if key not in _TREES:
        tree = factory.mktemp(f"fw-{key}") / "firmware"
        _TREES[key] = (tree, generate(tree, data))
    return _TREES[key]


_LIBRARIES: dict[str, Path] = {}


def cached_library(factory: Any, key: str = "default") -> Path:
    """The Arduino library (``climbgen --arduino``'s layout) of :func:`cached_tree` ``key``,
    written once per test session into ``<scratch>/climbgen``."""
    if key not in _LIBRARIES:
        tree, _ = cached_tree(factory, key)
        lib = factory.mktemp(f"arduino-{key}") / arduino_library.LIBRARY_NAME
        output.write_tree(lib, arduino_library.from_tree(tree))
        _LIBRARIES[key] = lib
    return _LIBRARIES[key]


# ---- ctypes mirrors of the generated structs (host ABI) ----

class EncCfg(ctypes.Structure):
    """enc_cfg_t"""
    _fields_ = [("counts_per_rev", ctypes.c_int32), ("invert", ctypes.c_uint8)]


class EncState(ctypes.Structure):
    """enc_state_t"""
    _fields_ = [("pos", ctypes.c_uint32), ("last_raw", ctypes.c_uint16)]


class EncQuad(ctypes.Structure):
    """enc_quad_t"""
    _fields_ = [("count", ctypes.c_uint16), ("errors", ctypes.c_uint16), ("ab", ctypes.c_uint8)]


class L298nCfg(ctypes.Structure):
    """l298n_cfg_t"""
    _fields_ = [("pwm_top", ctypes.c_uint16), ("min_compare", ctypes.c_uint16),
                ("zero_brake", ctypes.c_uint8), ("invert", ctypes.c_uint8)]


class L298nOut(ctypes.Structure):
    """l298n_out_t"""
    _fields_ = [("compare", ctypes.c_uint16), ("in1", ctypes.c_uint8), ("in2", ctypes.c_uint8),
                ("enable", ctypes.c_uint8)]


def declare(lib: ctypes.CDLL) -> ctypes.CDLL:
    """Set the ctypes signatures of the generated modules and the host port API."""
    c = ctypes
    u8, u16, u32, i16, i32 = c.c_uint8, c.c_uint16, c.c_uint32, c.c_int16, c.c_int32
    sigs: dict[str, tuple[Any, list[Any]]] = {
        "enc_init": (None, [c.POINTER(EncState), u16, i32]),
        "enc_update": (i32, [c.POINTER(EncCfg), c.POINTER(EncState), u16]),
        "enc_position": (i32, [c.POINTER(EncState)]),
        "enc_quad_init": (None, [c.POINTER(EncQuad), u8, u8]),
        "enc_isr_feed": (None, [c.POINTER(EncQuad), u8, u8]),
        "l298n_map": (None, [c.POINTER(L298nCfg), i16, c.POINTER(L298nOut)]),
        "l298n_brake": (None, [c.POINTER(L298nCfg), c.POINTER(L298nOut)]),
        "host_hal_reset": (None, []), "host_init": (None, []), "host_tick": (None, []),
        "host_run": (None, [u32]),
        "host_move": (u8, [u8, i32, u32, u32]), "host_idle": (u8, [u8]),
        "host_set_counter": (None, [u8, u16]), "host_counter": (u16, [u8]),
        "host_quad_init": (None, [u8, u8, u8]), "host_feed_ab": (None, [u8, u8, u8]),
        "host_encoder_errors": (u16, [u8]),
        "host_compare": (u16, [u8]), "host_in1": (u8, [u8]), "host_in2": (u8, [u8]),
        "host_enable": (u8, [u8]), "host_writes": (u32, []),
        "host_position": (i32, [u8]), "host_reference_q4": (i32, [u8]),
        "host_desired_q4": (i32, [u8]), "host_command_q14": (i16, [u8]),
        "host_fault": (u8, [u8]), "host_fault_clear": (u8, [u8]),
        "host_ticks": (u32, []), "host_num_axes": (u8, []), "host_pwm_top": (u16, []),
        "host_ts_us": (u32, []), "host_counts_per_rev": (i32, [u8]),
        "host_format_version": (u16, []),
    }
    for name, (res, args) in sigs.items():
        fn = getattr(lib, name)
        fn.restype = res
        fn.argtypes = args
    return lib


def table(lib: ctypes.CDLL, name: str, struct: type, n: int) -> list[Any]:
    """A generated const table (``extern const T name[n]``) read from the library."""
    return list((struct * n).in_dll(lib, name))
