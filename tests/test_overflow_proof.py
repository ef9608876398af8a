"""The overflow proof, checked: for every bounded signal of the controller, the input sequence
that attains its l1 bound is driven through the bit-exact model and the C, and the bound is
reached but never exceeded.

Between rounding and saturation the controller is a linear system of two states in units of
one q_w LSB (x = acc / 2^S, see codegen/fixedpoint.py)::

    x' = A x + b_u u_w + b_dy dy + b_e1 eps1 + b_e2 eps2,     A = [[1 - lam, 0], [lam, 1 - lam]]
    b_u = (lam, 0), b_dy = (gamma1, gamma2), b_e1 = (-lam, lam), b_e2 = (0, -lam)

with eps1, eps2 in [-1/2, 1/2) the rounding errors of y1, y2.  Its two free inputs can be set to
anything in their ranges, tick by tick: the applied command u_w = +-2^q_w by a reference error of
exactly +-e_max (the e clamp is transparent: t0 e_max > 2^q_v + |w|, so v saturates with the sign
of e), and dy = +-dy_max by the position increments.  Every bounded signal sigma is, at the tick
it is computed, a linear functional c of the state plus terms of the current tick's inputs, so
over a horizon of T ticks

    sigma = sum_k c A^k (b_u u_w[T-1-k] + b_dy dy[T-1-k]) + current terms + rounding terms.

The worst-case sequence takes u_w[T-1-k] = sign(c A^k b_u) 2^q_w and dy[T-1-k] =
sign(c A^k b_dy) dy_max (the time-reversed sign of the impulse response) and the current inputs
with the sign of their coefficients; its linear part is exactly L_T = the l1 norm, the largest
value any sequence can give.  What is checked, per signal, axis and sign:

* never exceeded: the model (which asserts every bound at every tick) and the C (bit-exact with
  it, built with UBSan) run the sequence, and the peak P <= B, the proven bound;
* reached: P >= L_T - R, where R is the rounding term's own l1 bound (1/2 LSB per rounding,
  times the l1 norm of its response).  So the sequence attains the true supremum up to rounding;
* why B - P remains: for the states (acc1, acc2, y1, y2) and the signals that are one of them
  plus an exactly attained term (term_y2, u_minus_y1, e, dy, u, u_w, term_m0, term_t0), B - L is
  only the proof's margins: R (counted as a worst case, not attained), the +1 LSB safety of
  fixedpoint._plan_with and its 1e-9 relative margin, so P/B >= 99.9 %.  For the signals whose
  bound is a triangle inequality over separately bounded parts -- y1_minus_y2 <= |y1| + |y2|,
  term_alpha and w and v (built from it and from y2), acc*_update <= |acc*| + |increment| -- no
  single sequence maximizes every part at once; P reaches the true supremum L (checked) and the
  rest, B - L, is the triangle inequality's slack, measured here and listed in
  docs/verification.md.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from climbgen.codegen import config, discrete, fixedpoint, pipeline
from climbgen.codegen.model import GpiModel, to_int32
from conftest import STRICT, build_shared, need_tool

#: Signals whose bound is the state's l1 bound (plus exactly attained terms): P/B >= this.
TIGHT = 0.999
TIGHT_SIGNALS = ("acc1", "acc2", "y1", "y2", "term_y2", "u_minus_y1", "e", "dy", "u", "u_w",
                 "term_m0", "term_t0")
TRIANGLE_SIGNALS = ("y1_minus_y2", "term_alpha", "w", "v", "acc1_update", "acc2_update")


class CState(ctypes.Structure):
    _fields_ = [("acc1", ctypes.c_int32), ("acc2", ctypes.c_int32), ("pos_prev", ctypes.c_int32)]


@dataclass(frozen=True)
class Lin:
    """The linear system of one axis, in q_w LSB (floats of the exact integer coefficients)."""

    plan: fixedpoint.FixedPointPlan
    lam: float
    g1: float
    g2: float
    alpha: int          # alpha coefficient of (y1 - y2) in v, integer (coef * 2^k)
    y2_scale: int       # 2^(q_v - q_w)
    m0: int             # coefficient of dy in v (coef * 2^k)
    t0: int             # coefficient of e in v

    @classmethod
    def of(cls, plan: fixedpoint.FixedPointPlan) -> "Lin":
        s = 2.0**plan.s
        return cls(plan, plan.lam / s, plan.gamma1.coef * 2**plan.gamma1.k / s,
                   plan.gamma2.coef * 2**plan.gamma2.k / s, plan.alpha.coef * 2**plan.alpha.k,
                   1 << (plan.q_v - plan.q_w), plan.m0.coef * 2**plan.m0.k,
                   plan.t0.coef * 2**plan.t0.k)

    def responses(self, b: tuple[float, float], n: int) -> np.ndarray:
        """A^k b for k = 0 .. n-1, shape (n, 2)."""
        out = np.empty((n, 2))
        x1, x2 = b
        r = 1.0 - self.lam
        for k in range(n):
            out[k] = (x1, x2)
            x1, x2 = r * x1, self.lam * x1 + r * x2
        return out


@dataclass(frozen=True)
class Target:
    """One signal: state functional c (in the signal's units per q_w LSB of x1, x2) and the
    current tick's inputs.  ``update``: the signal is the *new* state, so the current tick's
    inputs are part of the pattern (k = 0)."""

    c: tuple[float, float]
    current_e: int = 0          # sign of e at the observed tick (0: any)
    current_dy: int = 0         # sign of dy at the observed tick (0: any)
    extra: float = 0.0          # exactly attained magnitude of the current terms
    obs_round: float = 0.0      # rounding at the observation (y = round(x)), signal units
    update: bool = False


def targets(lin: Lin) -> dict[str, Target]:
    p = lin.plan
    s = float(1 << p.s)
    sgn = lambda x: 1 if x >= 0 else -1  # noqa: E731
    uw = float(1 << p.q_w)
    w_c = (float(lin.alpha), float(lin.y2_scale - lin.alpha))   # y2 + alpha (y1 - y2)
    w_round = 0.5 * (abs(w_c[0]) + abs(w_c[1]))
    m0 = abs(lin.m0) * p.dy_max
    t0 = abs(lin.t0) * p.e_max
    return {
        "acc1": Target((s, 0.0)),
        "acc2": Target((0.0, s)),
        "y1": Target((1.0, 0.0), obs_round=0.5),
        "y2": Target((0.0, 1.0), obs_round=0.5),
        "term_y2": Target((0.0, float(lin.y2_scale)), obs_round=0.5 * lin.y2_scale),
        "y1_minus_y2": Target((1.0, -1.0), obs_round=1.0),
        "term_alpha": Target((float(abs(lin.alpha)), -float(abs(lin.alpha))),
                             obs_round=float(abs(lin.alpha))),
        "u_minus_y1": Target((1.0, 0.0), current_e=-1, extra=uw, obs_round=0.5),
        "w": Target(w_c, current_dy=sgn(lin.m0), extra=m0, obs_round=w_round),
        "v": Target(w_c, current_dy=sgn(lin.m0), current_e=sgn(lin.t0), extra=m0 + t0,
                    obs_round=w_round),
        "acc1_update": Target((s, 0.0), update=True),
        "acc2_update": Target((0.0, s), update=True),
        # exactly attained by any saturating tick at full speed
        "e": Target((0.0, 0.0), current_e=1, extra=p.e_max),
        "dy": Target((0.0, 0.0), current_dy=1, extra=p.dy_max),
        "u": Target((0.0, 0.0), current_e=1, extra=fixedpoint.U_ONE),
        "u_w": Target((0.0, 0.0), current_e=1, extra=uw),
        "term_m0": Target((0.0, 0.0), current_dy=1, extra=m0),
        "term_t0": Target((0.0, 0.0), current_e=1, extra=t0),
    }


def worst_case(lin: Lin, tg: Target, horizon: int, sign: int
               ) -> tuple[list[int], list[int], float, float]:
    """(u signs, dy values) for ticks 0..horizon, the linear supremum L_T and the rounding R."""
    p = lin.plan
    n = horizon + (1 if tg.update else 0)
    c = np.array(tg.c)
    h_u = lin.responses((lin.lam, 0.0), n) @ c
    h_dy = lin.responses((lin.g1, lin.g2), n) @ c
    h_e1 = lin.responses((-lin.lam, lin.lam), n) @ c
    h_e2 = lin.responses((0.0, -lin.lam), n) @ c
    us, dys = [], []
    for tick in range(horizon + 1):
        k = (horizon - tick) if tg.update else (horizon - 1 - tick)
        if k >= 0:
            us.append(sign * (1 if h_u[k] >= 0 else -1))
            dys.append(sign * (1 if h_dy[k] >= 0 else -1) * p.dy_max)
        else:                                    # the observed tick itself
            us.append(sign * (tg.current_e or 1))
            dys.append(sign * (tg.current_dy or 1) * p.dy_max)
    lin_sup = (np.abs(h_u).sum() * (1 << p.q_w) + np.abs(h_dy).sum() * p.dy_max + tg.extra)
    rounding = 0.5 * (np.abs(h_e1).sum() + np.abs(h_e2).sum()) + tg.obs_round
    return us, dys, float(lin_sup), float(rounding)


def drive(lin: Lin, us: list[int], dys: list[int], step, pos0: int) -> tuple[dict, int]:
    """Run the sequence through the model (bounds asserted) and the C; returns peaks."""
    p = lin.plan
    model = GpiModel(p, pos=pos0)
    cst = CState(0, 0, pos0)
    pos = pos0
    c_acc_peak = 0
    for tick, (u_sign, dy) in enumerate(zip(us, dys)):
        pos = to_int32(pos + dy)
        ref = to_int32(16 * pos + u_sign * p.e_max)
        u_c = step(ctypes.byref(cst), ref, pos)
        u_m = model.step(ref, pos)
        assert u_c == u_m == u_sign * fixedpoint.U_ONE, (tick, u_c, u_m)   # u is forced
        assert (cst.acc1, cst.acc2) == (model.state.acc1, model.state.acc2), tick
        c_acc_peak = max(c_acc_peak, abs(cst.acc1), abs(cst.acc2))
    return model.peak, c_acc_peak


def _plans(spec: config.RobotSpec) -> dict[str, fixedpoint.FixedPointPlan]:
    out = {}
    for ax in spec.axes:
        ctrl = discrete.discretize(ax, spec.ts_s, spec.discretization)
        out[ax.name] = pipeline.choose_plan(ax, ctrl, discrete.zoh_plant(ax, spec.ts_s),
                                            spec.ts_s)[0]
    return out


DESIGNS = {
    "paper": config.paper_robot(),
    "exact-100": config.override(config.paper_robot(), pole=-100.0, discretization="exact"),
}


@pytest.fixture(scope="module", params=sorted(DESIGNS))
def design(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    need_tool("gcc")
    from climbgen.codegen import render
    from conftest import write_tree

    spec = DESIGNS[request.param]
    data = pipeline.build(spec)
    tree = write_tree(render.render(data), tmp_path_factory.mktemp(f"proof-{request.param}"))
    lib = build_shared([tree / "gpi_controller.c"], tree / "libgpi.so", [tree],
                       ["-fsanitize=undefined", "-fno-sanitize-recover=all"])
    plans = _plans(spec)
    for name, plan in plans.items():
        assert data["axes"][name]["bounds"] == plan.bounds
        fn = getattr(lib, f"gpi_step_{name}")
        fn.restype = ctypes.c_int16
        fn.argtypes = [ctypes.POINTER(CState), ctypes.c_int32, ctypes.c_int32]
    return request.param, lib, plans


def _horizon(lin: Lin) -> int:
    """Ticks after which r^k k < 1e-13: the sequence's start no longer matters."""
    r = 1.0 - lin.lam
    k = 50
    while r**k * k > 1e-13:
        k += 50
    return k


RESULTS: dict[tuple[str, str, str], tuple[int, float, int]] = {}


def test_worst_case_sequences_reach_but_never_exceed_every_bound(design) -> None:
    which, lib, plans = design
    for name, plan in plans.items():
        lin = Lin.of(plan)
        horizon = _horizon(lin)
        step = getattr(lib, f"gpi_step_{name}")
        tgs = targets(lin)
        assert set(tgs) == set(plan.bounds), "a bounded signal has no worst case here"
        for sig, tg in tgs.items():
            bound = plan.bounds[sig]
            for sign in (1, -1):
                us, dys, lin_sup, rounding = worst_case(lin, tg, horizon, sign)
                # start near the int32 wrap so the sequence crosses it, too
                peaks, c_acc = drive(lin, us, dys, step, pos0=2**31 - 5000)
                peak = peaks[sig]
                assert peak <= bound, (which, name, sig, sign)
                assert lin_sup <= bound, (which, name, sig, "linear supremum above the bound")
                assert peak >= lin_sup - rounding - 1e-6 * lin_sup, (
                    which, name, sig, sign, peak, lin_sup, rounding)
                if sig in ("acc1", "acc2"):
                    assert c_acc <= max(plan.bounds["acc1"], plan.bounds["acc2"])
                prev = RESULTS.get((which, name, sig))
                if prev is None or peak > prev[0]:
                    RESULTS[(which, name, sig)] = (peak, lin_sup, bound)
            peak, lin_sup, _ = RESULTS[(which, name, sig)]
            if sig in TIGHT_SIGNALS:
                assert peak >= TIGHT * bound, (which, name, sig, peak, bound)
            else:
                assert sig in TRIANGLE_SIGNALS, sig
    # the measured table that docs/verification.md quotes (pytest -s shows it)
    print(f"\n{which}: signal, axis, peak, true supremum L, bound, peak/bound")
    rows = sorted((k[2], k[1], v) for k, v in RESULTS.items() if k[0] == which)
    for sig, name, (peak, lin_sup, bound) in rows:
        print(f"  {sig:<12} {name:<6} {peak:>11} {lin_sup:>15.1f} {bound:>11}  "
              f"{100.0 * peak / bound:7.3f} %")


def test_state_bounds_are_the_closed_form_l1_norms(design) -> None:
    """Direct summation of the impulse responses == fixedpoint's closed forms (independent)."""
    _, _, plans = design
    for plan in plans.values():
        lin = Lin.of(plan)
        n = _horizon(lin) * 2
        closed = fixedpoint._l1_states(lin.lam, lin.g1, lin.g2)
        for inp, b in (("u", (lin.lam, 0.0)), ("dy", (lin.g1, lin.g2)),
                       ("eps1", (-lin.lam, lin.lam)), ("eps2", (0.0, -lin.lam))):
            h = lin.responses(b, n)
            direct = (np.abs(h[:, 0]).sum(), np.abs(h[:, 1]).sum(), np.abs(h[:, 0] - h[:, 1]).sum())
            for got, want in zip(direct, closed[inp]):
                assert got == pytest.approx(want, rel=1e-9, abs=1e-12), (inp, got, want)


def test_triangle_bounds_are_what_the_proof_says(design) -> None:
    """The composite bounds are the sums the proof adds up (so their slack is that sum's)."""
    _, _, plans = design
    for plan in plans.values():
        b = plan.bounds
        assert b["y1_minus_y2"] == b["y1"] + b["y2"]
        assert b["u_minus_y1"] == b["u_w"] + b["y1"]
        assert b["w"] == b["term_y2"] + b["term_alpha"] + b["term_m0"]
        assert b["v"] == b["w"] + b["term_t0"]
        assert b["acc1_update"] > b["acc1"] and b["acc2_update"] > b["acc2"]
