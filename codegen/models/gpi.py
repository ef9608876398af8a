"""Bit-exact Python model of the generated integer controller (``gpi_step_<axis>`` in C).

Python integers are unbounded and ``>>`` floors, which is exactly what the C helpers compute
with their portable unsigned-offset shifts; the model also asserts every proven bound, so a test
that drives it is a test of the overflow proof.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..fixedpoint import E_FRAC_BITS, Q_U, U_ONE, FixedPointPlan
from .ints import MASK32, clamp, rshift_round, to_int32, wrapdiff32  # noqa: F401 (the API)


class BoundViolation(AssertionError):
    """A value left the range that the fixed-point plan proves for it."""


@dataclass
class GpiState:
    """Caller-owned controller state (mirrors ``gpi_state_t``)."""

    acc1: int = 0
    acc2: int = 0
    pos_prev: int = 0


class GpiModel:
    """One axis of the controller, bit-exact with the C."""

    def __init__(self, plan: FixedPointPlan, pos: int = 0, check_bounds: bool = True) -> None:
        self.plan = plan
        self.check = check_bounds
        self.state = GpiState(pos_prev=to_int32(pos))
        self.peak: dict[str, int] = {k: 0 for k in plan.bounds}
        #: the tick's rest bookkeeping for this controller (``climbgen_axis_t.rest`` and
        #: ``rest_ref_q4``, climbgen_control() in climbgen.c; models/tick.py ``control``)
        self.rest = False
        self.rest_ref = 0

    def reset(self, pos: int, cmd: int = 0) -> None:
        """Bumpless reset (``gpi_reset_<axis>``): hold command ``cmd`` (Q14) from position pos."""
        p = self.plan
        acc = (clamp(cmd, U_ONE) >> (Q_U - p.q_w)) << p.s
        self.state = GpiState(acc1=acc, acc2=acc, pos_prev=to_int32(pos))
        self.rest = False           # the tick's next step decides (climbgen.c: ax->rest = 0)

    def _see(self, name: str, value: int) -> int:
        a = abs(value)
        if a > self.peak[name]:
            self.peak[name] = a
        if self.check and a > self.plan.bounds[name]:
            raise BoundViolation(f"{name} = {value} exceeds proven bound {self.plan.bounds[name]}")
        return value

    def step(self, ref_q4: int, pos: int) -> int:
        """One tick: reference in 1/16 counts, position in counts -> command in Q14."""
        p, st, see = self.plan, self.state, self._see
        ref_q4, pos = to_int32(ref_q4), to_int32(pos)
        dy = see("dy", clamp(wrapdiff32(pos, st.pos_prev), p.dy_max))
        st.pos_prev = pos
        e = see("e", clamp(wrapdiff32(ref_q4, (pos << E_FRAC_BITS) & MASK32), p.e_max))
        y1 = see("y1", rshift_round(see("acc1", st.acc1), p.s))
        y2 = see("y2", rshift_round(see("acc2", st.acc2), p.s))
        t_y2 = y2 << (p.q_v - p.q_w)
        d12 = see("y1_minus_y2", y1 - y2)
        t_al = p.alpha.value(d12)
        t_m0 = p.m0.value(dy)
        see("term_y2", t_y2)
        see("term_alpha", t_al)
        see("term_m0", t_m0)
        w = see("w", t_y2 + t_al + t_m0)
        v = see("v", w + see("term_t0", p.t0.value(e)))
        u = see("u", clamp(rshift_round(v, p.q_v - Q_U), U_ONE))
        u_w = see("u_w", u >> (Q_U - p.q_w))
        du = see("u_minus_y1", u_w - y1)
        st.acc1 = see("acc1_update", st.acc1 + p.lam * du + p.gamma1.value(dy))
        st.acc2 = see("acc2_update", st.acc2 + p.lam * d12 + p.gamma2.value(dy))
        return u
