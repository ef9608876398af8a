"""Fixed point: the C is bit-exact with the Python model, and no proven bound is ever exceeded."""

from __future__ import annotations

import ctypes
import random
import re
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

from climbgen.codegen import config, fixedpoint, pipeline
from climbgen.codegen.model import GpiModel

from conftest import build_shared

INT32 = st.integers(min_value=-(2**31), max_value=2**31 - 1)


class CState(ctypes.Structure):
    _fields_ = [("acc1", ctypes.c_int32), ("acc2", ctypes.c_int32), ("pos_prev", ctypes.c_int32)]


@pytest.fixture(scope="module", params=[0, 1], ids=["GPI_BYTE_SHIFTS=0", "GPI_BYTE_SHIFTS=1"])
def lib(request: pytest.FixtureRequest, paper_tree: Path,
        tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    """The controller built for the host both ways: the compiler's c x 2^k (Cortex-M, hosts) and
    the AVR form (16-bit pre-shift, 16 x 16 product, byte-first unsigned shift)."""
    so = tmp_path_factory.mktemp("gpi") / "libgpi.so"
    lib = build_shared([paper_tree / "gpi_controller.c"], so, [paper_tree],
                       [f"-DGPI_BYTE_SHIFTS={request.param}"])
    for name in ("left", "right"):
        fn = getattr(lib, f"gpi_step_{name}")
        fn.restype = ctypes.c_int16
        fn.argtypes = [ctypes.POINTER(CState), ctypes.c_int32, ctypes.c_int32]
        rs = getattr(lib, f"gpi_reset_{name}")
        rs.restype = None
        rs.argtypes = [ctypes.POINTER(CState), ctypes.c_int32, ctypes.c_int16]
    return lib


def _plan(paper_spec: config.RobotSpec, name: str) -> fixedpoint.FixedPointPlan:
    data = pipeline.build(paper_spec)["axes"][name]["fixed_point"]
    ax = paper_spec.axis(name)
    from climbgen.codegen import discrete
    ctrl = discrete.discretize(ax, paper_spec.ts_s, paper_spec.discretization)
    plan, _ = pipeline.choose_plan(ax, ctrl, discrete.zoh_plant(ax, paper_spec.ts_s),
                                   paper_spec.ts_s)
    assert plan.lam == data["lam"] and plan.q_w == data["q_w"]
    return plan


@pytest.fixture(scope="module")
def plans(paper_spec: config.RobotSpec) -> dict[str, fixedpoint.FixedPointPlan]:
    return {n: _plan(paper_spec, n) for n in ("left", "right")}


def _compare(lib: ctypes.CDLL, plan: fixedpoint.FixedPointPlan, name: str,
             seq: list[tuple[int, int]], pos0: int = 0) -> GpiModel:
    model = GpiModel(plan, pos=pos0)
    cst = CState(0, 0, pos0)
    step = getattr(lib, f"gpi_step_{name}")
    for k, (ref, pos) in enumerate(seq):
        u_c = step(ctypes.byref(cst), ref, pos)
        u_m = model.step(ref, pos)
        assert u_c == u_m, (k, ref, pos)
        assert (cst.acc1, cst.acc2, cst.pos_prev) == (model.state.acc1, model.state.acc2,
                                                     model.state.pos_prev), k
    return model


@pytest.mark.parametrize("name", ["left", "right"])
def test_c_matches_model_on_wild_inputs(lib: ctypes.CDLL, plans: dict, name: str) -> None:
    rng = random.Random(1234)
    seq = []
    pos = 0
    ref = 0
    for k in range(20000):
        r = rng.random()
        if r < 0.01:
            pos = rng.randint(-(2**31), 2**31 - 1)           # encoder fault: any jump
        elif r < 0.3:
            pos = (pos + rng.randint(-9, 9) + 2**31) % 2**32 - 2**31
        if rng.random() < 0.02:
            ref = rng.randint(-(2**31), 2**31 - 1)
        elif rng.random() < 0.2:
            ref = pos * 16 + rng.randint(-3000, 3000)
        seq.append(((ref + 2**31) % 2**32 - 2**31, pos))
    model = _compare(lib, plans[name], name, seq)
    # the proven bounds hold for all of it, and the worst case stays within them
    for key, peak in model.peak.items():
        assert peak <= plans[name].bounds[key], key


@settings(max_examples=60, deadline=None)
@given(seq=st.lists(st.tuples(INT32, INT32), min_size=1, max_size=200), pos0=INT32)
def test_c_matches_model_any_int32_sequence(lib: ctypes.CDLL, plans: dict,
                                            seq: list[tuple[int, int]], pos0: int) -> None:
    _compare(lib, plans["left"], "left", seq, pos0)


def test_saturating_extremes_reach_but_respect_bounds(lib: ctypes.CDLL, plans: dict) -> None:
    # bang-bang error with maximal speed in alternating directions drives the states hardest
    for name, plan in plans.items():
        seq = []
        pos = 0
        for k in range(6000):
            direction = 1 if (k // 150) % 2 == 0 else -1
            pos += direction * plan.dy_max
            seq.append((-direction * 2**30, pos))
        model = _compare(lib, plan, name, seq)
        for key in ("acc1", "acc2", "v"):
            assert model.peak[key] <= plan.bounds[key]


def test_reset_is_bumpless(lib: ctypes.CDLL, plans: dict) -> None:
    plan = plans["left"]
    cst = CState(0, 0, 0)
    lib.gpi_reset_left(ctypes.byref(cst), 1000, 8192)
    u = lib.gpi_step_left(ctypes.byref(cst), 1000 * 16, 1000)
    model = GpiModel(plan)
    model.reset(1000, 8192)
    assert model.step(1000 * 16, 1000) == u
    assert abs(u - 8192) <= 1 << (fixedpoint.Q_U - plan.q_w)


def test_controller_c_has_no_floating_point(paper_tree: Path) -> None:
    for name in ("gpi_controller.c", "gpi_controller.h", "climbgen_config.h"):
        code = re.sub(r"/\*.*?\*/|\"[^\"]*\"", "", (paper_tree / name).read_text(), flags=re.S)
        assert not re.search(r"\b(float|double)\b", code), name
        assert not re.search(r"\d\.\d", code), name


def test_bounds_fit_their_types(paper_data: dict) -> None:
    for ax in paper_data["axes"].values():
        b = ax["bounds"]
        for key in ("y1", "y2", "u_minus_y1", "y1_minus_y2", "e", "dy", "u", "u_w"):
            assert b[key] <= 32767, key
        for key in ("acc1", "acc2", "acc1_update", "acc2_update", "w", "v"):
            assert b[key] <= 2**31 - 1, key
        assert ax["fixed_point"]["e_clamp_transparent"]


@pytest.mark.slow  # a sweep of ten designs (make test runs it; make test-fast does not)
@pytest.mark.parametrize("pole", [-1.0, -5.0, -20.0, -100.0, -200.0])
@pytest.mark.parametrize("method", config.DISCRETIZATIONS)
def test_plans_exist_across_the_pole_range(pole: float, method: str) -> None:
    spec = config.override(config.paper_robot(), pole=pole, discretization=method)
    data = pipeline.build(spec)
    for ax in data["axes"].values():
        assert max(abs(complex(*z)) for z in ax["closed_loop_poles"]) < 1.0


def test_plan_search_prefers_byte_aligned_shifts_within_the_pole_tolerance() -> None:
    """The paper's axes run S = 16 and V_SHIFT = 8 (byte moves on 8-bit CPUs), and the chosen
    plan's closed-loop poles stay within BYTE_ALIGNED_POLE_TOL |pole| of the design (or as close
    as the most precise plan)."""
    from climbgen.codegen import analysis, discrete

    spec = config.paper_robot()
    for ax in spec.axes:
        ctrl = discrete.discretize(ax, spec.ts_s, spec.discretization)
        plant = discrete.zoh_plant(ax, spec.ts_s)
        plan, err = pipeline.choose_plan(ax, ctrl, plant, spec.ts_s)
        ref = analysis.float_poles(plant, ctrl)
        finest = min(pipeline._pole_error(p, plant, ref, spec.ts_s)
                     for p in fixedpoint.candidates(ax, ctrl, spec.ts_s))
        assert plan.s in fixedpoint.BYTE_ALIGNED_S, ax.name
        assert plan.q_v - fixedpoint.Q_U == fixedpoint.BYTE_ALIGNED_V_SHIFT, ax.name
        assert err <= max(finest, pipeline.BYTE_ALIGNED_POLE_TOL * abs(ax.pole)) + 1e-9


@pytest.mark.parametrize("pole", [-5.0, -50.0, -200.0])
@pytest.mark.parametrize("cpr", [1200, 4096])
def test_pre_shifted_signals_fit_int16(pole: float, cpr: int) -> None:
    """The AVR form of a term c x 2^k shifts its int16 signal by pre <= k first: that must fit."""
    axes = {"left": {"A": 159.0, "B": 11.0, "counts_per_rev": cpr},
            "right": {"A": 260.0, "B": 13.0, "counts_per_rev": cpr}}
    spec = config.override(config.from_mapping({"axes": axes}), pole=pole)
    for ax in pipeline.build(spec)["axes"].values():
        f, b = ax["fixed_point"], ax["bounds"]
        signal = {"gamma1": b["dy"], "gamma2": b["dy"], "m0": b["dy"], "t0": b["e"],
                  "alpha": b["y1_minus_y2"]}
        for key, bound in signal.items():
            t = f[key]
            assert 0 <= t["pre"] <= min(t["k"], 7)
            assert bound << t["pre"] <= 32767, (key, t)
