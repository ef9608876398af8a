"""Fault detection: configuration, the C detectors bit-exact against climbgen.codegen.fault_model,
latching and the bumpless clear through the host port, and fault-injection co-simulation.

The co-simulation part checks, for every fault kind, that the firmware latches the right bit
in the very tick the fault becomes detectable as docs/faults.md specifies (computed here from
the recorded signals, independently of the C; the requirement is 100 ms, measured is 0),
that from that tick on the bridge is braked (IN1 = IN2 = 0, enable on, compare = pwm_top,
nothing driven) and the other axis carries on; and that the paper's four scenarios never trip anything, with their distance to every
threshold printed.
"""

from __future__ import annotations

import ctypes
import json
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from climbgen.codegen import config, fault_data, pipeline
from climbgen.codegen.config import ConfigError
from climbgen.codegen.fault_model import (ENCODER_ERRORS, ENCODER_JUMP, RUNAWAY, STALL, TRACKING,
                                 FaultModel)
from climbgen.sim import scenarios

import fwbuild
from conftest import ROOT, CosimRun, run_cli

M16 = 0xFFFF
TOP = 799
BRAKED = (TOP, 0, 0, 1)


# ---- configuration --------------------------------------------------------------------------

def _robot(**top: Any) -> config.RobotSpec:
    axes = top.pop("axes", None) or {
        "left": {"A": 159.0, "B": 11.0, "counts_per_rev": 1200},
        "right": {"A": 260.0, "B": 13.0, "counts_per_rev": 1200}}
    return config.from_mapping({**top, "axes": axes}, "test")


def test_defaults_and_their_integer_form() -> None:
    f = fault_data.fault_data(config.paper_robot())
    left, right = f["axes"]
    assert left["stall_cmd_q14"] == 15565                    # ceil(0.95 * 16384)
    assert (left["stall_counts"], left["stall_ticks"]) == (3, 200)
    assert (left["runaway_cmd_q14"], left["runaway_counts"], left["runaway_ticks"]) == (8192, 20,
                                                                                        200)
    assert (left["jump_counts"], right["jump_counts"]) == (6, 8)   # the controller's dy clamps
    assert (left["encoder_errors"], left["encoder_leak_ticks"]) == (8, 100)
    assert left["tracking_q4"] == round(0.3 * 1200 / (2 * math.pi) * 16) == 917
    assert left["tracking_ticks"] == 500
    assert [b["bit"] for b in f["bits"]] == [STALL, ENCODER_ERRORS, ENCODER_JUMP, RUNAWAY,
                                            TRACKING]
    data = pipeline.build(config.paper_robot())
    assert data["faults"] == f
    assert left["jump_counts"] == data["axes"]["left"]["fixed_point"]["dy_max"]


def test_every_fault_key_is_documented_at_both_levels() -> None:
    for key in config.FAULT_KEYS:
        assert key in config.TOP_KEYS and key in config.AXIS_KEYS
    assert len(config.FAULT_KEYS) == 11


def test_top_level_keys_and_per_axis_overrides() -> None:
    spec = _robot(fault_stall_time_s=0.3, fault_tracking_rad=0.5,
                  axes={"a": {"A": 159.0, "B": 11.0, "counts_per_rev": 1200,
                              "fault_stall_time_s": 0.1, "fault_jump_counts": 0},
                        "b": {"A": 159.0, "B": 11.0, "counts_per_rev": 4096}})
    a, b = fault_data.fault_data(spec)["axes"]
    assert (a["stall_ticks"], b["stall_ticks"]) == (100, 300)
    assert (a["jump_counts"], a["jump_default"]) == (0, False)
    assert b["tracking_q4"] == round(0.5 * 4096 / (2 * math.pi) * 16)
    exact = fault_data.fault_data(_robot(fault_stall_duty=0.5, fault_runaway_duty=1))["axes"][0]
    assert (exact["stall_cmd_q14"], exact["runaway_cmd_q14"]) == (8192, 16384)
    slow = fault_data.fault_data(_robot(ts=0.002, fault_stall_time_s=0.2005))["axes"][0]
    assert slow["stall_ticks"] == 100                       # round(100.25)


BAD = [
    ({"fault_stall_duty": 0}, "fault_stall_duty", "> 0"),
    ({"fault_stall_duty": 1.5}, "fault_stall_duty", "<= 1"),
    ({"fault_runaway_duty": "half"}, "fault_runaway_duty", "number"),
    ({"fault_stall_counts": -1}, "fault_stall_counts", ">= 0"),
    ({"fault_stall_counts": 2.5}, "fault_stall_counts", "integer"),
    ({"fault_runaway_counts": 20000}, "fault_runaway_counts", "<= 10000"),
    ({"fault_stall_time_s": -0.1}, "fault_stall_time_s", ">= 0"),
    ({"fault_stall_time_s": 0.0001}, "fault_stall_time_s", "shorter than one tick"),
    ({"fault_tracking_time_s": 100.0}, "fault_tracking_time_s", "65535 ticks"),
    ({"fault_encoder_leak_s": 0}, "fault_encoder_leak_s", "shorter than one tick"),
    ({"fault_jump_counts": 40000}, "fault_jump_counts", "<= 32767"),
    ({"fault_encoder_errors": True}, "fault_encoder_errors", "number"),
    ({"fault_tracking_rad": 0}, "fault_tracking_rad", "> 0"),
    ({"fault_tracking_rad": 1e9}, "fault_tracking_rad", "<= 100"),
    ({"fault_stal_time_s": 1}, "fault_stal_time_s", "unknown key"),
]


@pytest.mark.parametrize("top,field,limit", BAD)
def test_bad_fault_keys(top: dict[str, Any], field: str, limit: str) -> None:
    with pytest.raises(ConfigError) as info:
        _robot(**top)
    assert info.value.field == field and limit in str(info.value)
    axis = {"A": 159.0, "B": 11.0, "counts_per_rev": 1200, **top}
    with pytest.raises(ConfigError) as info:
        _robot(axes={"left": axis})
    assert info.value.field == f"axes.left.{field}" and limit in str(info.value)


def test_ts_override_rechecks_fault_times() -> None:
    spec = _robot(fault_stall_time_s=0.001)
    with pytest.raises(ConfigError, match="shorter than one tick") as info:
        config.override(spec, ts=0.004)
    assert info.value.field == "axes.left.fault_stall_time_s"
    with pytest.raises(ConfigError, match="65535 ticks"):
        config.override(_robot(fault_tracking_time_s=60.0), ts=0.0005)


# ---- the C detectors against the model --------------------------------------------------------

class FaultCfg(ctypes.Structure):
    """fault_cfg_t"""
    _fields_ = [("tracking_q4", ctypes.c_int32), ("stall_cmd", ctypes.c_int16),
                ("runaway_cmd", ctypes.c_int16),
                *((n, ctypes.c_uint16) for n in (
                    "stall_counts", "stall_ticks", "runaway_counts", "runaway_ticks",
                    "jump_counts", "encoder_errors", "encoder_leak_ticks", "tracking_ticks"))]


class FaultState(ctypes.Structure):
    """fault_state_t"""
    _fields_ = [("pos_prev", ctypes.c_int32), ("stall_anchor", ctypes.c_int32),
                ("run_anchor", ctypes.c_int32),
                *((n, ctypes.c_uint16) for n in ("stall_timer", "run_timer", "track_timer",
                                                 "err_last", "err_bucket", "err_leak")),
                ("run_dir", ctypes.c_int8), ("code", ctypes.c_uint8)]


STATE_FIELDS = ("stall_anchor", "run_anchor", "stall_timer", "run_timer", "track_timer",
                "err_last", "err_bucket", "err_leak", "run_dir", "code", "pos_prev")


def _signed32(x: int) -> int:
    x &= 0xFFFFFFFF
    return x - (1 << 32) if x & 0x80000000 else x


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> tuple[ctypes.CDLL, dict[str, Any]]:
    tree, data = fwbuild.cached_tree(tmp_path_factory)
    lib = fwbuild.declare(fwbuild.shared_lib(tree, name="libfault.so",
                                             extra_flags=fwbuild.UBSAN))
    lib.fault_init.argtypes = [ctypes.POINTER(FaultState), ctypes.c_int32, ctypes.c_uint16]
    lib.fault_init.restype = None
    lib.fault_update.argtypes = [ctypes.POINTER(FaultCfg), ctypes.POINTER(FaultState),
                                 ctypes.c_int32, ctypes.c_int32, ctypes.c_int16, ctypes.c_uint16]
    lib.fault_update.restype = ctypes.c_uint8
    return lib, data


def test_generated_table_is_the_design_data(lib: tuple[ctypes.CDLL, dict[str, Any]]) -> None:
    clib, data = lib
    table = fwbuild.table(clib, "fault_cfg", FaultCfg, 2)
    for row, fa in zip(table, data["faults"]["axes"]):
        assert (row.tracking_q4, row.stall_cmd, row.runaway_cmd, row.stall_counts,
                row.stall_ticks, row.runaway_counts, row.runaway_ticks, row.jump_counts,
                row.encoder_errors, row.encoder_leak_ticks, row.tracking_ticks) == (
            fa["tracking_q4"], fa["stall_cmd_q14"], fa["runaway_cmd_q14"], fa["stall_counts"],
            fa["stall_ticks"], fa["runaway_counts"], fa["runaway_ticks"], fa["jump_counts"],
            fa["encoder_errors"], fa["encoder_leak_ticks"], fa["tracking_ticks"])


cfgs = st.fixed_dictionaries({
    "tracking_q4": st.integers(1, 3000), "stall_cmd_q14": st.integers(1, 16384),
    "runaway_cmd_q14": st.integers(1, 16384), "stall_counts": st.integers(0, 6),
    "stall_ticks": st.integers(0, 12), "runaway_counts": st.integers(0, 8),
    "runaway_ticks": st.integers(0, 12), "jump_counts": st.integers(0, 40),
    "encoder_errors": st.integers(0, 6), "encoder_leak_ticks": st.integers(1, 6),
    "tracking_ticks": st.integers(0, 12)})
steps = st.tuples(
    st.one_of(st.integers(-4, 4), st.integers(-60, 60), st.integers(-2**31, 2**31 - 1)),
    st.one_of(st.integers(-3000, 3000), st.integers(-2**31, 2**31 - 1)),    # theta* - pos, Q4
    st.one_of(st.sampled_from([-32768, -16384, -16383, 0, 16383, 16384, 32767]),
              st.integers(-16384, 16384)),
    st.one_of(st.integers(0, 2), st.integers(0, M16)),                     # new errors
    st.booleans())                                                          # clear (fault_init)


@settings(max_examples=200, deadline=None)
@given(cfg=cfgs, start=st.integers(-2**31, 2**31 - 1), errors0=st.integers(0, M16),
       seq=st.lists(steps, min_size=1, max_size=60))
def test_fault_update_bit_exact(lib: tuple[ctypes.CDLL, dict[str, Any]], cfg: dict[str, int],
                                start: int, errors0: int,
                                seq: list[tuple[int, int, int, int, bool]]) -> None:
    clib, _ = lib
    c = FaultCfg(cfg["tracking_q4"], cfg["stall_cmd_q14"], cfg["runaway_cmd_q14"],
                 cfg["stall_counts"], cfg["stall_ticks"], cfg["runaway_counts"],
                 cfg["runaway_ticks"], cfg["jump_counts"], cfg["encoder_errors"],
                 cfg["encoder_leak_ticks"], cfg["tracking_ticks"])
    s = FaultState()
    clib.fault_init(ctypes.byref(s), start, errors0)
    model = FaultModel(cfg, start, errors0)
    pos, errors = start, errors0
    for dpos, de, cmd, derr, clear in seq:
        if clear:
            clib.fault_init(ctypes.byref(s), pos, errors)
            model.init(pos, errors)
        pos = _signed32(pos + dpos)
        errors = (errors + derr) & M16
        desired = _signed32(pos * 16 + de)
        got = clib.fault_update(ctypes.byref(c), ctypes.byref(s), pos, desired, cmd, errors)
        assert got == model.update(pos, desired, cmd, errors)
        for name in STATE_FIELDS:
            want = getattr(model, name)
            assert getattr(s, name) == want, name


def test_each_detector_at_its_threshold(lib: tuple[ctypes.CDLL, dict[str, Any]]) -> None:
    """The exact tick each default detector trips on the paper robot's left axis."""
    clib, data = lib
    fa = data["faults"]["axes"][0]
    c = fwbuild.table(clib, "fault_cfg", FaultCfg, 2)[0]

    def run(inputs: list[tuple[int, int, int, int]]) -> tuple[int, int]:
        s = FaultState()
        clib.fault_init(ctypes.byref(s), 0, 0)
        for k, (pos, desired, cmd, err) in enumerate(inputs, start=1):
            code = clib.fault_update(ctypes.byref(c), ctypes.byref(s), pos, desired, cmd, err)
            if code:
                return k, code
        return 0, 0

    full = 16384
    n = fa["stall_ticks"]
    assert run([(0, 0, full, 0)] * (n + 5)) == (n, STALL)
    assert run([(0, 0, fa["stall_cmd_q14"] - 1, 0)] * (n + 5)) == (0, 0)
    assert run([(k // 100, 0, -full, 0) for k in range(n + 5)]) == (n, STALL)  # creeping
    assert run([(k // 30, 0, full, 0) for k in range(n + 5)]) == (0, 0)        # moving
    j = fa["jump_counts"]
    assert run([(0, 0, 0, 0), (j, 0, 0, 0), (0, 0, 0, 0)]) == (0, 0)
    assert run([(0, 0, 0, 0), (-j - 1, 0, 0, 0)]) == (2, ENCODER_JUMP)
    lim = fa["encoder_errors"]
    assert run([(0, 0, 0, k) for k in range(1, lim + 1)]) == (lim, ENCODER_ERRORS)
    assert run([(0, 0, 0, k // fa["encoder_leak_ticks"]) for k in range(5000)]) == (0, 0)
    r = fa["runaway_ticks"]
    away = [(-k, 0, full, 0) for k in range(1, r + 3)]          # 1 count/tick against +cmd
    assert run(away) == (r + 1, RUNAWAY)   # tick 1 only notes the large command
    back = r - 10                                               # braking, then turning back
    brake = [(-k, 0, full, 0) for k in range(1, back)] + [(-back + 2, 0, full, 0)]
    brake += [(-back + 2 - k, 0, full, 0) for k in range(1, back)]
    assert run(brake) == (0, 0)
    t = fa["tracking_ticks"]
    q = fa["tracking_q4"]
    assert run([(0, q, 0, 0)] * (t + 5)) == (0, 0)                # at the limit: fine
    assert run([(0, -q - 1, 0, 0)] * (t + 5)) == (t, TRACKING)


# ---- latching and clearing through the host port --------------------------------------------

@pytest.fixture(scope="module")
def host(lib: tuple[ctypes.CDLL, dict[str, Any]]) -> ctypes.CDLL:
    return lib[0]


def _outputs(h: ctypes.CDLL, i: int) -> tuple[int, int, int, int]:
    return (h.host_compare(i), h.host_in1(i), h.host_in2(i), h.host_enable(i))


def test_latch_brake_reject_and_bumpless_clear(host: ctypes.CDLL) -> None:
    h = host
    h.host_hal_reset()
    h.host_set_counter(0, 65530)
    h.host_set_counter(1, 100)
    h.host_init()
    assert h.host_fault(0) == 0 and h.host_fault_clear(0) == 0     # nothing to clear
    assert h.host_move(1, 600, 500, 0) == 1

    def follow() -> None:                      # axis 1: an ideal wheel on theta*
        h.host_set_counter(1, (100 + h.host_desired_q4(1) // 16) & M16)

    for _ in range(10):
        h.host_tick()
        follow()
    h.host_set_counter(0, (65530 + 100) & M16)                     # 100 counts in one tick
    writes = h.host_writes()
    h.host_tick()
    assert h.host_writes() == writes + 6
    assert h.host_fault(0) == ENCODER_JUMP and h.host_fault(1) == 0
    assert _outputs(h, 0) == BRAKED and h.host_command_q14(0) == 0
    assert h.host_move(0, 0, 100, 0) == 0                          # rejected while in fault
    for k in range(300):                                           # latched, the other runs
        h.host_set_counter(0, (65630 + 7 * k) & M16)
        h.host_tick()
        follow()
        assert h.host_fault(0) == ENCODER_JUMP and _outputs(h, 0) == BRAKED
    assert h.host_fault(1) == 0 and h.host_desired_q4(1) > 0
    pos = h.host_position(0)
    assert h.host_fault_clear(0) == ENCODER_JUMP
    assert h.host_fault(0) == 0 and h.host_idle(0) == 1
    assert h.host_desired_q4(0) == h.host_reference_q4(0) == pos * 16
    assert h.host_command_q14(0) == 0
    h.host_tick()                                                  # bumpless: holds there
    assert h.host_fault(0) == 0 and h.host_command_q14(0) == 0
    assert h.host_desired_q4(0) == pos * 16
    assert h.host_move(0, pos + 300, 300, 0) == 1
    desired = []
    for _ in range(50):
        h.host_tick()
        desired.append(h.host_desired_q4(0))
    assert desired == sorted(desired) and desired[-1] > pos * 16
    assert h.host_fault_clear(0) == 0                              # no fault: a no-op ...
    h.host_tick()
    assert h.host_desired_q4(0) > desired[-1]                      # ... the move goes on
    assert h.host_fault(2) == 0 and h.host_fault_clear(2) == 0 and h.host_fault(255) == 0


def test_invalid_transitions_latch_encoder_errors(host: ctypes.CDLL) -> None:
    """ISR mode: the software decoder's error counter reaches the detector (8 by default)."""
    h = host
    h.host_hal_reset()
    h.host_quad_init(1, 0, 0)
    h.host_init()
    for k in range(7):
        h.host_feed_ab(1, (k + 1) & 1, (k + 1) & 1)                # 00 -> 11 -> 00: invalid
        h.host_tick()
    assert h.host_encoder_errors(1) == 7 and h.host_fault(1) == 0
    h.host_feed_ab(1, 0, 0)
    h.host_tick()
    assert h.host_fault(1) == ENCODER_ERRORS and _outputs(h, 1) == BRAKED
    assert h.host_fault(0) == 0


# ---- fault-injection co-simulation ------------------------------------------------------------

@pytest.fixture(scope="module")
def runs(paper_run) -> dict[str, tuple[Any, dict]]:
    return {name: paper_run(name) for name in {**scenarios.BUILTIN, **scenarios.FAULT_BUILTIN}}


@pytest.fixture(scope="module")
def thresholds() -> dict[str, dict[str, Any]]:
    return {a["name"]: a for a in fault_data.fault_data(config.paper_robot())["axes"]}


def _margins(a: Any, cfg: dict[str, Any]) -> dict[str, int]:
    """Largest timer values of the detectors over a recorded run (the model on the trace)."""
    model = FaultModel(cfg, a.counts[0], a.enc_errors[0])
    prev = 0
    for k in range(len(a.counts)):
        model.update(a.counts[k], a.desired_q4[k], prev, a.enc_errors[k])
        prev = a.cmd_q14[k]
    return model.peak


@pytest.mark.slow
@pytest.mark.parametrize("name", list(scenarios.BUILTIN))
def test_paper_scenarios_never_trip(runs: dict, thresholds: dict, name: str) -> None:
    trace, m = runs[name]
    for axis, a in trace.axes.items():
        assert not any(a.fault), (name, axis)
        assert m[axis]["fault_code"] == 0 and m[axis]["fault_detected_s"] is None
        peak = _margins(a, thresholds[axis])
        t = thresholds[axis]
        print(f"{name} {axis}: stall {peak['stall_ticks']}/{t['stall_ticks']} ticks, runaway "
              f"{peak['runaway_ticks']}/{t['runaway_ticks']} ticks "
              f"({peak['runaway_back_counts']}/{t['runaway_counts']} counts), tracking "
              f"{peak['tracking_ticks']}/{t['tracking_ticks']} ticks, step "
              f"{peak['jump_counts']}/{t['jump_counts']} counts")
        assert peak["stall_ticks"] <= t["stall_ticks"] // 5        # a factor 5 of margin
        assert peak["tracking_ticks"] <= t["tracking_ticks"] // 3
        assert peak["runaway_back_counts"] <= t["runaway_counts"] // 2 or \
            peak["runaway_ticks"] <= t["runaway_ticks"] // 5
        assert peak["jump_counts"] <= t["jump_counts"] // 2
        assert peak["bucket"] == 0


def _first(cond: Any, start: int, n: int) -> int | None:
    for k in range(start, n):
        if cond(k):
            return k
    return None


def _window(cond: Any, start: int, n: int, length: int) -> int | None:
    """The tick at which ``cond`` has held for ``length`` consecutive ticks from >= start."""
    run = 0
    for k in range(start, n):
        run = run + 1 if cond(k) else 0
        if run >= length:
            return k
    return None


def _detectable(kind: str, a: Any, t: dict[str, Any], k0: int) -> int | None:
    """The first tick at which the recorded signals meet the fault's definition in
    docs/faults.md (scanned from t = 0; the firmware's detector is not consulted)."""
    n = len(a.counts)
    cmd = [0] + a.cmd_q14[:-1]                # the command applied during the last period
    step = [0] + [a.counts[k] - a.counts[k - 1] for k in range(1, n)]
    if kind in ("stall", "freeze"):           # saturated, within +-counts of the anchor
        anchor, run = a.counts[0], 0
        for k in range(1, n):
            if abs(cmd[k]) >= t["stall_cmd_q14"] and abs(a.counts[k] - anchor) <= \
                    t["stall_counts"]:
                run += 1
                if run >= t["stall_ticks"]:
                    return k
            else:
                anchor, run = a.counts[k], 0
        return None
    if kind == "jump":
        return _first(lambda k: abs(step[k]) > t["jump_counts"], 1, n)
    if kind == "reversed":                    # large command one way, no count that way
        direction, anchor, run = 0, 0, 0
        for k in range(1, n):
            d = (1 if cmd[k] > 0 else -1) if abs(cmd[k]) >= t["runaway_cmd_q14"] else 0
            if d == 0 or d != direction or d * step[k] > 0:
                direction, anchor, run = d, a.counts[k], 0
                continue
            run += 1
            if run >= t["runaway_ticks"] and d * (anchor - a.counts[k]) > t["runaway_counts"]:
                return k
        return None
    if kind == "shorted":                     # enough invalid transitions (leak neglected)
        return _first(lambda k: a.enc_errors[k] >= t["encoder_errors"], 0, n)
    if kind == "tracking":
        return _window(lambda k: abs(a.desired_q4[k] - 16 * a.counts[k]) > t["tracking_q4"],
                       0, n, t["tracking_ticks"])
    raise AssertionError(kind)


INJECTED = {
    "fault-stall": ("left", "stall", STALL),
    "fault-encoder-lost": ("left", "freeze", STALL),
    "fault-encoder-jump": ("left", "jump", ENCODER_JUMP),
    "fault-encoder-reversed": ("right", "reversed", RUNAWAY),
    "fault-encoder-shorted": ("right", "shorted", ENCODER_ERRORS),
    "fault-tracking": ("left", "tracking", TRACKING),
}


@pytest.mark.parametrize("name", list(INJECTED))
def test_injected_fault_is_detected_and_made_safe(runs: dict, thresholds: dict,
                                                  name: str) -> None:
    trace, m = runs[name]
    axis, kind, bit = INJECTED[name]
    sc = scenarios.FAULT_BUILTIN[name]
    (fault,) = sc.faults
    ts = 1e-3
    k0 = int(round(fault.at_s / ts))
    a = trace.axes[axis]
    det = _first(lambda k: a.fault[k] != 0, 0, len(a.fault))
    assert det is not None and a.fault[det] == bit, (name, a.fault[det] if det else None)
    assert det >= k0
    when = _detectable(kind, a, thresholds[axis], k0)
    assert when is not None and when >= k0, (name, when)
    latency = (det - when) * ts
    print(f"{name}: {fault_data.names(bit)[0]} detected {det * ts:.3f} s, injected "
          f"{fault.at_s:.3f} s, detectable {when * ts:.3f} s, latency {latency * 1e3:.0f} ms")
    assert latency == 0.0                      # the requirement is <= 100 ms; measured: 0
    assert m[axis]["fault_code"] == bit and m[axis]["fault_detected_s"] == pytest.approx(det * ts)
    assert m[axis]["fault_latency_s"] == pytest.approx(det * ts - fault.at_s)
    end = len(a.fault) if fault.clear_s is None else int(round(fault.clear_s / ts))
    for k in range(det, end):                  # safe from the detection tick to the clear
        assert a.fault[k] == bit and a.bridge[k] == BRAKED and a.u[k] == 0.0 and \
            a.cmd_q14[k] == 0, (name, k)
    other = next(n for n in trace.axes if n != axis)
    assert not any(trace.axes[other].fault), name
    assert m[other]["max_abs_error_rad"] < 0.0125          # the other wheel carries on (0.0102)


def test_restart_after_clear_is_bumpless(runs: dict) -> None:
    """fault-stall: blocked at 0.3 s, freed and cleared at 1.0 s, moved back to 0 at 1.3 s."""
    trace, m = runs["fault-stall"]
    a = trace.axes["left"]
    clear = 1000
    assert a.fault[clear - 1] == STALL and not any(a.fault[clear:])
    held = a.counts[clear - 1]
    assert a.desired_q4[clear] == 16 * held                 # theta* held where the wheel is
    assert all(abs(c - held) <= 2 for c in a.counts[clear:1300])   # sags at most 2 counts
    assert a.cmd_q14[clear] == 0                            # restarts from command 0 ...
    assert max(abs(u) for u in a.u[clear:1300]) < 0.6       # ... picks up gravity (0.51)
    assert abs(m["left"]["final_error_rad"]) <= 0.45 * 2 * math.pi / 1200   # 0.35 count
    assert abs(a.counts[-1]) <= 1                           # the second move reached 0


def test_isr_input_reproduces_the_counter_input(cosim_run: CosimRun) -> None:
    """The A/B edges through the firmware's 4x decoder give the counter's bits exactly."""
    sc = scenarios.BUILTIN["case2"]
    t1, _ = cosim_run(sc)
    t2, _ = cosim_run(sc, encoder="isr")
    for n in t1.axes:
        assert t1.axes[n].counts == t2.axes[n].counts
        assert t1.axes[n].cmd_q14 == t2.axes[n].cmd_q14
        assert max(t2.axes[n].enc_errors) == 0


# ---- scenario files -------------------------------------------------------------------------

def _scenario(extra: str) -> scenarios.Scenario:
    import tomllib

    cut = extra.find("[")                     # top-level keys before the tables
    top, tables = (extra, "") if cut < 0 else (extra[:cut], extra[cut:])
    text = top + 'duration_s = 1\n[[moves]]\ntarget_rad = 1\nduration_s = 1\n' + tables
    return scenarios.from_mapping(tomllib.loads(text), "test.toml", "t")


def test_fault_entries_parse() -> None:
    sc = _scenario('[[faults]]\nkind = "stall"\naxis = "left"\nat_s = 0.2\nuntil_s = 0.5\n'
                   'clear_s = 0.6\n[[faults]]\nkind = "encoder_lost"\naxis = "right"\n'
                   'at_s = 0.1\nmode = "jump"\njump_counts = -300\n[[faults]]\n'
                   'kind = "tracking"\naxis = "left"\nat_s = 0\ntorque_nm = -1.5\n')
    assert [f.kind for f in sc.faults] == ["stall", "encoder_lost", "tracking"]
    assert sc.faults[0].until_s == 0.5 and sc.faults[0].clear_s == 0.6
    assert sc.faults[1].jump_counts == -300 and sc.encoder == "counter"
    assert sc.faults[2].torque_nm == -1.5
    short = _scenario('[[faults]]\nkind = "encoder_miswired"\naxis = "left"\nat_s = 0.2\n'
                      'mode = "shorted"\n')
    assert short.encoder == "isr" and short.faults[0].mode == "shorted"
    assert _scenario('[[faults]]\nkind = "encoder_miswired"\naxis = "left"\nat_s = 0.2\n'
                     ).faults[0].mode == "reversed"


BAD_FAULTS = [
    ('[[faults]]\nkind = "fire"\naxis = "left"\nat_s = 0\n', "faults[0].kind"),
    ('[[faults]]\nkind = "stall"\nat_s = 0\n', "faults[0].axis"),
    ('[[faults]]\nkind = "stall"\naxis = "left"\n', "faults[0].at_s"),
    ('[[faults]]\nkind = "stall"\naxis = "left"\nat_s = 0.5\nuntil_s = 0.4\n',
     "faults[0].until_s"),
    ('[[faults]]\nkind = "stall"\naxis = "left"\nat_s = 0.5\nmode = "jump"\n', "faults[0].mode"),
    ('[[faults]]\nkind = "stall"\naxis = "left"\nat_s = 0.5\ntorque_nm = 1\n',
     "faults[0].torque_nm"),
    ('[[faults]]\nkind = "encoder_lost"\naxis = "left"\nat_s = 0\njump_counts = 5\n',
     "faults[0].jump_counts"),
    ('[[faults]]\nkind = "encoder_lost"\naxis = "left"\nat_s = 0\nmode = "jump"\n'
     'jump_counts = 0\n', "faults[0].jump_counts"),
    ('encoder = "isr"\n[[faults]]\nkind = "encoder_lost"\naxis = "left"\nat_s = 0\n'
     'mode = "jump"\n', "encoder"),
    ('encoder = "counter"\n[[faults]]\nkind = "encoder_miswired"\naxis = "left"\nat_s = 0\n'
     'mode = "shorted"\n', "encoder"),
    ('encoder = "spi"\n', "encoder"),
    ('faults = 3\n', "faults"),
]


@pytest.mark.parametrize("extra,field", BAD_FAULTS)
def test_bad_fault_entries(extra: str, field: str) -> None:
    with pytest.raises(ConfigError) as info:
        _scenario(extra)
    assert info.value.field == field, str(info.value)


@pytest.mark.slow
def test_cli_reports_fault_metrics(tmp_path: Path) -> None:
    f = tmp_path / "jam.toml"
    f.write_text('name = "jam"\nduration_s = 0.6\n[[moves]]\ntarget_rad = 1.0\n'
                 'duration_s = 0.5\n[[faults]]\nkind = "encoder_lost"\naxis = "right"\n'
                 'at_s = 0.1\nmode = "jump"\njump_counts = 40\n')
    out = tmp_path / "out"
    r = run_cli("sim", "--scenario", str(f), "--out", str(out), cwd=ROOT)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    right = m["axes"]["right"]
    assert right["fault_code"] == ENCODER_JUMP and right["fault_names"] == ["ENCODER_JUMP"]
    assert right["fault_detected_s"] == pytest.approx(0.1) and right["fault_latency_s"] == 0
    assert m["axes"]["left"]["fault_code"] == 0 and m["axes"]["left"]["fault_detected_s"] is None
    assert m["faults"] == [{"kind": "encoder_lost", "axis": "right", "at_s": 0.1,
                            "until_s": None, "clear_s": None, "mode": "jump",
                            "jump_counts": 40}]
    assert "ENCODER_JUMP" in r.stdout and "detected s" in r.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text('duration_s = 1\n[[moves]]\ntarget_rad = 1\nduration_s = 1\n[[faults]]\n'
                   'kind = "stall"\naxis = "middle"\nat_s = 0\n')
    r = run_cli("sim", "--scenario", str(bad), "--out", str(tmp_path / "o2"), cwd=ROOT)
    assert r.returncode == 2 and "faults.axis" in r.stderr and "Traceback" not in r.stderr


# ---- plant fault injection, generated documentation ----------------------------------------

def test_plant_lock_and_external_torque() -> None:
    from climbgen.sim.params import paper_robot
    from climbgen.sim.plant import BridgeInput, Plant

    axes, robot = paper_robot()
    plant = Plant(axes, robot, disturbances=True)
    for _ in range(50):
        plant.step({"left": BridgeInput.signed(1.0), "right": BridgeInput.signed(1.0)})
    plant.set_locked("left", True)
    angle = plant.angle("left")
    for _ in range(100):
        plant.step({"left": BridgeInput.signed(1.0), "right": BridgeInput.signed(-1.0)})
    assert plant.is_locked("left") and plant.angle("left") == angle and plant.speed("left") == 0
    assert plant.edges("left") == [] and plant.current("left") > 2.0    # stall current
    plant.set_locked("left", False)
    plant.step({"left": BridgeInput.signed(1.0), "right": BridgeInput.signed(0.0)})
    assert plant.angle("left") > angle
    # without disturbances a torque tau is exactly a duty tau / K_u
    a, b = Plant(axes, robot, disturbances=False), Plant(axes, robot, disturbances=False)
    ku = axes["left"].duty_torque
    a.set_external_torque("left", -0.2 * ku)
    assert a.external_torque("left") == pytest.approx(-0.2 * ku)
    for _ in range(200):
        a.step({"left": BridgeInput.signed(0.5), "right": BridgeInput.signed(0.0)})
        b.step({"left": BridgeInput.signed(0.3), "right": BridgeInput.signed(0.0)})
    assert a.angle("left") == pytest.approx(b.angle("left"), rel=1e-9)
    with pytest.raises(ValueError):
        a.set_external_torque("left", math.nan)


def test_thresholds_reach_the_header_and_the_report() -> None:
    from climbgen.codegen import render

    files = render.render(pipeline.build(_robot(fault_tracking_time_s=0.25)))
    header = files["climbgen_config.h"]
    for line in ("CLIMBGEN_LEFT_FAULT_STALL_CMD 15565", "CLIMBGEN_LEFT_FAULT_STALL_TICKS 200U",
                 "CLIMBGEN_RIGHT_FAULT_JUMP_COUNTS 8U", "CLIMBGEN_LEFT_FAULT_TRACKING_Q4 "
                 "INT32_C(917)", "CLIMBGEN_RIGHT_FAULT_TRACKING_TICKS 250U"):
        assert line in header, line
    assert "CLIMBGEN_FAULT_RUNAWAY = 0x08" in files["fault.h"]
    report = files["REPORT.md"]
    assert "## 10. Fault detection" in report and "250 ticks (0.25 s)" in report
    assert "| 0x10 | `CLIMBGEN_FAULT_TRACKING` |" in report
    assert "fault.c" in files["Makefile"] and "fault.h" in files["Makefile"]
