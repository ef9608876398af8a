"""The trajectory module: generated C (gcc, UBSan) against the bit-exact model, the model against
exact rational arithmetic, queue semantics, the paper's Case 3, and cross-compilation.

Every test builds in tmp directories; the shared library is compiled with
``-fsanitize=undefined -fno-sanitize-recover=all``, so any undefined behaviour aborts the run.
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import os
import shutil
import subprocess
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from climbgen.codegen import config, pipeline, render
from climbgen.codegen import trajectory_data as td
from climbgen.codegen.models import trajectory as tm
from climbgen.codegen.firmware_data import WARN_FLAGS  # noqa: E402
from climbgen.sim.pil import targets

WARN = list(WARN_FLAGS)   # the one warning set (codegen/firmware_data.py)
MAXD = td.MAX_DELTA_COUNTS
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def missing(what: str) -> None:
    """Skip without a toolchain locally; in CI (CI=true) that is a failure."""
    if IN_CI:
        pytest.fail(f"{what} is required in CI but not installed")
    pytest.skip(f"{what} not installed")
SHIM = r"""
#include <stddef.h>
#include "trajectory.h"
size_t shim_size(void) { return sizeof(traj_state_t); }
void shim_run(int axis, traj_state_t *st, uint32_t n, int32_t *ref, int32_t *des, uint8_t *idle)
{
    uint32_t i;
    for (i = 0U; i < n; i++) {
        ref[i] = traj_step(&traj_cfg[axis], st, &des[i]);
        idle[i] = traj_idle(st);
        while (traj_prepare(&traj_cfg[axis], st) != 0U) {
        }
    }
}
/* one tick after la[i] traj_lookahead calls; had[i] = 1 when the current move's look-ahead
 * ring then holds the sample of the tick about to be evaluated (the tick takes it) */
void shim_run_la(int axis, traj_state_t *st, uint32_t n, const uint8_t *la, int32_t *ref,
                 int32_t *des, uint8_t *idle, uint8_t *had)
{
    uint32_t i;
    for (i = 0U; i < n; i++) {
        const traj_poly_t *p;
        uint8_t h;
        uint8_t c;
        for (c = 0U; c < la[i]; c++) {
            (void)traj_lookahead(&traj_cfg[axis], st);
        }
        p = &st->poly[st->cur];
        had[i] = 0U;
        if (st->mode == 1U && (uint32_t)st->k + 1U < st->n) {
            for (h = p->la_head; h != p->la_tail; h++) {
                had[i] = (uint8_t)(had[i] | (p->la_k[h % TRAJ_LOOKAHEAD] == st->k + 1U));
            }
        }
        ref[i] = traj_step(&traj_cfg[axis], st, &des[i]);
        idle[i] = traj_idle(st);
        while (traj_prepare(&traj_cfg[axis], st) != 0U) {
        }
    }
}
uint8_t shim_lookahead(int axis, traj_state_t *st) { return traj_lookahead(&traj_cfg[axis], st); }
/* the main loop of these tests: queue, then prepare everything before the next tick */
uint8_t shim_push(int axis, traj_state_t *st, int32_t target, uint32_t duration, uint32_t dwell)
{
    uint8_t queued = traj_push(st, target, duration, dwell);
    while (traj_prepare(&traj_cfg[axis], st) != 0U) {
    }
    return queued;
}
"""


class MainLoopModel(tm.TrajModel):
    """The model driven like the tests' C main loop: every push and every tick is followed by
    traj_prepare until nothing is left (so moves start exactly on time)."""

    def push(self, target: int, duration: int, dwell: int) -> bool:
        queued = super().push(target, duration, dwell)
        self.prepare_all()
        return queued

    def step(self) -> tuple[int, int]:
        out = super().step()
        self.prepare_all()
        return out

VARIANTS = {
    "paper": {},
    "order5": {"trajectory_order": 5},
    "noff": {"feedforward": False},
    "queue3": {"queue_length": 3},
    "paper48": {},          # the paper's design with the 48-bit Horner (AVR, M0+) on the host
}
#: extra compiler flags of a variant's shared library (paper48: also the AVR's division loop)
VARIANT_FLAGS = {"paper48": ["-DTRAJ_HORNER64=0", "-DTRAJ_DIV_LOOP=1"]}


@functools.lru_cache(maxsize=None)
def design(variant: str) -> dict:
    spec = dataclasses.replace(config.paper_robot(), **VARIANTS[variant])
    return pipeline.build(spec)


@functools.lru_cache(maxsize=None)
def rendered(variant: str) -> dict[str, str]:
    return render.render(design(variant))


def write_tree(variant: str, out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    for name, text in rendered(variant).items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text(text)
    return out


class CTraj:
    """ctypes driver of one axis of the compiled trajectory.c."""

    def __init__(self, lib: ctypes.CDLL, axis: int) -> None:
        self.lib, self.axis = lib, axis
        self.buf = ctypes.create_string_buffer(lib.shim_size())

    def init(self, pos: int) -> None:
        self.lib.traj_init(self.buf, ctypes.c_int32(tm.wrap32(pos)))

    def push(self, target: int, duration: int, dwell: int) -> bool:
        return bool(self.lib.shim_push(self.axis, self.buf, ctypes.c_int32(tm.wrap32(target)),
                                       ctypes.c_uint32(duration & 0xFFFFFFFF),
                                       ctypes.c_uint32(dwell & 0xFFFFFFFF)))

    def idle(self) -> bool:
        return bool(self.lib.traj_idle(self.buf))

    def run(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ref = np.zeros(n, dtype=np.int32)
        des = np.zeros(n, dtype=np.int32)
        idle = np.zeros(n, dtype=np.uint8)
        i32p = ctypes.POINTER(ctypes.c_int32)
        self.lib.shim_run(self.axis, self.buf, ctypes.c_uint32(n), ref.ctypes.data_as(i32p),
                          des.ctypes.data_as(i32p),
                          idle.ctypes.data_as(ctypes.POINTER(ctypes.c_uint8)))
        return ref, des, idle

    def run_la(self, la: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Ticks, each after ``la[i]`` traj_lookahead calls: (ref, des, idle, had), had[i] = 1
        when tick i found its sample in the look-ahead ring."""
        n = len(la)
        calls = np.array(la, dtype=np.uint8)
        ref = np.zeros(n, dtype=np.int32)
        des = np.zeros(n, dtype=np.int32)
        idle = np.zeros(n, dtype=np.uint8)
        had = np.zeros(n, dtype=np.uint8)
        i32p, u8p = ctypes.POINTER(ctypes.c_int32), ctypes.POINTER(ctypes.c_uint8)
        self.lib.shim_run_la(self.axis, self.buf, ctypes.c_uint32(n), calls.ctypes.data_as(u8p),
                             ref.ctypes.data_as(i32p), des.ctypes.data_as(i32p),
                             idle.ctypes.data_as(u8p), had.ctypes.data_as(u8p))
        return ref, des, idle, had


@pytest.fixture(scope="module")
def libs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, ctypes.CDLL]:
    out = {}
    for variant in VARIANTS:
        d = write_tree(variant, tmp_path_factory.mktemp(variant))
        (d / "shim.c").write_text(SHIM)
        so = d / "libtraj.so"
        subprocess.run(["gcc", *WARN, *VARIANT_FLAGS.get(variant, []), "-O1", "-shared",
                        "-fPIC", "-fsanitize=undefined",
                        "-fno-sanitize-recover=all", "-I", str(d), str(d / "trajectory.c"),
                        str(d / "shim.c"), "-o", str(so)], check=True, capture_output=True)
        lib = ctypes.CDLL(str(so))
        lib.shim_size.restype = ctypes.c_size_t
        lib.traj_push.restype = ctypes.c_uint8
        lib.shim_push.restype = ctypes.c_uint8
        lib.traj_idle.restype = ctypes.c_uint8
        out[variant] = lib
    return out


def pair(libs: dict[str, ctypes.CDLL], variant: str, axis: str = "left") -> tuple[CTraj, MainLoopModel]:
    d = design(variant)
    c = CTraj(libs[variant], d["axis_order"].index(axis))
    return c, MainLoopModel(tm.TrajConfig.from_design(d, axis))


def run_both(c: CTraj, m: MainLoopModel, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ref, des, idle = c.run(n)
    for i in range(n):
        mr, md = m.step()
        assert (int(ref[i]), int(des[i]), bool(idle[i])) == (mr, md, m.idle()), f"tick {i}"
    return ref, des, idle


def a_ticks(variant: str = "paper", axis: str = "left") -> Fraction:
    spec = dataclasses.replace(config.paper_robot(), **VARIANTS[variant])
    return td.alpha_ticks(spec.axis(axis), spec.ts_s)


# ---- design data -------------------------------------------------------------------------

def test_centred_coefficients_reproduce_the_polynomials() -> None:
    for order, tau in td.TAU_POLYNOMIALS.items():
        eps = td.centred_coefficients(order)
        for y in (Fraction(-1), Fraction(-1, 3), Fraction(0), Fraction(5, 7), Fraction(1)):
            tau_v = (1 + y) / 2
            assert sum(Fraction(e, 1024) * y**j for j, e in enumerate(eps)) == \
                sum(c * tau_v**i for i, c in enumerate(tau))
    # 10th order: s(0) = 0, s(1) = 1, smooth to the 4th derivative at both ends
    s = td.TAU_POLYNOMIALS[10]
    for end in (0, 1):
        for der in range(1, 5):
            assert sum(Fraction(c) * _falling(i, der) * Fraction(end) ** (i - der)
                       for i, c in enumerate(s) if i >= der) == 0


def _falling(i: int, r: int) -> int:
    out = 1
    for t in range(r):
        out *= i - t
    return out


def test_feedforward_limit_is_tight_for_the_paper_axes() -> None:
    d = design("paper")
    eps = d["trajectory"]["eps"]
    for name in d["axis_order"]:
        ax = d["axes"][name]["trajectory"]
        assert ax["ff_enabled"] and ax["ff_min_ticks"] == 7
        # one tick shorter, the continuous shaped reference of a 2^20-count move leaves int32,
        # and its samples come within 10 % of it: the limit is not loose
        a = a_ticks("paper", name)
        assert td._exact_offset_bound(eps, float(a), 6) > 2**31
        peak = max(abs(tm.exact_offsets(MAXD, 6, k, 10, a)[1]) for k in range(1, 6))
        assert 0.9 * 2**31 < peak < 2**31
    assert d["trajectory"]["bound_pre_round_error_lsb"] < 0.5
    assert d["axes"]["left"]["trajectory"]["ff_bound_pre_round_error_lsb"] < 0.5


def test_slow_pole_needs_longer_moves_for_feedforward() -> None:
    spec = config.override(config.paper_robot(), pole=-5.0)
    data = td.axis_data(spec.axes[0], spec)
    assert data["alpha_ticks"] == pytest.approx(200.0)
    assert 50 < data["ff_min_ticks"] < 100


# ---- the model against exact arithmetic ---------------------------------------------------

def _check_error(order: str, n: int, d: int, ks: list[int]) -> None:
    cfg = tm.TrajConfig.from_design(design(order), "left")
    mc = tm.setup(cfg, d, n)
    a = a_ticks(order) if mc.ref is not None else None
    for k in ks:
        if not 0 < k < n:
            continue
        des, ref = tm.evaluate(mc, k)
        x_des, x_ref = tm.exact_offsets(d, n, k, design(order)["trajectory"]["order"], a)
        for got, exact in ((des, x_des), (ref, x_ref)):
            assert abs(got - exact) < 1, (n, d, k, got, float(exact))
            if exact.denominator == 1:
                assert got == exact


@settings(max_examples=400, deadline=None)
@given(n=st.integers(10, 60000), d=st.integers(-MAXD, MAXD), data=st.data())
def test_error_below_one_lsb_random(n: int, d: int, data: st.DataObject) -> None:
    ks = data.draw(st.lists(st.integers(1, n - 1), min_size=1, max_size=6))
    _check_error("paper", n, d, ks)


@settings(max_examples=100, deadline=None)
@given(n=st.integers(5, 60000), d=st.integers(-MAXD, MAXD), data=st.data())
def test_error_below_one_lsb_order5(n: int, d: int, data: st.DataObject) -> None:
    _check_error("order5", n, d, data.draw(st.lists(st.integers(1, n - 1), min_size=1,
                                                     max_size=6)))


@pytest.mark.parametrize("n", [7, 8, 9, 10, 11, 15, 16, 17, 100, 1023, 1024, 1025, 32767,
                               32768, 32769, 59999, 60000])
@pytest.mark.parametrize("d", [MAXD, -MAXD, 1, -1, 200, 0])
def test_error_below_one_lsb_corners(n: int, d: int) -> None:
    ks = sorted({1, 2, 3, n // 3, n // 2, (n + 1) // 2, 4 * n // 9, 5 * n // 9, n - 3, n - 2,
                 n - 1})
    _check_error("paper", n, d, ks)


def test_error_below_one_lsb_every_tick_of_short_extreme_moves() -> None:
    for n in (7, 8, 10, 12, 20, 64):
        for d in (MAXD, -MAXD, MAXD - 1):
            _check_error("paper", n, d, list(range(1, n)))


# ---- C against the model -----------------------------------------------------------------

move = st.tuples(st.one_of(st.integers(-MAXD, MAXD), st.sampled_from([MAXD + 1, -MAXD - 1])),
                 st.one_of(st.integers(0, 40), st.integers(0, 400), st.sampled_from([60001])),
                 st.integers(0, 12), st.integers(0, 300))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(variant=st.sampled_from(sorted(VARIANTS)), axis=st.sampled_from(["left", "right"]),
       pos=st.one_of(st.integers(-2**31, 2**31 - 1), st.sampled_from([2**31 - 5, -2**31 + 3])),
       moves=st.lists(move, max_size=10))
def test_c_bit_exact_with_model(libs, variant, axis, pos, moves) -> None:
    c, m = pair(libs, variant, axis)
    c.init(pos)
    m.init(pos)
    for delta, duration, dwell, ticks in moves:
        target = m.last + delta
        assert c.push(target, duration, dwell) == m.push(target, duration, dwell)
        run_both(c, m, ticks)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(variant=st.sampled_from(["paper", "paper48", "noff"]), axis=st.sampled_from(["left", "right"]),
       moves=st.lists(st.tuples(st.integers(-MAXD, MAXD), st.integers(1, 40), st.integers(0, 3),
                                st.lists(st.integers(0, 5), min_size=1, max_size=60)),
                      max_size=6))
def test_outputs_do_not_depend_on_the_lookahead(libs, variant, axis, moves) -> None:
    """Whatever the main loop's traj_lookahead calls between ticks (none, some, many, in any
    pattern), every tick's outputs are the model's, bit for bit."""
    c, m = pair(libs, variant, axis)
    c.init(7)
    m.init(7)
    for delta, duration, dwell, la in moves:
        target = m.last + delta
        assert c.push(target, duration, dwell) == m.push(target, duration, dwell)
        ref, des, idle, _ = c.run_la(la)
        for i in range(len(la)):
            mr, md = m.step()
            assert (int(ref[i]), int(des[i]), bool(idle[i])) == (mr, md, m.idle()), f"tick {i}"


@pytest.mark.parametrize("variant,calls", [("paper", 1), ("paper48", 1), ("noff", 1), ("paper", 3)])
def test_lookahead_keeps_the_evaluation_out_of_the_tick(libs, variant: str, calls: int) -> None:
    """With ``calls`` traj_lookahead calls before every tick (one sample each) every evaluating
    tick finds its sample, the first tick of a move included; after ticks without look-ahead
    (the tick evaluated itself) the ring catches up within two ticks."""
    c, m = pair(libs, variant, "right")
    c.init(0)
    m.init(0)
    n = 50
    assert c.push(3000, n, 0) and m.push(3000, n, 0)
    assert c.push(-500, n, 2) and m.push(-500, n, 2)
    la = [calls] * (n + 10) + [0] * 7 + [calls] * (n - 7 + 5)
    ref, des, _, had = c.run_la(la)
    for i in range(len(la)):
        assert (int(ref[i]), int(des[i])) == m.step(), f"tick {i}"
    # tick 0 starts move 1 (k = 0, no evaluation); ticks 1 .. n-1 evaluate; tick n starts move 2
    assert had[1:n].all()
    second = range(n + 1, 2 * n)                   # k = 1 .. n-1 of move 2
    starved = [i for i in second if la[i] == 0]
    # once the ring's samples (at most TRAJ_LOOKAHEAD = 2) are used up, the tick evaluates itself
    assert starved and not had[starved[2:]].any()
    resumed = [i for i in second if i > max(starved) + 2]
    assert resumed and had[resumed].all()


@pytest.mark.slow  # 16 moves of up to 60000 ticks in C and the model (make test runs it; make test-fast does not)
@pytest.mark.parametrize("variant", ["paper", "paper48"])
@pytest.mark.parametrize("n,d", [(10, MAXD), (10, -MAXD), (7, MAXD), (60000, MAXD),
                                 (32769, -MAXD), (60000, -12345), (1, MAXD), (2, -MAXD)])
def test_long_and_extreme_moves_bit_exact_and_exact_at_the_end(libs, variant: str, n: int,
                                                                d: int) -> None:
    c, m = pair(libs, variant)
    start = 2**31 - 100   # the move wraps the int32 position range
    c.init(start)
    m.init(start)
    assert c.push(start + d, n, 0) and m.push(start + d, n, 0)
    ref, des, idle = c.run(n + 3)
    cfg = m.cfg
    mc = tm.setup(cfg, d, n) if n >= 2 else None
    base = tm.wrap32(start) << 4
    for k in range(n + 1):
        if 0 < k < n:
            want_des, want_ref = tm.evaluate(mc, k)
        else:
            want_des = want_ref = 16 * d * (k // n)
        assert int(des[k]) == tm.wrap32(base + want_des), k
        assert int(ref[k]) == tm.wrap32(base + want_ref), k
    end = tm.wrap32((start + d) << 4)
    assert list(ref[n:]) == [end] * 3 and list(des[n:]) == [end] * 3
    assert not idle[:n].any() and idle[n:].all()


# ---- semantics ----------------------------------------------------------------------------

def test_queue_full_and_rejected_pushes(libs) -> None:
    for variant in ("paper", "queue3"):
        c, m = pair(libs, variant)
        qlen = design(variant)["trajectory"]["queue_length"]
        c.init(0)
        assert c.push(MAXD, 5, 0)                      # exactly 2^20 is accepted
        assert not c.push(2 * MAXD + 1, 5, 0)          # 2^20 + 1 from the previous target
        assert not c.push(0, 0, 0)                     # duration 0
        assert not c.push(0, 60001, 0)                 # longer than 60 s
        assert c.push(0, 60000, 3)                     # exactly 60 s
        for _ in range(qlen - 2):
            assert c.push(0, 1, 0)
        assert not c.push(0, 1, 0)                     # full
        c.run(1)                                       # the first move leaves the queue
        assert c.push(0, 1, 0)
        assert not c.push(0, 1, 0)


def test_rejected_push_changes_nothing(libs) -> None:
    c1, _ = pair(libs, "paper")
    c2, _ = pair(libs, "paper")
    for c in (c1, c2):
        c.init(-77)
        assert c.push(500, 30, 4)
    assert not c2.push(500 + MAXD + 1, 30, 0) and not c2.push(0, 0, 1)
    for c in (c1, c2):
        assert c.push(-300, 20, 0)
    assert all((a == b).all() for a, b in zip(c1.run(80), c2.run(80)))


def test_wrap_safe_difference_across_int32_limits(libs) -> None:
    c, _ = pair(libs, "paper")
    c.init(2**31 - 10)
    assert c.push(-2**31 + 10, 50, 0)                  # +20 counts across the wrap
    ref, des, _ = c.run(51)
    assert int(des[50]) == tm.wrap32((-2**31 + 10) << 4)
    steps = np.diff(des.astype(np.int64)) % 2**32
    assert (steps < 2**8).all()                        # monotone +20 counts, never a jump


def test_dwell_timing_and_idle(libs) -> None:
    c, m = pair(libs, "paper")
    c.init(1000)
    m.init(1000)
    assert c.idle() and m.idle()
    for cc in (c, m):
        assert cc.push(1100, 20, 5) and cc.push(900, 30, 0) and cc.push(950, 10, 7)
    assert not c.idle()
    ref, des, idle = run_both(c, m, 80)
    # k = 0 of the first move is the first call (the held position), targets N + dwell apart
    assert des[0] == 1000 * 16 and des[10] > 1000 * 16
    assert (des[20:26] == 1100 * 16).all() and des[40] < 1000 * 16
    assert des[25 + 30] == 900 * 16 and des[60] > 900 * 16
    assert des[55 + 10] == 950 * 16 and (des[65:] == 950 * 16).all()
    assert not idle[:72].any() and idle[72:].all()      # 65 + dwell 7
    assert (ref[65:] == 950 * 16).all()


def test_case3_returns_exactly_to_zero(libs) -> None:
    c, m = pair(libs, "paper")
    c.init(0)
    m.init(0)
    steps = [200, 400, 600, 400, 200, 0]
    for target in steps:
        assert c.push(target, 800, 0)
        assert m.push(target, 800, 0)
    ref, des, idle = c.run(4802)
    for i, target in enumerate(steps):
        assert des[800 * (i + 1)] == 16 * target and ref[800 * (i + 1)] == 16 * target
    assert des[-1] == 0 and ref[-1] == 0 and idle[4800:].all() and not idle[:4800].any()
    # spot-check against the exact trajectory inside the third move (200 -> ... -> 600)
    a = a_ticks()
    for k in (1, 100, 355, 400, 799):
        x_des, x_ref = tm.exact_offsets(200, 800, k, 10, a)
        assert abs(int(des[1600 + k]) - (16 * 400 + x_des)) < 1
        assert abs(int(ref[1600 + k]) - (16 * 400 + x_ref)) < 1
    # bit-exact with the model on the whole sequence
    m2 = MainLoopModel(m.cfg)
    m2.init(0)
    for target in steps:
        m2.push(target, 800, 0)
    got = [m2.step() for _ in range(4802)]
    assert [r for r, _ in got] == list(ref) and [x for _, x in got] == list(des)


def test_feedforward_on_off_and_short_moves(libs) -> None:
    for variant in ("paper", "noff"):
        c, _ = pair(libs, variant)
        c.init(0)
        assert c.push(1200, 400, 0)                     # one wheel revolution in 0.4 s
        assert c.push(1100, 6, 0)                       # shorter than ff_min_ticks
        ref, des, _ = c.run(410)
        if variant == "noff":
            assert (ref == des).all()
        else:
            # theta_ref - theta* = 2 alpha theta*' + alpha^2 theta*'' (alpha = 20 ticks): it
            # leads while theta* accelerates, to within 2 LSB of the exact difference
            a = a_ticks()
            for k in range(1, 400):
                x_des, x_ref = tm.exact_offsets(1200, 400, k, 10, a)
                assert abs(int(ref[k]) - int(des[k]) - (x_ref - x_des)) < 2
            assert (ref[20:170] > des[20:170] + 16).all()
            assert (ref[401:] == des[401:]).all()       # the 6-tick move: no feedforward
        assert des[400] == ref[400] == 1200 * 16 and des[406] == ref[406] == 1100 * 16


def test_order5_shape(libs) -> None:
    c, m = pair(libs, "order5")
    c.init(0)
    m.init(0)
    c.push(MAXD, 1000, 0)
    m.push(MAXD, 1000, 0)
    ref, des, _ = run_both(c, m, 1001)
    assert des[500] == 16 * MAXD // 2                  # odd-symmetric: exactly half at tau = 1/2
    assert des[1000] == 16 * MAXD
    x = tm.exact_offsets(MAXD, 1000, 100, 5, None)[0]
    assert abs(int(des[100]) - x) < 1 and x == 16 * MAXD * Fraction(856, 100000)


# ---- cross-compilation --------------------------------------------------------------------

CROSS = {
    "avr": ["avr-gcc", "-mmcu=atmega328p", "-Os"],
    "cortex-m3": ["arm-none-eabi-gcc", "-mcpu=cortex-m3", "-mthumb", "-O2"],
    "cortex-m0plus": ["arm-none-eabi-gcc", "-mcpu=cortex-m0plus", "-mthumb", "-O2"],
    "host-clang": ["clang", "-O2"],
}


@pytest.mark.toolchain
@pytest.mark.parametrize("target", sorted(CROSS))
@pytest.mark.parametrize("variant", ["paper", "order5", "noff"])
def test_cross_compiles_with_all_warnings(tmp_path: Path, target: str, variant: str) -> None:
    cc = CROSS[target]
    if shutil.which(cc[0]) is None:
        missing(cc[0])
    d = write_tree(variant, tmp_path)
    (d / "only_header.c").write_text('#include "trajectory.h"\n')
    for src in ("trajectory.c", "only_header.c"):
        proc = subprocess.run([*cc, *WARN, "-I", str(d), "-c", str(d / src), "-o",
                               str(tmp_path / (src + ".o"))], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr


# ---- same bits on host, Cortex-M3 (QEMU) and ATmega328P (simavr) --------------------------

CROSS_DIR = Path(__file__).parent / "cross"
CROSS_MOVES = [(MAXD, 10, 0), (-MAXD, 10, 2), (MAXD, 7, 0), (-MAXD, 6, 0), (200, 800, 0),
               (-123457, 33, 1), (MAXD, 2, 0), (-5, 1, 3), (777777, 257, 0), (-MAXD, 129, 0)]


@functools.lru_cache(maxsize=None)
def scenario_hash(variant: str) -> int:
    """The hash that tests/cross/scenario.c computes, from the Python model."""
    h = 2166136261

    def mix(v: int) -> None:
        nonlocal h
        x = v & 0xFFFFFFFF
        for _ in range(4):
            h = ((h ^ (x & 0xFF)) * 16777619) & 0xFFFFFFFF
            x >>= 8

    d = design(variant)
    for axis in d["axis_order"]:
        m = MainLoopModel(tm.TrajConfig.from_design(d, axis))
        last = 2147483000
        m.init(last)
        for delta, duration, dwell in CROSS_MOVES:
            last = tm.wrap32(last + delta)
            mix(int(m.push(last, duration, dwell)))
        for t in range(1600):
            ref, des = m.step()
            mix(ref)
            mix(des)
            mix(int(m.idle()))
            if t == 700:
                mix(int(m.push(last + 1000, 20, 0)))
    return h


def _hash_of(output: str) -> int:
    for line in output.splitlines():
        if "HASH " in line:
            return int(line.split("HASH ")[1][:8], 16)
    raise AssertionError(f"no hash in {output!r}")


#: test id -> harness target (sim/pil/targets.py), optimisation, extra compiler/linker flags
RUNNERS = {"host": ("host", "-O2", ("-fsanitize=undefined", "-fno-sanitize-recover=all")),
           "cortex-m3": ("m3", "-O2", ()),
           "atmega328p": ("avr", "-Os", ())}


@pytest.mark.toolchain
@pytest.mark.parametrize("machine", sorted(RUNNERS))
@pytest.mark.parametrize("variant", ["paper", "order5"])
def test_same_bits_on_host_arm_and_avr(tmp_path: Path, variant: str, machine: str) -> None:
    name, opt, extra = RUNNERS[machine]
    t = targets.TARGETS[name]
    for tool in t.missing():
        missing(tool)
    d = write_tree(variant, tmp_path / "fw")
    srcs = [d / "trajectory.c", CROSS_DIR / "scenario.c", CROSS_DIR / "main.c"]
    out = targets.run_c(t, srcs, tmp_path / "build", include=[d], opt=opt, extra=extra)
    assert _hash_of(out) == scenario_hash(variant)


@pytest.mark.toolchain
def test_cppcheck_clean(tmp_path: Path) -> None:
    if shutil.which("cppcheck") is None:
        missing("cppcheck")
    d = write_tree("paper", tmp_path)
    proc = subprocess.run(["cppcheck", "--enable=all", "--error-exitcode=1",
                           "--suppress=missingIncludeSystem", "--suppress=unusedFunction",
                           "-q", "-I", str(d), str(d / "trajectory.c")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


# ---- the queue is single-producer/single-consumer: a tick may interrupt any producer store ----

HOOK_H = "void shim_hook(unsigned point);\n"
HOOK_C = r"""
#include <stddef.h>
#include "trajectory.h"
/* TRAJ_PRODUCER_HOOK(point) = shim_hook(point): the armed call runs a tick right there, on the
 * same state, as a timer interrupt between two producer stores would. */
static traj_state_t *hook_st;
static int hook_axis;
static long hook_at = -1;
static long hook_calls;
static int hook_fired;
static int32_t hook_ref;
static int32_t hook_des;
void shim_hook(unsigned point)
{
    (void)point;
    if (hook_calls++ == hook_at) {
        hook_ref = traj_step(&traj_cfg[hook_axis], hook_st, &hook_des);
        hook_fired = 1;
    }
}
void shim_arm(int axis, traj_state_t *st, long at)
{
    hook_st = st; hook_axis = axis; hook_at = at; hook_calls = 0; hook_fired = 0;
}
int shim_fired(int32_t *ref, int32_t *des) { *ref = hook_ref; *des = hook_des; return hook_fired; }
"""


@pytest.fixture(scope="module")
def hooked(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    d = write_tree("queue3", tmp_path_factory.mktemp("hooked"))
    (d / "shim.c").write_text(SHIM + HOOK_C)
    (d / "hook.h").write_text(HOOK_H)
    so = d / "libhooked.so"
    subprocess.run(["gcc", *WARN, "-O1", "-shared", "-fPIC", "-fsanitize=undefined",
                    "-fno-sanitize-recover=all", "-include", str(d / "hook.h"),
                    "-DTRAJ_PRODUCER_HOOK(p)=shim_hook(p)", "-I", str(d),
                    str(d / "trajectory.c"), str(d / "shim.c"), "-o", str(so)],
                   check=True, capture_output=True)
    lib = ctypes.CDLL(str(so))
    lib.shim_size.restype = ctypes.c_size_t
    lib.shim_push.restype = ctypes.c_uint8
    lib.traj_push.restype = ctypes.c_uint8
    lib.traj_prepare.restype = ctypes.c_uint8
    lib.shim_lookahead.restype = ctypes.c_uint8
    lib.shim_fired.restype = ctypes.c_int
    return lib


#: moves run to completion before the interleaved push: they wrap head/tail (ring of 2 x 3)
PRE_MOVES = [(300, 12, 0), (-40, 2, 1), (5000, 30, 0), (4990, 1, 0), (0, 25, 2), (17, 3, 0),
             (-900, 40, 0)]


def _interleaved_c(lib: ctypes.CDLL, axis: int, move: tuple[int, int, int], pending: int,
                   at: int, after: int) -> list[tuple[int, int]] | None:
    """Outputs of the tick interrupting the producer at its ``at``-th store, then ``after``
    ticks; None when the producer has fewer stores."""
    c = CTraj(lib, axis)
    c.init(0)
    for target, n, dwell in PRE_MOVES:
        assert c.push(target, n, dwell)
        c.run(n + dwell + 1)
    if pending:                         # the tick that will interrupt ends a running move
        assert c.push(-100, pending, 0)
        c.run(pending)
    lib.shim_arm(axis, c.buf, ctypes.c_long(at))
    assert c.push(*move)                # traj_push, then traj_prepare until done
    ref, des = ctypes.c_int32(), ctypes.c_int32()
    if not lib.shim_fired(ctypes.byref(ref), ctypes.byref(des)):
        return None
    r, dd, _ = c.run(after)
    return [(ref.value, des.value)] + list(zip(r.tolist(), dd.tolist()))


def _linearizations(cfg: tm.TrajConfig, move: tuple[int, int, int], pending: int,
                    after: int) -> list[list[tuple[int, int]]]:
    """Model outputs with the interrupting tick after each atomic producer operation."""
    out = []
    m0 = MainLoopModel(cfg)
    m0.init(0)
    for target, n, dwell in PRE_MOVES:
        assert m0.push(target, n, dwell)
        for _ in range(n + dwell + 1):
            m0.step()
    if pending:
        assert m0.push(-100, pending, 0)
        for _ in range(pending):
            m0.step()
    slices = 1 + m0.slices_needed(move[1])
    for j in range(slices + 1):
        m = dataclasses.replace(m0, queue=list(m0.queue))
        ops = [lambda: tm.TrajModel.push(m, *move)] + [m.prepare] * (slices - 1)
        for op in ops[:j]:
            op()
        seq = [tm.TrajModel.step(m)]
        for op in ops[j:]:
            op()
        seq += [m.step() for _ in range(after)]
        out.append([(r, d) for r, d in seq])
    return out


@pytest.mark.parametrize("move,pending", [((700, 40, 3), 0), ((700, 40, 3), 5), ((-20, 1, 0), 0),
                                          ((650, 2, 0), 4)])
def test_tick_interrupting_the_producer_never_sees_a_torn_move(hooked, move, pending) -> None:
    """A tick at every store of traj_push and of every traj_prepare slice (through the test
    hook) gives exactly the outputs of the model with that tick before or after one whole
    producer operation: the move is seen not queued, queued but not prepared, or complete."""
    d = design("queue3")
    axis = d["axis_order"].index("right")
    cfg = tm.TrajConfig.from_design(d, "right")
    after = move[1] + move[2] + 6
    allowed = _linearizations(cfg, move, pending, after)
    points = 0
    seen = set()
    while True:
        got = _interleaved_c(hooked, axis, move, pending, points, after)
        if got is None:
            break
        assert got in allowed, f"tick at producer store {points}: no linearization matches"
        seen.add(allowed.index(got))
        points += 1
    assert points >= 5 + (1 if move[1] < 2 else td.prep_slices(cfg.degree))
    assert len(seen) >= 2               # both "before" and "after" were hit


@pytest.mark.parametrize("before,la_before", [(1, 2), (5, 2), (5, 0), (37, 1), (38, 2), (39, 2)])
def test_tick_interrupting_the_lookahead_gives_the_model_outputs(hooked, before: int,
                                                                 la_before: int) -> None:
    """A tick at every store of traj_lookahead (through the test hook; the ring full, filling,
    empty after ticks without look-ahead, or at the move's last ticks) and the ticks after it
    give exactly the model's outputs: a sample is taken only when complete and of its tick."""
    d = design("queue3")
    axis = d["axis_order"].index("right")
    cfg = tm.TrajConfig.from_design(d, "right")
    move, after = (700, 40, 3), 12
    m = MainLoopModel(cfg)
    m.init(0)
    assert m.push(*move)
    expected = [m.step() for _ in range(before + 1 + after)][before:]
    points = 0
    while True:
        c = CTraj(hooked, axis)
        c.init(0)
        assert c.push(*move)
        c.run_la([la_before] * before)
        hooked.shim_arm(axis, c.buf, ctypes.c_long(points))
        while hooked.shim_lookahead(axis, c.buf):  # the main loop: look ahead until done
            pass
        ref, des = ctypes.c_int32(), ctypes.c_int32()
        if not hooked.shim_fired(ctypes.byref(ref), ctypes.byref(des)):
            break
        r, dd, _, _ = c.run_la([2] * after)
        got = [(ref.value, des.value)] + list(zip(r.tolist(), dd.tolist()))
        assert got == expected, f"tick at look-ahead store {points}"
        points += 1
    assert points >= (2 if before < 39 else 0)


def _calls_reachable(objdump: str, root: str) -> set[str]:
    """Every function reachable from ``root`` in ``objdump -dr`` output of an object built with
    -ffunction-sections (calls are R_AVR_CALL / R_ARM_THM_CALL relocations)."""
    calls: dict[str, set[str]] = {}
    current = None
    for line in objdump.splitlines():
        head = line.strip()
        if head.endswith(">:") and "<" in head:
            current = head.split("<", 1)[1][:-2]
            calls.setdefault(current, set())
        elif current is not None and ("R_AVR_CALL" in head or "R_ARM_THM_CALL" in head):
            # a static callee is named by its section (.text.<name>, -ffunction-sections)
            calls[current].add(head.split()[-1].split("+")[0].removeprefix(".text."))
    seen, todo = set(), [root]
    while todo:
        for callee in calls.get(todo.pop(), ()):
            if callee not in seen:
                seen.add(callee)
                todo.append(callee)
    return seen


def test_avr_tick_path_has_no_64bit_helpers(tmp_path: Path) -> None:
    """traj_step (the tick's part of the trajectory) reaches no 64-bit libgcc helper on the
    ATmega328P (its evaluation is the `mul`-step assembly, traj_asm_eval2, the time variable
    a 16-bit product); the 64-bit helpers stay in traj_prepare (main loop)."""
    if shutil.which("avr-gcc") is None:
        missing("avr-gcc")
    d = write_tree("paper", tmp_path)
    obj = tmp_path / "trajectory.o"
    subprocess.run(["avr-gcc", "-mmcu=atmega328p", "-Os", *WARN, "-ffunction-sections",
                    "-I", str(d), "-c", str(d / "trajectory.c"), "-o", str(obj)], check=True)
    dump = subprocess.run(["avr-objdump", "-dr", str(obj)], capture_output=True, text=True,
                          check=True).stdout
    tick = _calls_reachable(dump, "traj_step")
    helpers = {c for c in tick if c.startswith("__")}
    assert "traj_asm_eval2" in tick and any(c.startswith("traj_step_full") for c in tick), tick
    assert not {c for c in helpers if c.endswith(("di3", "di2", "di3_s8"))}, helpers
    assert {c for c in _calls_reachable(dump, "traj_prepare") if c.endswith("di3")}  # control


# ---- the ATmega's assembly Horner loop against the model, at the extremes -----------------

def _horner_cases(degree: int, n: int = 320) -> list[tuple[int, int]]:
    """The (theta*, theta_ref) lines tests/cross/horner.c prints, from the model's horner()
    (same xorshift32): two random coefficient sets per case, the second's top coefficient
    replaced by the first's (c_ref[deg] = c_des[deg], as for every move)."""
    state = 2463534242
    extremes = (0, 1, -1, 255, -256, 256, 32768, -32768, 65535, -65535, 65534, -65534)

    def nxt() -> int:
        nonlocal state
        state ^= (state << 13) & 0xFFFFFFFF
        state ^= state >> 17
        state ^= (state << 5) & 0xFFFFFFFF
        return state

    def horner(coeffs: list[int], v: int, limit: float) -> int:
        b = coeffs[-1]          # tm.horner without its output-range check (|b| up to 2^46.5)
        for cj in reversed(coeffs[:-1]):
            b = cj + tm.mulv(b, v)
            assert abs(b) < limit
        return ((b + (1 << (td.GUARD_BITS - 1))) >> td.GUARD_BITS) & 0xFFFFFFFF

    out = []
    for i in range(n):
        sets = []
        for top in (35, 43):    # theta* (40-bit Horner on the ATmega), theta_ref
            coeffs = []
            for _ in range(degree + 1):
                r_hi, r_lo = nxt(), nxt()
                bits = top if i % 8 == 0 else 1 + nxt() % top
                mag = ((r_hi << 16) | (r_lo & 0xFFFF)) & ((1 << bits) - 1)
                coeffs.append(-mag if r_lo & 0x10000 else mag)
            sets.append(coeffs)
        sets[1][-1] = sets[0][-1]
        pick = nxt()
        v = extremes[(pick >> 1) % 12] if pick & 1 else (pick >> 1) % 131071 - 65535
        out.append((horner(sets[0], v, td.DES_HORNER_LIMIT),
                    horner(sets[1], v, td.HORNER_LIMIT)))
    return out


@pytest.mark.toolchain
@pytest.mark.parametrize("machine", ["host", "atmega328p"])
@pytest.mark.parametrize("variant", ["paper", "order5"])
def test_avr_assembly_horner_matches_the_model_at_the_extremes(tmp_path: Path, variant: str,
                                                               machine: str) -> None:
    """The ATmega328P's `mul`-step Horner (TRAJ_HORNER_AVR_ASM: theta* on 40 bits and theta_ref
    on 48 of one sample, with their shared first product) and the 16-bit-limb C (host,
    TRAJ_HORNER64=0) print the model's horner() for 320 pairs of coefficient sets with 1 .. 35
    (theta*) and 1 .. 43 (theta_ref) magnitude bits per coefficient, both signs, |v| up to
    2^16 - 1."""
    name, opt, extra = RUNNERS[machine]
    t = targets.TARGETS[name]
    for tool in t.missing():
        missing(tool)
    d = write_tree(variant, tmp_path / "fw")
    defines = ["-DTRAJ_HORNER64=0"] if machine == "host" else []
    out = targets.run_c(t, [CROSS_DIR / "horner.c"], tmp_path / "build", include=[d],
                        defines=defines, opt=opt, extra=extra)
    lines = out.split("\n")
    assert "END" in lines, out[-200:]
    got = [tuple(int(x, 16) for x in ln.split()) for ln in lines[:lines.index("END")]]
    want = _horner_cases(design(variant)["trajectory"]["degree"])
    assert len(got) == len(want)
    bad = [i for i, (g, w) in enumerate(zip(got, want)) if g != w]
    assert not bad, (f"{len(bad)} mismatches, first at case {bad[0]}: "
                     f"{got[bad[0]]} != {want[bad[0]]}")


def test_sigma_is_the_bit_length_of_n_minus_1() -> None:
    """The vectorized sigma(N) of the proof is (N - 1).bit_length() for every N up to
    2^20 (the proof uses N <= 65535), at each power of two and both its neighbours."""
    n = np.arange(1, 2**20 + 2, dtype=np.float64)
    want = np.array([(v - 1).bit_length() for v in range(1, 2**20 + 2)], dtype=np.float64)
    assert np.array_equal(td._sigma(n), want)
