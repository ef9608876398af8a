"""Plots in the paper's layout (Figures 7-9): position, control signal, error; a row per axis."""

from __future__ import annotations

from typing import BinaryIO

import numpy as np
# the figure and its Agg canvas only: pyplot (its backend machinery and figure manager) is
# not needed for a file and costs a third of the import
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .trace import Trace

#: Fixed margins, inches (left, right, bottom, top, gap between columns, gap between rows):
#: what tight_layout chose for these labels, without its extra layout pass (a third of a plot).
MARGINS_IN = (0.85, 0.15, 0.55, 0.75, 0.95, 0.45)


def plot(trace: Trace, title: str, out: BinaryIO) -> None:
    """Write a PNG into the binary file ``out`` (the caller writes it with climbgen.codegen.output):
    columns (a) reference and position, (b) control signal, (c) error."""
    t = np.asarray(trace.t_s)
    names = list(trace.axes)
    width, height = 15.0, 3.4 * len(names)
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    left, right, bottom, top, wgap, hgap = MARGINS_IN
    cell_w = (width - left - right - 2 * wgap) / 3
    cell_h = (height - bottom - top - (len(names) - 1) * hgap) / len(names)
    axs = fig.subplots(len(names), 3, squeeze=False, gridspec_kw={
        "left": left / width, "right": 1 - right / width, "bottom": bottom / height,
        "top": 1 - top / height, "wspace": wgap / cell_w, "hspace": hgap / cell_h})
    for row, name in enumerate(names):
        s = trace.axes[name].arrays()
        a, b, c = axs[row]
        a.plot(t, s["desired_rad"], "k--", lw=1.2, label="desired θ*")
        if not np.allclose(s["reference_rad"], s["desired_rad"]):
            a.plot(t, s["reference_rad"], color="0.6", lw=0.8, label="shaped reference")
        a.plot(t, s["angle_rad"], "b", lw=1.2, label="wheel angle θ")
        a.set_ylabel(f"{name}\nposition (rad)")
        a.legend(loc="best", fontsize=8)
        b.plot(t, s["u"], "r", lw=0.8)
        b.axhline(1.0, color="0.7", lw=0.6)
        b.axhline(-1.0, color="0.7", lw=0.6)
        b.set_ylabel("control (PWM)")
        c.plot(t, s["desired_rad"] - s["angle_rad"], "g", lw=0.8)
        c.set_ylabel("error θ* − θ (rad)")
        for ax in (a, b, c):
            ax.grid(True, lw=0.3)
            # fewer ticks than matplotlib's default: a fifth of the time of a plot is ticks
            ax.locator_params(axis="x", nbins=6)
            ax.locator_params(axis="y", nbins=5)
        faulted = [i for i, code in enumerate(trace.axes[name].fault) if code]
        if faulted:
            for ax in (a, b, c):
                ax.axvline(t[faulted[0]], color="m", lw=1.0, ls=":")
            a.text(t[faulted[0]], a.get_ylim()[1], " fault", color="m", va="top", fontsize=8)
    for ax, label in zip(axs[0], ("(a) reference and position", "(b) control signal",
                                  "(c) error")):
        ax.set_title(label)
    for ax in axs[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(title)
    fig.savefig(out, dpi=90, format="png")
