"""Controller behaviour on the bit-exact model against the linear plant with 1200-count encoder."""

from __future__ import annotations

import math

import numpy as np
import pytest

from climbgen.codegen import config, discrete, pipeline
from climbgen.codegen.model import GpiModel

from linear_plant import LinearWheel, run

SPEC = config.paper_robot()
STEP = round(math.pi / 3 * 1200 / (2 * math.pi))      # 200 counts


def plan_for(axis_name: str, method: str):
    spec = config.override(SPEC, discretization=method)
    ax = spec.axis(axis_name)
    ctrl = discrete.discretize(ax, spec.ts_s, method)
    plan, _ = pipeline.choose_plan(ax, ctrl, discrete.zoh_plant(ax, spec.ts_s), spec.ts_s)
    return ax, plan


CASES = [(a.name, m) for a in SPEC.axes for m in config.DISCRETIZATIONS]


@pytest.mark.parametrize("name,method", CASES)
def test_exact_integrator_under_constant_load(name: str, method: str) -> None:
    ax, plan = plan_for(name, method)
    for load in (0.3, -0.45, 0.06):
        wheel = LinearWheel(ax, SPEC.ts_s)
        ys, _ = run(GpiModel(plan), wheel, STEP * 16, 3000, load=load)
        assert abs(ys[-500:] - STEP).max() <= 1, (load, ys[-10:])


@pytest.mark.parametrize("name,method", CASES)
def test_response_does_not_depend_on_absolute_position(name: str, method: str) -> None:
    ax, plan = plan_for(name, method)
    base = None
    for offset in (0, 10**7, -(10**7), 2**31 - 150):
        wheel = LinearWheel(ax, SPEC.ts_s, offset_counts=offset)
        wrapped = (offset + 2**31) % 2**32 - 2**31
        model = GpiModel(plan, pos=wrapped)

        class Wrap:
            def step(self, ref: int, pos: int) -> int:
                return model.step(ref, (pos + 2**31) % 2**32 - 2**31)

        ys, us = run(Wrap(), wheel, ((offset + STEP) * 16 + 2**31) % 2**32 - 2**31, 800)
        if base is None:
            base = (ys, us)
        else:
            assert np.array_equal(us, base[1]) and np.array_equal(ys, base[0]), offset


@pytest.mark.parametrize("name,method", CASES)
def test_antiwindup_step_saturates_without_backlash(name: str, method: str) -> None:
    ax, plan = plan_for(name, method)
    ys, us = run(GpiModel(plan), LinearWheel(ax, SPEC.ts_s), STEP * 16, 1500)
    assert us.max() == 16384                       # the step saturates the command
    assert ys.min() >= -1                          # never backwards by more than 1 count
    backwards = max(0, max(np.maximum.accumulate(ys) - ys))
    assert backwards <= 2                           # no chatter driving the wheel back
    assert ys.max() - STEP <= 2                     # overshoot at most 2 counts
    assert abs(ys[-1] - STEP) <= 1


def test_clamped_velocity_form_would_fail() -> None:
    """The naive alternative (velocity form, clamp the output) overshoots: measured here."""
    ax, plan = plan_for("right", "tustin")
    c = discrete.tustin(ax, SPEC.ts_s)

    class VelocityForm:
        def __init__(self) -> None:
            self.u = 0.0
            self.d1 = 0.0
            self.e = [0.0, 0.0]
            self.dy1 = 0.0
            self.yp = 0

        def step(self, ref_q4: int, pos: int) -> int:
            e = ref_q4 / 16 - pos
            dy = pos - self.yp
            self.yp = pos
            t = c.T
            d = c.zc * self.d1 + t[0] * e + t[1] * self.e[0] + t[2] * self.e[1] \
                - c.m0 * dy - c.m1 * self.dy1
            self.d1, self.e, self.dy1 = d, [e, self.e[0]], dy
            self.u = min(1.0, max(-1.0, self.u + d))
            return round(self.u * 16384)

    ys, us = run(VelocityForm(), LinearWheel(ax, SPEC.ts_s), STEP * 16, 1500)
    assert ys.max() - STEP > 2 or ys.min() < -1
