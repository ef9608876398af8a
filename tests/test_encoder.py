"""Encoder module (encoder.c): 4x quadrature table, counter extension, wraps, inversion.

The C is built with UBSan into a shared library and compared bit-exactly with the Python models
of codegen/models/encoder.py, written from the definitions, not from the C.
"""

from __future__ import annotations

import ctypes

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fwbuild
from fwbuild import EncCfg, EncQuad, EncState

from climbgen.codegen.models.encoder import FORWARD_CYCLE, M16
from climbgen.codegen.models.encoder import counter_positions as counter_model
from climbgen.codegen.models.encoder import quad_step as quad_model
from climbgen.codegen.models.ints import to_int32 as wrap32


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    tree, _ = fwbuild.cached_tree(tmp_path_factory)
    return fwbuild.declare(fwbuild.shared_lib(tree, name="libenc.so",
                                              extra_flags=fwbuild.UBSAN))


def levels(ab: int) -> tuple[int, int]:
    return ab >> 1, ab & 1


def feed(lib: ctypes.CDLL, q: EncQuad, ab: int) -> None:
    lib.enc_isr_feed(ctypes.byref(q), *levels(ab))


def test_all_16_transitions(lib: ctypes.CDLL) -> None:
    seen = {"fwd": 0, "rev": 0, "none": 0, "bad": 0}
    for prev in range(4):
        for cur in range(4):
            q = EncQuad()
            lib.enc_quad_init(ctypes.byref(q), *levels(prev))
            assert (q.count, q.errors, q.ab) == (0, 0, prev)
            feed(lib, q, cur)
            want = quad_model(prev, cur)
            assert q.ab == cur, (prev, cur)
            if want is None:
                assert (q.count, q.errors) == (0, 1), (prev, cur)
                seen["bad"] += 1
            else:
                assert (q.count, q.errors) == (want & M16, 0), (prev, cur)
                seen[{1: "fwd", -1: "rev", 0: "none"}[want]] += 1
    assert seen == {"fwd": 4, "rev": 4, "none": 4, "bad": 4}


def test_any_nonzero_level_is_high(lib: ctypes.CDLL) -> None:
    q = EncQuad()
    lib.enc_quad_init(ctypes.byref(q), 0, 0)
    lib.enc_isr_feed(ctypes.byref(q), 0x80, 0)   # A high: 00 -> 10 forward
    lib.enc_isr_feed(ctypes.byref(q), 2, 255)    # 10 -> 11 forward
    assert (q.count, q.errors, q.ab) == (2, 0, 3)


def test_isr_counter_wraps_both_directions(lib: ctypes.CDLL) -> None:
    q = EncQuad()
    lib.enc_quad_init(ctypes.byref(q), 0, 0)
    n = 70000                                    # more than 2^16 edges: the count wraps
    for i in range(1, n + 1):
        feed(lib, q, FORWARD_CYCLE[i % 4])
    assert q.count == n & M16 and q.errors == 0
    for i in range(n + 1000 - 1, -1, -1):        # back past zero
        feed(lib, q, FORWARD_CYCLE[i % 4])
    assert q.count == -1000 & M16 and q.errors == 0


def test_error_counter_saturates_and_never_steps(lib: ctypes.CDLL) -> None:
    q = EncQuad()
    lib.enc_quad_init(ctypes.byref(q), 0, 0)
    for i in range(65540):
        feed(lib, q, 3 if i % 2 == 0 else 0)     # 00 <-> 11: both channels change
    assert (q.count, q.errors) == (0, 65535)


@settings(max_examples=200, deadline=None)
@given(start=st.integers(0, 3), seq=st.lists(st.integers(0, 3), max_size=400))
def test_isr_random_sequences_match_model(lib: ctypes.CDLL, start: int, seq: list[int]) -> None:
    q = EncQuad()
    lib.enc_quad_init(ctypes.byref(q), *levels(start))
    count, errors, prev = 0, 0, start
    for ab in seq:
        feed(lib, q, ab)
        step = quad_model(prev, ab)
        if step is None:
            errors += 1
        else:
            count += step
        prev = ab
        assert (q.count, q.errors, q.ab) == (count & M16, errors, ab)


def _run_counter(lib: ctypes.CDLL, pos0: int, raw0: int, raws: list[int],
                 invert: bool) -> list[int]:
    cfg = EncCfg(1200, int(invert))
    s = EncState()
    lib.enc_init(ctypes.byref(s), raw0, pos0)
    assert lib.enc_position(ctypes.byref(s)) == pos0
    out = []
    for raw in raws:
        out.append(lib.enc_update(ctypes.byref(cfg), ctypes.byref(s), raw))
        assert lib.enc_position(ctypes.byref(s)) == out[-1]
    return out


@settings(max_examples=200, deadline=None)
@given(pos0=st.integers(-2**31, 2**31 - 1), raw0=st.integers(0, M16), invert=st.booleans(),
       moves=st.lists(st.integers(-32767, 32767), max_size=300))
def test_counter_mode_loses_nothing_over_any_wraps(lib: ctypes.CDLL, pos0: int, raw0: int,
                                                   invert: bool, moves: list[int]) -> None:
    """True movement (|step| < 2^15 per read) is tracked exactly, modulo 2^32."""
    raws, raw = [], raw0
    for m in moves:
        raw = (raw + m) & M16
        raws.append(raw)
    got = _run_counter(lib, pos0, raw0, raws, invert)
    sign = -1 if invert else 1
    total = 0
    for m, pos in zip(moves, got):
        total += m
        assert pos == wrap32(pos0 + sign * total)


@settings(max_examples=200, deadline=None)
@given(pos0=st.integers(-2**31, 2**31 - 1), raw0=st.integers(0, M16), invert=st.booleans(),
       raws=st.lists(st.integers(0, M16), max_size=300))
def test_counter_mode_bit_exact_for_any_counter_values(lib: ctypes.CDLL, pos0: int, raw0: int,
                                                       invert: bool, raws: list[int]) -> None:
    """Also for jumps of 2^15 and more (read as the signed 16-bit difference)."""
    assert _run_counter(lib, pos0, raw0, raws, invert) == counter_model(pos0, raw0, raws, invert)


def test_repeated_wraps_both_directions(lib: ctypes.CDLL) -> None:
    moves = [30000] * 100 + [-32767] * 300 + [12345] * 50   # ~45 counter wraps each way
    raws, raw = [], 0
    for m in moves:
        raw = (raw + m) & M16
        raws.append(raw)
    for invert in (False, True):
        got = _run_counter(lib, 0, 0, raws, invert)
        sign = -1 if invert else 1
        assert got[99] == sign * 3_000_000
        assert got[399] == sign * (3_000_000 - 300 * 32767)
        assert got[-1] == sign * (3_000_000 - 300 * 32767 + 50 * 12345)


def test_position_wraps_modulo_2_32(lib: ctypes.CDLL) -> None:
    top = 2**31 - 1
    assert _run_counter(lib, top - 5, 100, [110], False) == [-2**31 + 4]
    assert _run_counter(lib, -2**31 + 2, 7, [2], False) == [top - 2]
    assert _run_counter(lib, -2**31, 0, [1], True) == [top]


def test_half_range_jump_reads_as_negative(lib: ctypes.CDLL) -> None:
    """The documented ambiguity: a step of exactly 32768 counts is -32768, either direction."""
    assert _run_counter(lib, 0, 0, [0x8000], False) == [-32768]
    assert _run_counter(lib, 0, 0, [0x8000], True) == [-32768]


def test_generated_config_table(tmp_path_factory: pytest.TempPathFactory) -> None:
    tree, data = fwbuild.cached_tree(
        tmp_path_factory, "inv-enc",
        fwbuild.robot(right={"counts_per_rev": 4096, "invert_encoder": True}))
    lib = fwbuild.declare(fwbuild.shared_lib(tree, name="libinv.so", extra_flags=fwbuild.UBSAN))
    cfg = fwbuild.table(lib, "enc_cfg", EncCfg, 2)
    assert [(c.counts_per_rev, c.invert) for c in cfg] == [(1200, 0), (4096, 1)]
    assert [a["invert_encoder"] for a in data["firmware"]["axes"]] == [0, 1]
    # through the tick: the same counter movement reads +n on left and -n on right
    lib.host_hal_reset()
    lib.host_set_counter(0, 65000)
    lib.host_set_counter(1, 65000)
    lib.host_init()
    for k in range(1, 40):
        lib.host_set_counter(0, (65000 + 97 * k) & M16)
        lib.host_set_counter(1, (65000 + 97 * k) & M16)
        lib.host_tick()
        assert (lib.host_position(0), lib.host_position(1)) == (97 * k, -97 * k)


def test_isr_mode_through_the_host_port(lib: ctypes.CDLL) -> None:
    """Pin-change feed -> decoder count -> hal_encoder_counter -> tick position."""
    lib.host_hal_reset()
    lib.host_quad_init(0, 0, 0)
    lib.host_quad_init(1, 1, 1)
    lib.host_init()
    for i in range(1, 1001):            # axis 0 forward 1000 edges, axis 1 backward 1000
        lib.host_feed_ab(0, *levels(FORWARD_CYCLE[i % 4]))
        lib.host_feed_ab(1, *levels(FORWARD_CYCLE[(2 - i) % 4]))
    lib.host_feed_ab(0, *levels(FORWARD_CYCLE[2]))   # 00 -> 11: invalid
    lib.host_tick()
    assert lib.host_position(0) == 1000 and lib.host_position(1) == -1000
    assert lib.host_encoder_errors(0) == 1 and lib.host_encoder_errors(1) == 0
