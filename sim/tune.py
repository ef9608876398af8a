"""The pole tuner (``climbgen tune``): the fastest pole per axis that the robot can live with.

For a scenario, the quadruple pole p is swept per axis with co-simulation of the generated
firmware against the nonlinear plant.  A pole is *admissible* for an axis when, on that run,
max |u| <= max_u, u_noise_rms <= max_noise (sim/metrics.py), and the design's margins are above
the warning limits of climbgen.codegen.robustness (phase margin >= 30 deg, modulus margin >= 0.4,
stable for A x [0.7, 1.5]).  The tuner picks the fastest admissible pole (most negative p).

Sweep: every pole of COARSE_POLES that the sample time allows (|p| Ts <= 0.2) is given to all axes
at once (one firmware build and one run per pole); then REFINE_ROUNDS rounds that, per axis, try
``workers`` poles evenly inside the interval between the fastest admissible and the next faster
pole tried (rounded to 1 rad/s; every axis' k-th pole in the same firmware, so one build and
run per worker and round); the chosen poles are finally run together.  Runs go to a process pool
(one worker per CPU, at most MAX_WORKERS); with 2 CPUs that is 6 + 2 x 2 + 1 = 11 runs in 6
batches.
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

from climbgen.codegen import config, output, pipeline, robustness

from .scenarios import Scenario

COARSE_POLES = (-20.0, -30.0, -45.0, -60.0, -80.0, -110.0)
REFINE_ROUNDS = 2
MAX_WORKERS = 4


@dataclass(frozen=True)
class Limits:
    """What an admissible pole must keep: max |u| (PWM) and u_noise_rms (PWM)."""

    max_u: float = 0.9
    max_noise: float = 0.1


@dataclass(frozen=True)
class Point:
    """One axis on one run: its pole and what was measured and computed (rad, PWM, deg)."""

    axis: str
    pole: float
    max_abs_error_rad: float
    max_abs_u: float
    u_noise_rms: float
    u_noise_analytic: float
    phase_margin_deg: float
    modulus_margin: float
    robust_a: tuple[float, float]
    warnings: tuple[str, ...]

    def admissible(self, lim: Limits) -> bool:
        """Within the command and noise limits, and no margin warning."""
        return (self.max_abs_u <= lim.max_u and self.u_noise_rms <= lim.max_noise
                and not self.warnings)

    def why_not(self, lim: Limits) -> str:
        """Short reason a point is not admissible ('' if it is)."""
        out = []
        if self.max_abs_u > lim.max_u:
            out.append(f"|u| {self.max_abs_u:.3f} > {lim.max_u:g}")
        if self.u_noise_rms > lim.max_noise:
            out.append(f"noise {self.u_noise_rms:.3f} > {lim.max_noise:g}")
        if self.warnings:
            out.append("margins")
        return ", ".join(out)


def with_poles(spec: config.RobotSpec, poles: dict[str, float]) -> config.RobotSpec:
    """``spec`` with each axis' pole replaced (validated against Ts)."""
    axes = tuple(replace(ax, pole=config.check_pole(poles[ax.name], spec.ts_s,
                                                    f"axes.{ax.name}.pole", "climbgen tune"))
                 for ax in spec.axes)
    return replace(spec, axes=axes)


def run_once(spec: config.RobotSpec, scenario: Scenario, workdir: Path) -> list[Point]:
    """Design, build and co-simulate ``spec``; one Point per axis."""
    from . import cosim

    data = pipeline.build(replace(spec, feedforward=scenario.feedforward))
    _trace, metrics = cosim.run(scenario, spec, workdir, data=data)
    points = []
    for ax in spec.axes:
        a, m = data["axes"][ax.name], metrics[ax.name]
        points.append(Point(
            axis=ax.name, pole=ax.pole, max_abs_error_rad=m["max_abs_error_rad"],
            max_abs_u=m["max_abs_u"], u_noise_rms=m["u_noise_rms"],
            u_noise_analytic=a["u_noise"]["rms_hp_pwm"],
            phase_margin_deg=a["margins"]["phase_margin_deg"],
            modulus_margin=a["margins"]["modulus_margin"],
            robust_a=tuple(a["robust_A_factor"]), warnings=tuple(a["warnings"])))
    return points


def _pool_run(args: tuple[config.RobotSpec, Scenario, Path]) -> list[Point]:
    return run_once(*args)


@dataclass
class Result:
    """Every point run, the chosen pole per axis and the final run with those poles."""

    points: list[Point]
    chosen: dict[str, float | None]
    final: list[Point]
    runs: int


def coarse_poles(ts: float) -> list[float]:
    """The coarse sweep that Ts allows."""
    return [p for p in COARSE_POLES if abs(p) * ts <= config.MAX_POLE_TS + 1e-12]


def _workers(workers: int | None) -> int:
    return max(1, min(MAX_WORKERS, workers or os.cpu_count() or 1))


def max_runs(ts: float, workers: int | None = None) -> int:
    """Most co-simulation runs :func:`tune` makes: the coarse sweep, ``workers`` per refining
    round, the final run (a progress bar's total; refining often stops earlier)."""
    return len(coarse_poles(ts)) + REFINE_ROUNDS * _workers(workers) + 1


def tune(spec: config.RobotSpec, scenario: Scenario, lim: Limits, workdir: Path,
         workers: int | None = None,
         progress: Callable[[int], None] | None = None) -> Result:
    """Sweep, refine and verify (see the module docstring); ``progress(runs done)`` after
    each run."""
    names = [ax.name for ax in spec.axes]
    workers = _workers(workers)
    coarse = coarse_poles(spec.ts_s)
    done: list[tuple[dict[str, float], list[Point]]] = []
    points: list[Point] = []

    def run_batch(batch: list[dict[str, float]]) -> None:
        args = [(with_poles(spec, poles), scenario, workdir) for poles in batch]
        with ProcessPoolExecutor(max_workers=min(workers, len(args))) as pool:
            for poles, run in zip(batch, pool.map(_pool_run, args)):
                done.append((poles, run))
                if progress is not None:
                    progress(len(done))
                seen = {(pt.axis, pt.pole) for pt in points}
                points.extend(pt for pt in run if (pt.axis, pt.pole) not in seen)

    def best(axis: str) -> tuple[float | None, float | None]:
        """(fastest admissible pole, next faster pole tried) for ``axis``."""
        tried = sorted({pt.pole for pt in points if pt.axis == axis}, reverse=True)
        ok = {pt.pole for pt in points if pt.axis == axis and pt.admissible(lim)}
        good = None
        for p in tried:                       # slow to fast: stop at the first failure
            if p not in ok:
                return good, p
            good = p
        return good, None

    run_batch([dict.fromkeys(names, p) for p in coarse])
    for _ in range(REFINE_ROUNDS):
        # `workers` poles evenly inside each axis' (admissible, first inadmissible) interval,
        # all axes in the same runs: the interval shrinks by workers + 1 per round
        inner: dict[str, list[float]] = {}
        for n in names:
            good, bad = best(n)
            if good is not None and bad is not None:
                k = workers + 1
                cand = {float(round(good + (bad - good) * i / k)) for i in range(1, k)}
                if cand - {good, bad}:
                    inner[n] = sorted(cand - {good, bad}, reverse=True)
        if not inner:
            break
        width = max(len(v) for v in inner.values())
        run_batch([{n: inner[n][min(i, len(inner[n]) - 1)] if n in inner
                    else (best(n)[0] or coarse[0]) for n in names} for i in range(width)])

    chosen = {n: best(n)[0] for n in names}
    final_poles = {n: coarse[0] if p is None else p for n, p in chosen.items()}
    for poles, run in done:
        if poles == final_poles:
            final = run
            break
    else:
        run_batch([final_poles])
        final = done[-1][1]
    return Result(points=points, chosen=chosen, final=final, runs=len(done))


def table(res: Result, lim: Limits) -> str:
    """Markdown table of every point, sorted by axis and pole (slow to fast)."""
    rows = ["| axis | pole (rad/s) | max abs e (mrad) | max abs u | u noise (sim) | "
            "u noise (analytic) | phase margin (deg) | modulus margin | stable A x | "
            "admissible |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for pt in sorted(res.points, key=lambda q: (q.axis, -q.pole)):
        why = "yes" if pt.admissible(lim) else "no: " + pt.why_not(lim)
        rows.append(f"| {pt.axis} | {pt.pole:g} | {pt.max_abs_error_rad * 1e3:.3f} | "
                    f"{pt.max_abs_u:.3f} | {pt.u_noise_rms:.4f} | {pt.u_noise_analytic:.4f} | "
                    f"{pt.phase_margin_deg:.1f} | {pt.modulus_margin:.3f} | "
                    f"[{pt.robust_a[0]:.3g}, {pt.robust_a[1]:.3g}] | {why} |")
    return "\n".join(rows) + "\n"


def snippet(spec: config.RobotSpec, res: Result) -> str:
    """robot.toml lines with the chosen poles (paste into the [axes.<name>] tables)."""
    lines = ["# climbgen tune: the fastest admissible pole per axis (rad/s)"]
    for ax in spec.axes:
        p = res.chosen[ax.name]
        lines.append(f"[axes.{ax.name}]")
        if p is None:
            lines.append(f"# no admissible pole in the sweep; the slowest tried was "
                         f"{coarse_poles(spec.ts_s)[0]:g}")
        else:
            lines.append(f"pole = {p:.1f}")
    return "\n".join(lines) + "\n"


def pareto_png(res: Result, lim: Limits) -> bytes:
    """Pole vs max error vs u noise vs margin: one panel per axis, PNG bytes."""
    import io

    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    names = sorted({pt.axis for pt in res.points}, key=[pt.axis for pt in res.points].index)
    with matplotlib.rc_context():
        matplotlib.rcdefaults()
        fig = Figure(figsize=(5.5 * len(names), 4.8))
        FigureCanvasAgg(fig)
        fig.subplots_adjust(left=0.08, right=0.92, bottom=0.12, top=0.9, wspace=0.35)
        axs = fig.subplots(1, len(names), squeeze=False)[0]
        for a, name in zip(axs, names):
            pts = sorted((p for p in res.points if p.axis == name), key=lambda q: -q.pole)
            x = [p.u_noise_rms for p in pts]
            y = [p.max_abs_error_rad * 1e3 for p in pts]
            sc = a.scatter(x, y, c=[p.phase_margin_deg for p in pts], cmap="viridis",
                           s=[60 if p.admissible(lim) else 25 for p in pts],
                           marker="o", edgecolors="k")
            for p, xi, yi in zip(pts, x, y):
                a.annotate(f"{p.pole:g}" + ("" if p.max_abs_u <= lim.max_u else " (|u|)"),
                           (xi, yi), fontsize=7, xytext=(3, 3), textcoords="offset points")
            a.axvline(lim.max_noise, color="r", ls="--", lw=0.8, label="max noise")
            chosen = res.chosen.get(name)
            a.set_title(f"{name}: chosen pole {chosen:g}" if chosen is not None
                        else f"{name}: no admissible pole")
            a.set_xscale("log")
            a.set_yscale("log")
            a.xaxis.set_minor_formatter(NullFormatter())
            a.yaxis.set_minor_formatter(NullFormatter())
            a.set_xlabel("u noise RMS (PWM)")
            a.set_ylabel("max |error| (mrad)")
            a.legend(fontsize=8)
            a.grid(True, which="both", lw=0.3)
            fig.colorbar(sc, ax=a, label="phase margin (deg)")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=80, metadata={"Software": None})
    return buf.getvalue()


def result_json(spec: config.RobotSpec, scenario: Scenario, lim: Limits, res: Result
                ) -> dict[str, Any]:
    """tune.json: limits, sweep, every point, the chosen poles and the final run."""
    return {
        "scenario": scenario.name, "limits": vars(lim), "ts": spec.ts_s,
        "coarse_poles": coarse_poles(spec.ts_s), "refine_rounds": REFINE_ROUNDS,
        "runs": res.runs, "chosen": res.chosen,
        "margin_limits": {"phase_margin_deg": robustness.PM_LIMIT_DEG,
                          "modulus_margin": robustness.MM_LIMIT,
                          "robust_A_factor": list(robustness.A_RANGE_LIMIT)},
        "points": [_point_json(p, lim) for p in res.points],
        "final": [_point_json(p, lim) for p in res.final],
    }


def _point_json(p: Point, lim: Limits) -> dict[str, Any]:
    d = {k: v for k, v in vars(p).items()}
    d["robust_a"] = list(p.robust_a)
    d["warnings"] = list(p.warnings)
    d["admissible"] = p.admissible(lim)
    return d


def write(out: Path, spec: config.RobotSpec, scenario: Scenario, lim: Limits, res: Result
          ) -> list[Path]:
    """tune.json, tune.md (table and snippet), robot-poles.toml and pareto.png into ``out``.

    Written with climbgen.codegen.output.write_files: a failure leaves the previous files.
    """
    snip = snippet(spec, res)
    final = "\n".join(f"- {p.axis}: pole {p.pole:g}: max abs e {p.max_abs_error_rad * 1e3:.3f} "
                      f"mrad, max abs u {p.max_abs_u:.3f}, u noise {p.u_noise_rms:.4f}, phase "
                      f"margin {p.phase_margin_deg:.1f} deg"
                      + ("" if p.admissible(lim) else f" (NOT admissible: {p.why_not(lim)})")
                      for p in res.final)
    md = (f"# climbgen tune: scenario {scenario.name}\n\n"
          f"Limits: max |u| <= {lim.max_u:g}, u noise RMS <= {lim.max_noise:g} PWM, phase "
          f"margin >= {robustness.PM_LIMIT_DEG:g} deg, modulus margin >= "
          f"{robustness.MM_LIMIT:g}, stable for A x [{robustness.A_RANGE_LIMIT[0]:g}, "
          f"{robustness.A_RANGE_LIMIT[1]:g}].  {res.runs} co-simulation runs.\n\n"
          f"{table(res, lim)}\n"
          f"Final run with the chosen poles:\n\n{final}\n\n"
          f"robot.toml:\n\n```toml\n{snip}```\n\n![Pareto](pareto.png)\n")
    files: dict[str, str | bytes] = {
        "tune.json": json.dumps(result_json(spec, scenario, lim, res), indent=2,
                                sort_keys=True) + "\n",
        "tune.md": md, "robot-poles.toml": snip, "pareto.png": pareto_png(res, lim)}
    paths = [out / name for name in files]
    output.write_files(dict(zip(paths, files.values())))
    return paths


def fmt_chosen(res: Result) -> str:
    """One line: the chosen pole per axis."""
    return ", ".join(f"{n} {'none' if p is None else f'{p:g}'}" for n, p in res.chosen.items())

