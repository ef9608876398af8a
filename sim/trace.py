"""The record of one co-simulation run: per tick and per axis, what the paper's figures show."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field

import numpy as np


@dataclass
class AxisTrace:
    """Signals of one axis, one entry per tick (units in the names)."""

    desired_rad: list[float] = field(default_factory=list)   # theta*(t), the desired trajectory
    reference_rad: list[float] = field(default_factory=list)  # what the controller is fed
    angle_rad: list[float] = field(default_factory=list)     # true wheel angle (plant)
    counts: list[int] = field(default_factory=list)          # encoder position (firmware)
    u: list[float] = field(default_factory=list)             # applied command, PWM fraction
    targets_rad: list[float] = field(default_factory=list)   # target of the current move
    desired_q4: list[int] = field(default_factory=list)      # theta*, Q4 counts from the origin
    cmd_q14: list[int] = field(default_factory=list)         # firmware command, Q14
    fault: list[int] = field(default_factory=list)           # latched fault code after the tick
    bridge: list[tuple[int, int, int, int]] = field(default_factory=list)  # compare, in1, in2, en
    enc_errors: list[int] = field(default_factory=list)      # invalid transitions (ISR decoder)
    reaction: list[int] = field(default_factory=list)        # fault reaction in effect (fault.h)

    def arrays(self) -> dict[str, np.ndarray]:
        """The signals as numpy arrays."""
        return {k: np.asarray(v) for k, v in vars(self).items()}


@dataclass
class Trace:
    """A whole run: time (s) and the axes in firmware order."""

    t_s: list[float] = field(default_factory=list)
    axes: dict[str, AxisTrace] = field(default_factory=dict)

    def csv_text(self) -> str:
        """One row per tick: t, then for each axis desired, reference, angle, counts, u, fault."""
        names = list(self.axes)
        cols = ["desired_rad", "reference_rad", "angle_rad", "counts", "u", "fault"]
        fh = io.StringIO(newline="")
        w = csv.writer(fh)
        w.writerow(["t_s"] + [f"{n}_{c}" for n in names for c in cols])
        for i, t in enumerate(self.t_s):
            row: list[object] = [f"{t:.6f}"]
            for n in names:
                a = self.axes[n]
                row += [f"{a.desired_rad[i]:.9g}", f"{a.reference_rad[i]:.9g}",
                        f"{a.angle_rad[i]:.9g}", a.counts[i], f"{a.u[i]:.6g}",
                        a.fault[i] if a.fault else 0]
            w.writerow(row)
        return fh.getvalue()
