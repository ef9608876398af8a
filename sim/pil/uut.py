"""Units under test for processor-in-the-loop runs: what to call, how to model it, what to feed.

A :class:`Uut` bundles

* the C side: the generated sources to link and a small driver (``pil_uut.h`` / ``pil_uut.c``,
  written here per design) that maps the runner's channels onto the generated API and brackets
  every call to be costed with ``PIL_MARK`` (a *probe*);
* the bit-exact Python model that predicts every output (:class:`climbgen.sim.pil.vectors.Model`);
* its vectors: the full back-to-back vector and a shorter one for cost measurement.

:func:`units` lists the units a generated tree supports: the controller here, the whole control
tick in :mod:`climbgen.sim.pil.tick` (a driver that is also the replaying PIL HAL).  Runner,
encoding, targets, comparison and cost accounting are the same for both.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from climbgen.codegen.fixedpoint import FixedPointPlan, Term
from climbgen.codegen.models.gpi import GpiModel, GpiState

from . import cases as casegen
from .c_text import driver_text
from .vectors import Case, Model, Record, int32


@dataclass(frozen=True)
class Probe:
    """A costed call: ``name`` (the C function), ``module`` (for the per-module cost split)."""

    name: str
    module: str
    axis: str | None = None


class Uut:
    """Base of every unit under test; subclasses fill in the class attributes and methods."""

    name: str = ""
    #: What the unit is, one line (reports).
    title: str = ""
    #: True: :meth:`model` predicts every output.  False: the host (gcc, SIL) run of the same
    #: vector is the reference, checked by :meth:`verify` against the partial models there are.
    has_model: bool = True

    def __init__(self, design: dict[str, Any], tree: Path | None = None) -> None:
        self.design = design
        self.tree = tree
        self.axes: list[str] = list(design["axis_order"])

    # -- interface sizes -------------------------------------------------------------
    @property
    def inputs(self) -> list[str]:
        """Input channel names, in channel order."""
        raise NotImplementedError

    @property
    def outputs(self) -> list[str]:
        """Output field names, in the order the target prints them."""
        raise NotImplementedError

    @property
    def probes(self) -> list[Probe]:
        """The costed calls, in the order they run within one step."""
        raise NotImplementedError

    max_args: int = 0

    # -- C side ----------------------------------------------------------------------
    def sources(self, tree: Path) -> list[Path]:
        """Generated .c files of ``tree`` that the program links."""
        raise NotImplementedError

    def driver(self) -> dict[str, str]:
        """{file name: text} of the driver (pil_uut.h, pil_uut.c)."""
        raise NotImplementedError

    def header(self) -> str:
        """pil_uut.h: the sizes the runner needs.  Probe 0 is the empty calibration probe."""
        return driver_text("uut.h", name=self.name, inputs=self.inputs, outputs=self.outputs,
                           max_args=max(1, self.max_args), nprobes=len(self.probes) + 1)

    # -- model and vectors -------------------------------------------------------------
    def model(self) -> Model | None:
        """A fresh bit-exact model, in the reset state of a fresh target program."""
        raise NotImplementedError

    def verify(self, records: Sequence[Record], cases: Sequence[Case]) -> str:
        """Check a host reference against partial models: '' or the first problem."""
        return ""

    def cases(self, seed: int, closed_loop: bool = False) -> list[Case]:
        """The full back-to-back vector (edge cases and seeded random sequences);
        ``closed_loop``: with the cases co-simulated against the plant (their host library
        comes from the firmware build cache, climbgen.sim.buildcache)."""
        raise NotImplementedError

    def cost_cases(self, closed_loop: bool = False) -> list[Case]:
        """A shorter, representative vector for cost measurement."""
        raise NotImplementedError


# ------------------------------------------------------------------------------ controller
def plan_from_design(axis: dict[str, Any]) -> FixedPointPlan:
    """The fixed-point plan of one axis, rebuilt from design.json (``d["axes"][name]``)."""
    f = axis["fixed_point"]

    def term(key: str) -> Term:
        return Term(coef=int(f[key]["coef"]), k=int(f[key]["k"]))

    return FixedPointPlan(
        q_w=f["q_w"], s=f["s"], q_v=f["q_v"], e_max=f["e_max"], dy_max=f["dy_max"],
        lam=f["lam"], gamma1=term("gamma1"), gamma2=term("gamma2"), alpha=term("alpha"),
        m0=term("m0"), t0=term("t0"), e_clamp_transparent=f["e_clamp_transparent"],
        bounds={k: int(v) for k, v in axis["bounds"].items()})


#: Event kinds of the controller unit.
EV_INIT = 0      # args: pos per axis            -> gpi_init(&st[i], pos[i]) for every axis
EV_RESET = 1     # args: axis index, pos, cmd    -> gpi_reset_<axis>(&st[axis], pos, cmd)


class ControllerModel:
    """Every axis's :class:`climbgen.codegen.models.gpi.GpiModel`, stepped like the driver does."""

    def __init__(self, plans: list[FixedPointPlan]) -> None:
        self.axes = [GpiModel(p) for p in plans]

    def event(self, kind: int, args: tuple[int, ...]) -> int:
        if kind == EV_INIT and len(args) == len(self.axes):
            for m, pos in zip(self.axes, args):
                m.state = GpiState(0, 0, int32(pos))
            return 0
        if (kind == EV_RESET and len(args) == 3 and 0 <= args[0] < len(self.axes)
                and -32768 <= args[2] <= 32767):
            self.axes[args[0]].reset(args[1], args[2])
            return 0
        raise ValueError(f"controller: bad event {kind} {args}")

    def step(self, inputs: tuple[int, ...]) -> list[int]:
        out: list[int] = []
        for i, m in enumerate(self.axes):
            u = m.step(inputs[2 * i], inputs[2 * i + 1])
            st = m.state
            out += [u, st.acc1, st.acc2, st.pos_prev]
        return out


class ControllerUut(Uut):
    """``gpi_step_<axis>`` of every axis, one call per axis per step (gpi_controller.c)."""

    name = "controller"
    title = "GPI controller step, every axis (gpi_controller.c)"

    @property
    def inputs(self) -> list[str]:
        return [f"{sig}_{a}" for a in self.axes for sig in ("ref_q4", "pos")]

    @property
    def outputs(self) -> list[str]:
        return [f"{sig}_{a}" for a in self.axes for sig in ("u", "acc1", "acc2", "pos_prev")]

    @property
    def probes(self) -> list[Probe]:
        return [Probe(f"gpi_step_{a}", "controller", a) for a in self.axes]

    @property
    def max_args(self) -> int:  # type: ignore[override]
        return max(3, len(self.axes))

    def plans(self) -> list[FixedPointPlan]:
        return [plan_from_design(self.design["axes"][a]) for a in self.axes]

    def sources(self, tree: Path) -> list[Path]:
        return [tree / "gpi_controller.c"]

    def driver(self) -> dict[str, str]:
        c = driver_text("controller_driver.c", axes=self.axes, n=len(self.axes),
                        EV_INIT=EV_INIT, EV_RESET=EV_RESET)
        return {"pil_uut.h": self.header(), "pil_uut.c": c}

    def model(self) -> ControllerModel:
        return ControllerModel(self.plans())

    def cases(self, seed: int, closed_loop: bool = False) -> list[Case]:
        return casegen.controller_cases(self.design, self.plans(), seed)

    def cost_cases(self, closed_loop: bool = False) -> list[Case]:
        return casegen.controller_cost_cases(self.design, self.plans())
