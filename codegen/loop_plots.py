"""Loop plots of the generated design (``climbgen --plots``): PNG bytes from the design data.

``render(data)`` returns ``{"plots/bode.png": bytes, ...}``: the Bode diagram of the loop gain
with the margins marked, the Nyquist curve with the modulus-margin circle, the pole-zero map in z
(float and quantized poles, target poles, unit circle) and the closed-loop step and ramp
responses of the quantized loop.  Everything is computed from design.json's own numbers (the
quantized realization and the float RST controller), so the plots show what the files say.

Deterministic bytes: matplotlib's object API with the Agg canvas (no pyplot, no global
backend), default rc parameters, fixed size and dpi, and no ``Software`` metadata; each PNG then
gets its banner chunk (:mod:`climbgen.codegen.png_banner`).  matplotlib is imported only here, only
when plots are asked for.
"""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np

from . import analysis, png_banner
from .discrete import DiscreteController, ZohPlant
from .fixedpoint import Realization
from .margins import Loop
from .noise import filter_response

NAMES = ("bode", "nyquist", "poles", "responses")
DPI = 80


def plot_files() -> list[str]:
    """The paths (relative to the output directory) that ``render`` writes."""
    return [f"plots/{n}.png" for n in NAMES]


def _loops(ax: dict[str, Any], ts: float) -> tuple[ZohPlant, Loop, Loop, list[float]]:
    plant = ZohPlant(num=tuple(ax["plant_zoh"]["num"]), den=tuple(ax["plant_zoh"]["den"]))
    qr, qs, qt = analysis.quantized_rst(Realization(**ax["quantized_realization"]))
    c = ax["discrete"]
    fr, fs, _ = analysis.float_rst(DiscreteController(ax["discretization"], c["t0"], c["m0"],
                                                      c["m1"], c["zc"], c["zo"]))
    return (plant, Loop(tuple(qr), tuple(qs), plant.num, plant.den, ts),
            Loop(tuple(fr), tuple(fs), plant.num, plant.den, ts), qt)


def _png(fig) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return png_banner.stamp(buf.getvalue())


def _bode(fig, data: dict[str, Any]) -> None:
    names = data["axis_order"]
    axs = fig.subplots(2, len(names), squeeze=False)
    for col, name in enumerate(names):
        ax = data["axes"][name]
        _, q, f, _ = _loops(ax, data["ts"])
        w = q.grid()
        m = ax["margins"]
        mag, ph = axs[0][col], axs[1][col]
        for lp, style, label in ((q, "b-", "quantized"), (f, "k--", "float")):
            lw = lp.gain(w)
            mag.semilogx(w, 20 * np.log10(np.abs(lw)), style, lw=1, label=label)
            phase = np.degrees(np.unwrap(np.angle(lw)))
            phase -= 360.0 * round((phase[0] + 180.0) / 360.0)   # the double integrator: -180
            ph.semilogx(w, phase, style, lw=1, label=label)
        mag.axhline(0, color="0.6", lw=0.8)
        ph.axhline(-180, color="0.6", lw=0.8)
        wc = m["crossover_rad_s"]
        mag.axvline(wc, color="g", lw=0.8)
        ph.axvline(wc, color="g", lw=0.8)
        ph.annotate(f"PM {m['phase_margin_deg']:.1f}°", (wc, -180 + m["phase_margin_deg"]),
                    color="g", fontsize=8)
        for gm, wp in zip(m["gain_margin_db"], m["phase_crossover_rad_s"]):
            if gm is not None:
                mag.plot([wp, wp], [0, -gm], "r-", lw=1.5)
                mag.annotate(f"GM {gm:+.1f} dB", (wp, -gm / 2), color="r", fontsize=8)
        mag.set_title(f"{name}: L(z) = S Bz / (R Az) at the plant input")
        mag.set_ylabel("|L| (dB)")
        ph.set_ylabel("arg L (deg)")
        ph.set_xlabel("ω (rad/s)")
        mag.legend(fontsize=8)
        mag.grid(True, which="both", lw=0.3)
        ph.grid(True, which="both", lw=0.3)


def _nyquist(fig, data: dict[str, Any]) -> None:
    names = data["axis_order"]
    axs = fig.subplots(1, len(names), squeeze=False)[0]
    t = np.linspace(0, 2 * math.pi, 361)
    for col, name in enumerate(names):
        ax = data["axes"][name]
        _, q, f, _ = _loops(ax, data["ts"])
        w = q.grid()
        a = axs[col]
        for lp, style, label in ((q, "b-", "quantized"), (f, "k--", "float")):
            lw = lp.gain(w)
            a.plot(lw.real, lw.imag, style, lw=1, label=label)
            a.plot(lw.real, -lw.imag, style, lw=0.5, alpha=0.5)
        mm = ax["margins"]["modulus_margin"]
        a.plot(-1 + mm * np.cos(t), mm * np.sin(t), "r:", lw=1,
               label=f"modulus margin {mm:.2f}")
        a.plot([-1], [0], "r+", ms=10)
        a.set_xlim(-3, 1)
        a.set_ylim(-2, 2)
        a.set_aspect("equal")
        a.set_title(f"{name}: Nyquist of L")
        a.set_xlabel("Re L")
        a.set_ylabel("Im L")
        a.legend(fontsize=8, loc="lower left")
        a.grid(True, lw=0.3)


def _poles(fig, data: dict[str, Any]) -> None:
    names = data["axis_order"]
    axs = fig.subplots(2, len(names), squeeze=False)
    t = np.linspace(0, 2 * math.pi, 361)
    for col, name in enumerate(names):
        ax = data["axes"][name]
        target = math.exp(ax["pole"] * data["ts"])
        fp = np.array(ax["closed_loop_poles_float"])
        qp = np.array(ax["closed_loop_poles"])
        for row, a in enumerate((axs[0][col], axs[1][col])):
            a.plot(np.cos(t), np.sin(t), color="0.5", lw=0.8)
            a.plot(fp[:, 0], fp[:, 1], "kx", ms=7, label="float")
            a.plot(qp[:, 0], qp[:, 1], "o", mfc="none", mec="b", ms=7, label="quantized")
            a.plot([target], [0], "r+", ms=12, label=f"target exp(p Ts) = {target:.4f}")
            a.grid(True, lw=0.3)
            if row == 0:
                a.set_xlim(-1.1, 1.1)
                a.set_ylim(-1.1, 1.1)
                a.set_aspect("equal")
                a.set_title(f"{name}: closed-loop poles in z")
                a.legend(fontsize=7, loc="lower left")
            else:
                span = max(0.02, 1.3 * float(np.max(np.abs(qp[:, 0] + 1j * qp[:, 1] - target)
                                                    [np.abs(qp[:, 0]) > 1e-3])))
                a.set_xlim(target - span, target + span)
                a.set_ylim(-span, span)
                a.set_aspect("equal")
                a.set_title("zoom on the target", fontsize=9)


def _responses(fig, data: dict[str, Any]) -> None:
    names = data["axis_order"]
    axs = fig.subplots(2, len(names), squeeze=False)
    ts = data["ts"]
    for col, name in enumerate(names):
        ax = data["axes"][name]
        plant, q, _, qt = _loops(ax, ts)
        kc = ax["counts_per_rev"] / (2 * math.pi)
        n = int(round(12.0 / abs(ax["pole"]) / ts))
        tt = np.arange(n) * ts
        num = analysis.polymul(qt, list(plant.num))
        den = analysis.char_poly(plant, list(q.r), list(q.s))
        step = filter_response(num, den, np.ones(n))
        ramp_r = tt * kc                                         # 1 rad/s, in counts
        ramp = filter_response(num, den, ramp_r)
        alpha = -1.0 / ax["pole"]
        ideal = 1 - (1 + tt / alpha) * np.exp(-tt / alpha)
        a, b = axs[0][col], axs[1][col]
        a.plot(tt, step, "b", lw=1.2, label="quantized loop")
        a.plot(tt, ideal, "k--", lw=0.8, label="1/(1 + αs)² (design)")
        a.set_title(f"{name}: closed-loop step, r → y (no feedforward)")
        a.set_ylabel("y / r")
        a.legend(fontsize=8)
        b.plot(tt, (ramp_r - ramp) / kc * 1e3, "b", lw=1.2, label="r − y")
        b.axhline(2 * alpha * 1e3, color="k", ls="--", lw=0.8, label="2α (design lag)")
        b.set_title("ramp of 1 rad/s: tracking error", fontsize=9)
        b.set_ylabel("error (mrad)")
        b.set_xlabel("t (s)")
        b.legend(fontsize=8)
        for x in (a, b):
            x.grid(True, lw=0.3)


def render(data: dict[str, Any]) -> dict[str, bytes]:
    """The four plots as {relative path: PNG bytes}."""
    import matplotlib
    from matplotlib.figure import Figure

    width = 5.5 * len(data["axis_order"])
    sizes = {"bode": (width, 6.5), "nyquist": (width, 5.0), "poles": (width, 9.0),
             "responses": (width, 6.5)}
    draw = {"bode": _bode, "nyquist": _nyquist, "poles": _poles, "responses": _responses}
    out = {}
    with matplotlib.rc_context():
        matplotlib.rcdefaults()
        for name in NAMES:
            fig = Figure(figsize=sizes[name])
            fig.subplots_adjust(left=0.08, right=0.98, bottom=0.08, top=0.95, wspace=0.28,
                                hspace=0.3)
            draw[name](fig, data)
            out[f"plots/{name}.png"] = _png(fig)
    return out
