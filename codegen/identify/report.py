"""Identification results as text: the printed table, the robot.toml axis table, the plot.

Everything here returns strings or bytes; :mod:`.command` writes them.
"""

from __future__ import annotations

import io
import math
import re
import tomllib
from dataclasses import asdict
from typing import Any

import numpy as np

from .fit import FitResult, StepData
from .friction import RampResult
from .logs import Log


def _pm(value: float, digits: int = 4) -> str:
    return f"+- {value:.{digits}g}" if math.isfinite(value) else "+- inf"


def table(fit: FitResult | None, ramp: RampResult | None, *, axis: str, kp: float,
          counts_per_rev: int, n_logs: int, static_given: float | None) -> str:
    """The short result table printed by ``climbgen identify``."""
    rows: list[tuple[str, str, str, str]] = []
    if ramp is not None:
        src = ramp.source
        rows += [("static friction fwd", f"{ramp.f_pos:.4f}", f"(ramp; first count at "
                  f"{ramp.raw_pos:.4f})", "PWM"),
                 ("static friction back", f"{ramp.f_neg:.4f}", f"(ramp; first count at "
                  f"{ramp.raw_neg:.4f})", "PWM"),
                 ("static friction mean", f"{ramp.mean:.4f}", f"({src})", "PWM")]
    elif static_given is not None:
        rows.append(("static friction", f"{static_given:.4f}", "(--static-friction)", "PWM"))
    head = f"climbgen identify: axis {axis}"
    if fit is not None:
        used = f" of {fit.used[1]}" if fit.used is not None else ""
        head += (f", {n_logs} step log{'s' if n_logs != 1 else ''} ({fit.n}{used} samples, "
                 f"{fit.steps} steps), kp {kp:g} PWM/count, {counts_per_rev} counts/rev")
        p = fit.plant
        rows = [("A", f"{p.A:.5g}", _pm(fit.ci["A"]), "rad/s^2 per PWM"),
                ("B", f"{p.B:.5g}", _pm(fit.ci["B"]), "1/s")] + rows
        if fit.kinetic == "fitted":
            rows += [("static friction fwd", f"{p.fs_pos:.4f}", _pm(fit.ci["f_pos"], 2),
                      "PWM (fitted, also in motion)"),
                     ("static friction back", f"{p.fs_neg:.4f}", _pm(fit.ci["f_neg"], 2),
                      "PWM (fitted, also in motion)"),
                     ("static friction mean", f"{0.5 * (p.fs_pos + p.fs_neg):.4f}", "",
                      "PWM")]
        elif fit.kinetic == "kinetic":
            rows += [("moving friction fwd", f"{p.fc_pos:.4f}", _pm(fit.ci["fc_pos"], 2),
                      "PWM (fitted)"),
                     ("moving friction back", f"{p.fc_neg:.4f}", _pm(fit.ci["fc_neg"], 2),
                      "PWM (fitted)")]
        else:
            rows.append(("moving friction", "= static", "(static friction used in motion)", ""))
    lines = [head, f"  {'parameter':<22}{'estimate':>10}  {'95 % CI / source':<30}unit"]
    lines += [f"  {n:<22}{v:>10}  {c:<30}{u}".rstrip() for n, v, c, u in rows]
    if fit is not None:
        lines.append(f"  fit: RMS residual {fit.rms_counts:.3g} counts ({fit.rms_rad * 1e3:.3g} "
                     f"mrad), R^2 {fit.r2:.6f}, NRMSE {fit.nrmse:.2%}, {fit.nfev} log simulations")
    return "\n".join(lines)


def as_json(fit: FitResult | None, ramp: RampResult | None, *, axis: str, kp: float,
            counts_per_rev: int, written: list[str]) -> dict[str, Any]:
    """The estimates of ``climbgen identify --json``: A (rad/s^2 per PWM), B (1/s), friction
    (PWM fraction), their 95 % half-widths (``ci``) and the fit quality."""
    out: dict[str, Any] = {"axis": axis, "kp": kp, "counts_per_rev": counts_per_rev,
                           "written": written}
    if ramp is not None:
        out["ramp"] = {"source": ramp.source, "static_friction_fwd": ramp.f_pos,
                       "static_friction_back": ramp.f_neg, "first_count_fwd": ramp.raw_pos,
                       "first_count_back": ramp.raw_neg}
    if fit is not None:
        finite = {k: (v if math.isfinite(v) else None) for k, v in fit.ci.items()}
        out["fit"] = {**asdict(fit.plant), "ci": finite,
                      "friction_source": fit.friction_source, "kinetic": fit.kinetic,
                      "rms_counts": fit.rms_counts, "r2": fit.r2, "nrmse": fit.nrmse,
                      "samples": fit.n, "steps": fit.steps}
    return out


def min_duty(fit: FitResult, ramp: RampResult | None, static_given: float | None) -> float:
    """The axis' ``min_duty`` written by ``--out``: the static friction, PWM fraction, mean of
    both directions (the ramp's, the given one, or the fitted one), 4 decimals."""
    if ramp is not None:
        f = ramp.mean
    elif static_given is not None:
        f = static_given
    else:
        f = 0.5 * (fit.plant.fs_pos + fit.plant.fs_neg)
    return round(min(max(f, 0.0), 0.5), 4)


def comment(fit: FitResult, ramp: RampResult | None, static_given: float | None,
            sources: list[str]) -> str:
    """One TOML comment line recording where the numbers came from."""
    if ramp is not None:
        fr = f"static friction +{ramp.f_pos:.4f}/-{ramp.f_neg:.4f} PWM ({ramp.source})"
    elif static_given is not None:
        fr = f"static friction {static_given:.4f} PWM (given)"
    else:
        fr = f"static friction +{fit.plant.fs_pos:.4f}/-{fit.plant.fs_neg:.4f} PWM (fitted)"
    wide = "; WIDE INTERVALS (see identify's warnings)" if fit.warnings else ""
    return (f"# climbgen identify: A = {fit.plant.A:.6g} +- {fit.ci['A']:.2g}, "
            f"B = {fit.plant.B:.6g} +- "
            f"{fit.ci['B']:.2g} (95 %), {fr} (min_duty), from {', '.join(sources)}; RMS "
            f"residual {fit.rms_counts:.3g} counts{wide}")


_HEADER = re.compile(r"^\s*\[\s*([^\[\]]+?)\s*\]\s*(#.*)?$")
_ANY_HEADER = re.compile(r"^\s*\[")
_KEY = re.compile(r"^(\s*)([A-Za-z0-9_-]+|\"[^\"]*\"|'[^']*')(\s*=\s*)(.*)$")
NOTE_PREFIX = "# climbgen identify:"


def _is_axis_header(line: str, axis: str) -> bool:
    m = _HEADER.match(line)
    if not m:
        return False
    parts = [p.strip().strip('"').strip("'") for p in m.group(1).split(".")]
    return parts == ["axes", axis]


def _split_comment(value: str) -> tuple[str, str]:
    """(value, trailing ``# comment`` with the spaces before it) of a TOML value text."""
    quote = ""
    for i, ch in enumerate(value):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            j = i
            while j > 0 and value[j - 1] in " \t":
                j -= 1
            return value[:j], value[j:]
    return value.rstrip(), ""


def toml_with_axis(existing: str | None, axis: str, values: dict[str, float | int],
                   note: str) -> str:
    """``existing`` robot.toml text with ``[axes.<axis>]`` holding ``values`` (added or updated).

    A careful line-based update that keeps the user's file as it was, byte for byte, outside
    the lines it must change: other tables, keys, comments, blank lines, key order, line
    endings (LF or CRLF) and a UTF-8 byte-order mark.  Inside the axis table a given key keeps
    its line, indentation and trailing comment and only its value changes; keys the table does
    not have yet are added after its last key; a previous ``# climbgen identify:`` line is
    replaced by ``note`` in place (else ``note`` goes right below the header).  A missing table is appended.  The caller validates the result
    (:func:`check_toml`: a layout this cannot update, such as an inline ``axes = {...}``
    table, fails there and the file is left alone).
    """
    def fmt(v: float | int) -> str:
        return str(v) if isinstance(v, int) else f"{v:.6g}"

    new_lines = [f"{k} = {fmt(v)}" for k, v in values.items()]
    if existing is None or not existing.strip():
        return "\n".join([f"[axes.{axis}]", note, *new_lines]) + "\n"
    bom = "\ufeff" if existing.startswith("\ufeff") else ""
    body = existing[len(bom):]
    nl = "\r\n" if "\r\n" in body else "\n"
    lines = body.splitlines()
    start = next((i for i, ln in enumerate(lines) if _is_axis_header(ln, axis)), None)
    if start is None:
        text = body.rstrip("\r\n")
        return bom + text + nl + nl + nl.join([f"[axes.{axis}]", note, *new_lines]) + nl
    end = next((i for i in range(start + 1, len(lines)) if _ANY_HEADER.match(lines[i])),
               len(lines))
    section = lines[start + 1:end]
    todo = dict(zip(values, new_lines))
    last_key = -1
    notes = [i for i, ln in enumerate(section) if ln.lstrip().startswith(NOTE_PREFIX)]
    for i, ln in enumerate(section):
        m = _KEY.match(ln)
        if not m or ln.lstrip().startswith("#"):
            continue
        last_key = i
        key = m.group(2).strip("\"'")
        if key in todo:
            _, comment = _split_comment(m.group(4))
            section[i] = f"{m.group(1)}{key if m.group(2) == key else m.group(2)}" \
                f"{m.group(3)}{fmt(values[key])}{comment}"
            del todo[key]
    section[last_key + 1:last_key + 1] = list(todo.values())
    if notes:
        section[notes[0]] = note
        for i in reversed(notes[1:]):
            del section[i]
    else:
        section.insert(0, note)
    out = lines[:start + 1] + section + lines[end:]
    tail = nl if body.endswith(("\n", "\r")) else ""
    return bom + nl.join(out) + tail


def check_toml(text: str, axis: str, values: dict[str, float | int]) -> None:
    """Raise ValueError unless ``text`` parses and holds ``values`` in ``[axes.<axis>]``."""
    data = tomllib.loads(text)
    table = data.get("axes", {}).get(axis, {})
    for key, v in values.items():
        got = table.get(key)
        want = float(f"{v:.6g}") if isinstance(v, float) else v
        if got is None or (got != want and not math.isclose(float(got), want, rel_tol=1e-9)):
            raise ValueError(f"axes.{axis}.{key} reads back as {got!r}, not {want!r}")


def plot(fit: FitResult | None, data: list[StepData], ramp: RampResult | None,
         ramp_log: Log | None, ramp_counts: np.ndarray | None, counts_per_rev: int,
         fmt: str) -> bytes:
    """Measured vs fitted response (and the ramp log's breakaways) as an image file's bytes."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    per_rad = counts_per_rev / (2.0 * math.pi)
    if fit is not None and fit.fitted:
        data = fit.fitted  # a long log: the windows that were fitted
    n_rows = (2 * len(data) if fit is not None else 0) + (1 if ramp is not None else 0)
    fig = Figure(figsize=(9.0, 2.6 * n_rows + 0.6), layout="constrained")
    axes = fig.subplots(n_rows, 1, squeeze=False)[:, 0]
    row = 0
    if fit is not None:
        for d, sim in zip(data, fit.sims):
            ax, axr = axes[row], axes[row + 1]
            row += 2
            ax.plot(d.log.t, d.log.ref, color="0.6", lw=0.8, ls="--", label="ref")
            ax.plot(d.log.t, d.pos_c / per_rad, lw=1.2, label="measured")
            ax.plot(d.log.t, sim / per_rad, lw=1.0, label="reduced model")
            ax.set_ylabel("position [rad]")
            ax.set_title(f"{d.log.source}: A = {fit.plant.A:.4g}, B = {fit.plant.B:.4g}, "
                         f"RMS residual {fit.rms_counts:.2g} counts", fontsize=9)
            ax.legend(loc="best", fontsize=8)
            axr.plot(d.log.t, sim - d.pos_c, lw=0.8, color="C3")
            axr.set_ylabel("model - measured\n[counts]")
            axr.set_xlabel("t [s]")
    if ramp is not None and ramp_log is not None and ramp_counts is not None:
        ax = axes[row]
        ax.plot(ramp_log.t, ramp_log.u, color="C0", lw=1.0)
        ax.set_ylabel("u [PWM]", color="C0")
        ax2 = ax.twinx()
        ax2.plot(ramp_log.t, ramp_counts, color="C1", lw=1.0)
        ax2.set_ylabel("pos [counts]", color="C1")
        for i, f in ((ramp.i_pos, ramp.f_pos), (ramp.i_neg, -ramp.f_neg)):
            ax.axvline(ramp_log.t[i], color="0.5", lw=0.8, ls=":")
            ax.axhline(f, color="C3", lw=0.8, ls="--")
        ax.set_title(f"{ramp.source}: static friction +{ramp.f_pos:.4f} / -{ramp.f_neg:.4f} PWM",
                     fontsize=9)
        ax.set_xlabel("t [s]")
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=110)
    return buf.getvalue()
