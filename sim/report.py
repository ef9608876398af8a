"""Write a co-simulation run's results: metrics.json, the plot, the CSV trace, a printed table.

Per axis metrics.json holds the tracking metrics and the fault the firmware latched
(``fault_code``, ``fault_names``, ``fault_detected_s``; with an injected fault also
``fault_injected_s`` and ``fault_latency_s``); the scenario's ``faults`` list describes what was
injected.
"""

from __future__ import annotations

import importlib
import io
import json
import threading
from pathlib import Path

from climbgen.codegen.output import OutputError, write_files

from .scenarios import Scenario
from .trace import Trace


def preload_plots() -> None:
    """Import :mod:`climbgen.sim.plots` (matplotlib, about half a second) in a background thread.

    Matplotlib is imported only when a plot is written.  A command that will write one passes
    this as the build cache's ``before_build``: the import then runs on the second core while the
    main thread only waits for the compiler (it imports nothing meanwhile, so the two cannot
    contend for a module), and the later ``from .plots import plot`` waits for it to finish."""
    threading.Thread(target=importlib.import_module, args=("climbgen.sim.plots",), daemon=True,
                     name="climbgen-preload-plots").start()


def read_metrics(path: Path) -> dict | None:
    """An existing metrics.json (None if there is none); OutputError if it is not ours.

    ``climbgen sim`` adds its scenarios to the metrics.json of --out; a file of that name that is
    not JSON with a "scenarios" table belongs to someone else and is never overwritten.
    """
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise OutputError(f"--out {path.parent}: {path.name} exists and is not a climbgen "
                          f"metrics file ({type(exc).__name__}); move it away or choose another "
                          "--out") from None
    if not isinstance(data, dict) or not isinstance(data.get("scenarios"), dict):
        raise OutputError(f"--out {path.parent}: {path.name} exists and is not a climbgen "
                          "metrics file (no \"scenarios\" table); move it away or choose "
                          "another --out")
    return data


def write(out: Path, scenario: Scenario, trace: Trace, metrics: dict, meta: dict,
          title_suffix: str = "") -> list[Path]:
    """Write <name>.png, <name>.csv, then metrics.json into ``out``; return the paths.

    Each file is replaced atomically (climbgen.codegen.output); metrics.json comes last, so that an
    interrupted run's metrics.json lists only scenarios whose plot and trace are written (its
    "writing" list names the scenario before them, so that a re-run knows them as its own).
    A <name>.png/.csv that metrics.json does not list is a user's file: OutputError, untouched.
    """
    m_path = out / "metrics.json"
    existing = read_metrics(m_path) or {"scenarios": {}}
    png = out / f"{scenario.name}.png"
    csv = out / f"{scenario.name}.csv"
    listed = existing.get("writing")
    writing = [n for n in listed if isinstance(n, str)] if isinstance(listed, list) else []
    ours = scenario.name in existing["scenarios"] or scenario.name in writing
    for p in (png, csv):
        if (p.exists() or p.is_symlink()) and not ours:
            raise OutputError(f"--out {out}: {p.name} exists and is not climbgen's (metrics.json "
                              f"does not list scenario {scenario.name!r}); move it away or "
                              "choose another --out")
    if scenario.name not in writing:
        # announced before the plot and trace: an interrupted run's files stay recognisable
        write_files({m_path: _metrics_text({**existing, "writing": sorted({*writing,
                                                                          scenario.name})})})
    writing = [n for n in writing if n != scenario.name]
    existing.pop("writing", None)
    if writing:
        existing["writing"] = writing
    existing["scenarios"][scenario.name] = {**meta, "axes": metrics}
    if len(existing["scenarios"]) == 1:
        existing.update({**meta, "axes": metrics, "scenario": scenario.name})
    from .plots import plot          # matplotlib only when plotting (see preload_plots)

    image = io.BytesIO()
    plot(trace, f"{scenario.name}: {scenario.description}"
         + ("" if meta.get("feedforward", True) else " (no feedforward)") + title_suffix, image)
    write_files({png: image.getvalue(), csv: trace.csv_text()})
    write_files({m_path: _metrics_text(existing)})
    return [m_path, png, csv]


def _metrics_text(data: dict) -> str:
    """metrics.json as written: sorted keys, two-space indent, final newline."""
    return json.dumps(data, indent=2, sort_keys=True) + "\n"


def table(name: str, metrics: dict, rad_per_count: dict[str, float]) -> str:
    """A short text table of one scenario's metrics (rad and counts) and its faults."""
    w = max([8, *(len(a) for a in metrics)])
    lines = [f"{name}:",
             f"  {'axis':{w}s} {'max|e| rad':>11s} {'(counts)':>9s} {'rms e':>9s} {'final e':>9s}"
             f" {'max|u|':>7s} {'u noise':>7s} {'sat %':>6s} {'overshoot':>10s} {'min pos':>9s}"
             f" {'fault':>15s} {'detected s':>10s} {'latency s':>9s}"]
    for axis, m in metrics.items():
        fault = "+".join(m.get("fault_names", [])) or "-"
        det = m.get("fault_detected_s")
        lat = m.get("fault_latency_s")
        lines.append(
            f"  {axis:{w}s} {m['max_abs_error_rad']:11.5f} "
            f"{m['max_abs_error_rad'] / rad_per_count[axis]:9.2f} {m['rms_error_rad']:9.5f} "
            f"{m['final_error_rad']:9.5f} {m['max_abs_u']:7.3f} "
            f"{m.get('u_noise_rms', 0.0):7.4f} "
            f"{100 * m['saturated_fraction']:6.2f} {m['overshoot_rad']:10.5f} "
            f"{m['min_position_rad']:9.5f} {fault:>15s} {_opt(det):>10s} {_opt(lat):>9s}")
    return "\n".join(lines)


def _opt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"
