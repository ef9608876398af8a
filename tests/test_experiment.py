"""The firmware's identification experiments (experiment.{h,c}): bit-exact against
tests/experiment_model.py on the host port (built with UBSan), the log format against exact
arithmetic, the log FIFO, the [experiment] keys, the cross builds of the experiment examples,
and the ATmega328P streaming the host's exact bytes on its UART (simavr).
"""

from __future__ import annotations

import ctypes
import math
import subprocess
import sys
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from climbgen.codegen import arduino_library, config, output, pipeline
from climbgen.codegen.identify import logs
from climbgen.sim.pil import targets

import experiment_model as em
import fwbuild
from conftest import need_tool

#: A short experiment (phases of 0.1 s, a 1 s ramp) on two different axes: the right one has
#: another encoder and both inversions.
SHORT = {"rest_s": 0.1, "step_hold_s": 0.1, "ramp_max": 0.05, "ramp_rate": 0.05,
         "ramp_stop_counts": 30, "kp": 0.004,
         "steps_rad": [0.5, -1.0, 0.25, -0.05, 2.0, -0.3, 0.1, -1.5]}
AXES = {"left": {"A": 159.0, "B": 11.0, "counts_per_rev": 1200},
        "right": {"A": 260.0, "B": 13.0, "counts_per_rev": 2048, "invert_encoder": True,
                  "invert_motor": True}}
PI = Fraction("3.14159265358979323846264338327950288419716939937510")
I32 = st.integers(-(1 << 31), (1 << 31) - 1)


def _declare(lib: ctypes.CDLL) -> ctypes.CDLL:
    u8, u16, i32, u32 = ctypes.c_uint8, ctypes.c_uint16, ctypes.c_int32, ctypes.c_uint32
    sig = {
        "host_hal_reset": (None, []), "host_init": (None, []),
        "host_set_counter": (None, [u8, u16]), "host_compare": (u16, [u8]),
        "host_in1": (u8, [u8]), "host_in2": (u8, [u8]), "host_enable": (u8, [u8]),
        "host_exp_start": (u8, [u8, u8]), "host_exp_tick": (u8, []),
        "host_exp_stop": (None, []), "host_exp_running": (u8, []),
        "host_exp_position": (i32, []), "host_exp_reference": (i32, []),
        "host_exp_command": (i32, []),
        "host_exp_format_row": (u8, [ctypes.c_char_p, u8, u32, i32, i32, i32]),
        "host_log_read": (u32, [ctypes.c_char_p, u32]), "host_log_pending": (u32, []),
        "host_log_dropped": (u32, []), "host_log_reset": (None, []),
    }
    for name, (res, args) in sig.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    return lib


@pytest.fixture(scope="module")
def short(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], ctypes.CDLL]:
    data = pipeline.build(config.from_mapping({"axes": AXES, "experiment": SHORT}))
    tree, data = fwbuild.cached_tree(tmp_path_factory, "experiment-short", data)
    lib = _declare(fwbuild.shared_lib(tree, name="libexp.so", extra_flags=fwbuild.UBSAN))
    return tree, data, lib


def _read(lib: ctypes.CDLL) -> str:
    buf = ctypes.create_string_buffer(1 << 14)
    out = []
    while n := lib.host_log_read(buf, len(buf)):
        out.append(buf.raw[:n].decode("ascii"))
    return "".join(out)


def _pins_of(cmd: int, invert: bool, top: int) -> tuple[int, int, int, int]:
    """(compare, in1, in2, enable) the experiment must drive for signed compare cmd."""
    if cmd == 0:
        return top, 0, 0, 1                                   # brake
    fwd = (cmd > 0) != invert
    return abs(cmd), int(fwd), int(not fwd), 1


def _row_bound(data: dict[str, Any]) -> int:
    return data["experiment"]["line_bytes"]


# ---- the row formatter ----------------------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(axis=st.integers(0, 1), tick=st.integers(0, (1 << 32) - 1), ref=I32, pos=I32, cmd=I32)
def test_format_row_is_bit_exact_for_any_input(short, axis: int, tick: int, ref: int, pos: int,
                                               cmd: int) -> None:
    _, data, lib = short
    n_max = _row_bound(data)
    buf = ctypes.create_string_buffer(b"\xa5" * (n_max + 16), n_max + 16)
    n = lib.host_exp_format_row(buf, axis, tick, ref, pos, cmd)
    assert 0 < n <= n_max
    assert buf.raw[n:] == b"\xa5" * (n_max + 16 - n)           # nothing written past the row
    assert buf.raw[:n].decode("ascii") == em.format_row(data, axis, tick, ref, pos, cmd)


def test_format_row_extremes_and_bad_axis(short) -> None:
    _, data, lib = short
    n_max = _row_bound(data)
    buf = ctypes.create_string_buffer(n_max)
    longest = 0
    for axis in (0, 1):
        for v in (-(1 << 31), (1 << 31) - 1, 0, -1, 1):
            for cmd in (-(1 << 31), -data["pwm_top"] - 1, -1, 0, data["pwm_top"] + 7):
                n = lib.host_exp_format_row(buf, axis, (1 << 32) - 1, v, v, cmd)
                assert buf.raw[:n].decode() == em.format_row(data, axis, (1 << 32) - 1, v, v, cmd)
                longest = max(longest, n)
    assert longest == n_max                                    # the bound is tight
    assert lib.host_exp_format_row(buf, 2, 0, 0, 0, 0) == 0
    assert em.format_row(data, 0, 1, 0, -1, -1) == "0.001,0.000000000,-0.005235988,-0.001252\n"
    assert em.format_row(data, 1, 0, 2048, 0, data["pwm_top"]) == \
        "0.000,6.283185307,0.000000000,1.000000\n"


@settings(max_examples=300, deadline=None)
@given(counts=I32, cmd=st.integers(-800, 800), tick=st.integers(0, 30_000), axis=st.integers(0, 1))
def test_printed_values_are_the_exact_ones(short, counts: int, cmd: int, tick: int,
                                           axis: int) -> None:
    """t exactly tick x Ts; pos within 1e-9 rad + 2^-(33 + shift) per count of the exact
    counts x 2 pi / cpr; u within 5e-7 of compare / pwm_top (correctly rounded to 1e-6)."""
    _, data, _ = short
    x = data["experiment"]
    ax = x["axes"][axis]
    t, ref, pos, u = em.format_row(data, axis, tick, counts, counts, cmd).strip().split(",")
    assert Fraction(t) == tick * Fraction(1, 1000)
    assert ref == pos
    exact = counts * 2 * PI / ax["counts_per_rev"]
    bound = Fraction(1, 10 ** 9) + Fraction(abs(counts), 1 << (33 + ax["rad_shift"]))
    assert abs(Fraction(pos) - exact) <= bound
    top = data["pwm_top"]
    assert abs(Fraction(u) - em.exact_u(cmd, top)) <= Fraction(1, 2 * 10 ** 6)


# ---- the experiments, tick by tick ----------------------------------------------------------

def _walk(rng: np.random.Generator, n: int, still: int) -> list[int]:
    """A counter path: still for `still` ticks, then a random walk with rare big jumps."""
    steps = rng.integers(-3, 4, n)
    steps[:still] = 0
    jumps = rng.uniform(size=n) < 0.01
    steps[jumps] = rng.integers(-32767, 32768, int(jumps.sum()))
    return list((np.cumsum(steps) + 40000) % 65536)


@pytest.mark.parametrize("kind", ["ramp", "steps"])
@pytest.mark.parametrize("axis", [0, 1])
def test_experiment_is_bit_exact_with_the_model(short, kind: str, axis: int) -> None:
    """Every tick: the same log bytes, bridge pins and internal values as the model; the
    other axis stays braked."""
    _, data, lib = short
    x = data["experiment"]
    k = x["kinds"][kind]
    rng = np.random.default_rng(axis * 10 + k)
    path = _walk(rng, x["max_ticks"] + 50, still=x["rest_ticks"] + 300)
    lib.host_hal_reset()
    for i in (0, 1):
        lib.host_set_counter(i, 40000)
    lib.host_init()
    assert lib.host_exp_start(axis, k) == 1
    invert = bool(AXES[["left", "right"][axis]].get("invert_motor"))
    model = em.Experiment(data, axis, k, 40000,
                          invert_encoder=bool(AXES[["left", "right"][axis]].get("invert_encoder")))
    other = 1 - axis
    ticks = 0
    parts = []
    for raw in path:
        if ticks % 100 == 0:
            parts.append(_read(lib))
        lib.host_set_counter(axis, int(raw))
        running = lib.host_exp_tick()
        assert running == model.tick(int(raw))
        assert (lib.host_compare(axis), lib.host_in1(axis), lib.host_in2(axis),
                lib.host_enable(axis)) == _pins_of(model.cmd, invert, data["pwm_top"])
        assert (lib.host_compare(other), lib.host_in1(other), lib.host_in2(other),
                lib.host_enable(other)) == (data["pwm_top"], 0, 0, 1)
        if not running:
            break
        ticks += 1
        assert (lib.host_exp_position(), lib.host_exp_reference(), lib.host_exp_command()) == \
            (model.pos, model.ref, model.cmd)
    assert not lib.host_exp_running() and lib.host_exp_tick() == 0
    text = "".join(parts) + _read(lib)
    assert text == "".join(model.log)
    assert text.endswith("\n\n") and lib.host_log_dropped() == 0
    if kind == "steps":
        assert ticks == x["steps_total_ticks"]
    else:                                    # the wheel moved: both ramps ended early
        assert 2 * x["rest_ticks"] < ticks < x["ramp_total_ticks"]


def test_ramp_on_a_still_wheel_runs_every_phase_in_full(short) -> None:
    _, data, lib = short
    x = data["experiment"]
    lib.host_hal_reset()
    lib.host_init()
    lib.host_exp_start(0, x["kinds"]["ramp"])
    n = 0
    parts = []
    while lib.host_exp_tick():
        n += 1
        parts.append(_read(lib))
    assert n == x["ramp_total_ticks"] and lib.host_log_dropped() == 0
    log = logs.parse("".join(parts) + _read(lib), "ramp")
    u = log.u
    rest, ramp = x["rest_ticks"], x["ramp"]["ticks"] + 1
    top = data["pwm_top"]
    assert np.all(u[:rest] == 0) and np.all(u[rest + ramp: 2 * rest + ramp] == 0)
    up = u[rest: rest + ramp]
    assert up[0] == 0 and np.all(np.diff(up) >= 0)
    assert up[-1] == pytest.approx(x["ramp"]["max_compare"] / top, abs=1e-6)
    rate = np.polyfit(log.t[rest: rest + ramp], up, 1)[0]
    assert rate == pytest.approx(SHORT["ramp_rate"], rel=0.01)
    down = u[2 * rest + ramp: 2 * rest + 2 * ramp]
    assert np.array_equal(down, -up)
    assert log.ts == pytest.approx(1e-3) and np.all(log.pos == 0) and np.all(log.ref == 0)
    assert logs.detect_kind(log, 1200) == "ramp"


def test_steps_follow_the_p_law_identify_checks(short) -> None:
    """The step log passes identify's own P-law check with the configured kp."""
    _, data, lib = short
    x = data["experiment"]
    lib.host_hal_reset()
    lib.host_init()
    lib.host_exp_start(0, x["kinds"]["steps"])
    rng = np.random.default_rng(5)
    c = 0
    parts = []
    while True:
        c += int(rng.integers(-2, 3))
        lib.host_set_counter(0, c & 0xFFFF)
        if not lib.host_exp_tick():
            break
        parts.append(_read(lib))
    log = logs.parse("".join(parts) + _read(lib), "steps")
    per_rad = 1200 / (2 * math.pi)
    ref_c = log.ref * per_rad
    assert np.allclose(ref_c, np.round(ref_c), atol=1e-5)
    assert sorted(set(np.round(ref_c).astype(int))) == \
        sorted({0, *x["axes"][0]["step_ref_counts"]})
    law = np.clip(SHORT["kp"] * (ref_c - logs.counts(log, 1200)), -1, 1)
    assert np.max(np.abs(log.u - law)) <= 0.5 / data["pwm_top"] + 1e-6


def test_start_refuses_bad_arguments_and_stop_ends(short) -> None:
    _, data, lib = short
    lib.host_hal_reset()
    lib.host_init()
    for axis, kind in ((2, 1), (255, 2), (0, 0), (0, 3), (1, 255)):
        assert lib.host_exp_start(axis, kind) == 0
    assert lib.host_log_pending() == 0 and lib.host_exp_tick() == 0
    lib.host_exp_stop()                                       # nothing runs: no effect
    assert lib.host_log_pending() == 0
    assert lib.host_exp_start(1, 2) == 1
    assert lib.host_exp_tick() == 1 and lib.host_exp_tick() == 1
    lib.host_exp_stop()
    text = _read(lib)
    assert text.startswith("t,ref,pos,u\n0.000,") and text.endswith("\n\n")
    assert text.count("\n") == 4
    assert (lib.host_compare(1), lib.host_in1(1), lib.host_in2(1), lib.host_enable(1)) == \
        (data["pwm_top"], 0, 0, 1)
    assert lib.host_exp_tick() == 0 and lib.host_log_pending() == 0
    lib.host_exp_stop()
    assert lib.host_log_pending() == 0


def test_a_full_log_fifo_drops_whole_lines(short) -> None:
    _, data, lib = short
    lib.host_hal_reset()
    lib.host_init()
    lib.host_exp_start(0, data["experiment"]["kinds"]["steps"])
    for _ in range(600):                                      # ~24 kB into a 16 KiB FIFO
        assert lib.host_exp_tick() == 1
    assert lib.host_log_dropped() > 0
    text = _read(lib)
    assert text.endswith("\n") and len(text) < 1 << 14
    lines = text.splitlines()
    assert lines[0] == "t,ref,pos,u"
    model = em.Experiment(data, 0, data["experiment"]["kinds"]["steps"], 0)
    for _ in range(len(lines) - 1):
        model.tick(0)
    assert lines == "".join(model.log).splitlines()            # whole rows, in order
    lib.host_log_reset()
    assert lib.host_log_pending() == 0 and lib.host_log_dropped() == 0


# ---- configuration --------------------------------------------------------------------------

def test_defaults_and_design_data() -> None:
    d = pipeline.build(config.paper_robot())
    x = d["experiment"]
    assert config.paper_robot().experiment == config.ExperimentSpec()
    assert x["p"]["kp"] == 0.005 and x["p"]["kp_actual"] == pytest.approx(0.005, rel=1e-6)
    assert x["ramp"]["actual_rate_pwm_s"] == pytest.approx(0.02, rel=1e-6)
    assert x["ramp"]["max_compare"] == 160 and x["rest_ticks"] == 1000
    assert x["axes"][0]["step_ref_counts"] == [191, -191, 95, 0, -191, 0, -153, -76]
    assert x["uart"]["avr"]["ubrr"] == 0 and x["uart"]["avr"]["actual_baud"] == 1e6
    assert [t["brr"] for t in x["uart"]["cortex_m"]["targets"]] == [64, 32, 48]
    assert x["t"] == {"decimals": 3, "step": 1, "exact": True, "max_units": x["max_ticks"] + 1}


@pytest.mark.parametrize("table,field", [
    ({"kp": 0}, "experiment.kp"), ({"kp": 1.5}, "experiment.kp"),
    ({"kp": "fast"}, "experiment.kp"),
    ({"ramp_rate": 0.06}, "experiment.ramp_rate"), ({"ramp_rate": 0.0}, "experiment.ramp_rate"),
    ({"ramp_max": 0.01}, "experiment.ramp_max"), ({"ramp_max": 1.2}, "experiment.ramp_max"),
    ({"ramp_stop_counts": 10}, "experiment.ramp_stop_counts"),
    ({"ramp_stop_counts": 20.5}, "experiment.ramp_stop_counts"),
    ({"rest_s": 0.01}, "experiment.rest_s"), ({"step_hold_s": 61}, "experiment.step_hold_s"),
    ({"steps_rad": [1.0]}, "experiment.steps_rad"),
    ({"steps_rad": [1.0, 2.0]}, "experiment.steps_rad"),
    ({"steps_rad": "1, -1"}, "experiment.steps_rad"),
    ({"steps_rad": [1.0, 0.0, -1.0]}, "experiment.steps_rad[1]"),
    ({"steps_rad": [1.0, -1.0, 1e-3]}, "experiment.steps_rad[2]"),
    ({"steps_rad": [1.0, -101.0]}, "experiment.steps_rad[1]"),
    ({"steps_rad": [90.0] * 12 + [-1.0]}, "experiment.steps_rad"),
    ({"steps_rad": [1.0, -1.0] * 32, "step_hold_s": 60}, "experiment"),
    ({"gain": 1}, "experiment.gain"),
])
def test_bad_experiment_keys_name_the_field(table: dict[str, Any], field: str) -> None:
    with pytest.raises(config.ConfigError) as err:
        config.from_mapping({"axes": AXES, "experiment": table})
    assert err.value.field == field


def test_experiment_must_be_a_table() -> None:
    with pytest.raises(config.ConfigError) as err:
        config.from_mapping({"axes": AXES, "experiment": 3})
    assert err.value.field == "experiment"


def test_help_documents_the_experiment_keys() -> None:
    r = subprocess.run([sys.executable, "-m", "climbgen", "--help"],
                       capture_output=True, text=True, cwd=fwbuild.ROOT,
                       env={"PYTHONPATH": str(fwbuild.ROOT), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0
    assert "[experiment]" in r.stdout
    for key in config.EXPERIMENT_KEYS:
        assert key in r.stdout, key


@pytest.mark.toolchain
def test_cppcheck_clean(short) -> None:
    need_tool("cppcheck")
    tree, _, _ = short
    fwbuild.run(["cppcheck", "--enable=all", "--error-exitcode=1", "--suppress=missingIncludeSystem",
                 "--suppress=unusedFunction", "-q", f"-I{tree}", f"-I{tree / 'ports' / 'host'}",
                 str(tree / "experiment.c"), str(tree / "ports" / "host" / "hal_host.c")])


# ---- cross builds and the AVR on simavr ------------------------------------------------------

@pytest.mark.toolchain
@pytest.mark.parametrize("kind", ["EXP_RAMP", "EXP_STEPS"])
def test_experiment_examples_build_everywhere(short, tmp_path: Path, kind: str) -> None:
    need_tool("avr-gcc")
    need_tool("arm-none-eabi-gcc")
    tree, _, _ = short
    fwbuild.run(["make", "-s", "-j2", "-C", str(tree), f"BUILD={tmp_path}", "avr", "cortex-m",
                 f"EXPERIMENT={kind}", "EXPERIMENT_AXIS=CLIMBGEN_RIGHT_INDEX"], timeout=240)
    assert (tmp_path / "avr" / "climbgen.hex").stat().st_size > 0
    out = fwbuild.run(["avr-nm", str(tmp_path / "avr" / "climbgen.elf")])
    assert " exp_tick" in out and " hal_log_write" in out and "climbgen_tick" not in out


@pytest.mark.toolchain
def test_arduino_experiment_sketch_builds(short, tmp_path: Path) -> None:
    need_tool("avr-g++")
    tree, _, _ = short
    lib = tmp_path / arduino_library.LIBRARY_NAME       # climbgen --arduino's layout of this tree
    output.write_tree(lib, arduino_library.from_tree(tree))
    objs = []
    for c in sorted((lib / "src").glob("*.c")):
        obj = tmp_path / (c.stem + ".o")
        fwbuild.run(["avr-gcc", *fwbuild.WARN, "-mmcu=atmega328p", "-DF_CPU=16000000L", "-Os",
                     f"-I{lib / 'src'}", "-c", str(c), "-o", str(obj)])
        objs.append(str(obj))
    core = tmp_path / "core_main.cpp"
    core.write_text("void setup();\nvoid loop();\nint main() { setup(); for (;;) { loop(); } }\n")
    ino = lib / "examples" / "climbgen_experiment" / "climbgen_experiment.ino"
    fwbuild.run(["avr-g++", "-std=gnu++11", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
                 "-mmcu=atmega328p", "-DF_CPU=16000000L", "-Os", f"-I{lib / 'src'}", "-x", "c++",
                 str(ino), "-x", "c++", str(core), "-x", "none", *objs, "-o",
                 str(tmp_path / "sketch.elf")])


@pytest.mark.toolchain
@pytest.mark.parametrize("kind", ["ramp", "steps"])
def test_avr_streams_the_hosts_log_on_its_uart(short, tmp_path: Path, kind: str) -> None:
    """The EXPERIMENT build of ports/avr/main.c on simavr (16 MHz, real Timer2 tick, the UART
    at 1 Mbaud drained by polling) sends exactly the bytes the host port logs for a still
    encoder, with no sample lost or late, in real time."""
    need_tool("avr-gcc")
    tree, data, lib = short
    x = data["experiment"]
    exp = "EXP_RAMP" if kind == "ramp" else "EXP_STEPS"
    fwbuild.run(["make", "-s", "-C", str(tree), f"BUILD={tmp_path}", "avr", f"EXPERIMENT={exp}"],
                timeout=240)
    ticks = x["ramp_total_ticks"] if kind == "ramp" else x["steps_total_ticks"]
    total = x["start_delay_ticks"] + ticks + 10
    res = targets.run_elf(targets.TARGETS["avr"], tmp_path / "avr" / "climbgen.elf", tmp_path,
                          max_cycles=16_000 * (total + 100), until_blank_line=True)
    assert res.status == 0, res.stderr          # the end line came before the cycle limit
    cycles = res.cycles
    lib.host_hal_reset()
    lib.host_init()
    lib.host_exp_start(0, x["kinds"][kind])
    parts = []
    while lib.host_exp_tick():
        parts.append(_read(lib))
    host = ("".join(parts) + _read(lib)).encode()
    assert res.text.encode("ascii") == host
    # the end line left within two ticks of the last sample: the UART kept up in real time
    assert cycles < 16_000 * (total + 2)
