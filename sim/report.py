"""Write a co-simulation run's results: metrics.json, the plot, the CSV trace, a printed table."""

from __future__ import annotations

import json
from pathlib import Path

from .plots import plot
from .scenarios import Scenario
from .trace import Trace

METRIC_KEYS = ("max_abs_error_rad", "rms_error_rad", "final_error_rad", "max_abs_u",
               "saturated_fraction", "overshoot_rad", "min_position_rad")


def write(out: Path, scenario: Scenario, trace: Trace, metrics: dict, meta: dict) -> list[Path]:
    """Write metrics.json, <name>.png and <name>.csv into ``out``; return the paths."""
    out.mkdir(parents=True, exist_ok=True)
    m_path = out / "metrics.json"
    existing = json.loads(m_path.read_text()) if m_path.exists() else {}
    if not isinstance(existing, dict) or "scenarios" not in existing:
        existing = {"scenarios": {}}
    existing["scenarios"][scenario.name] = {**meta, "axes": metrics}
    if len(existing["scenarios"]) == 1:
        existing.update({**meta, "axes": metrics, "scenario": scenario.name})
    tmp = m_path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(existing, indent=2, sort_keys=True) + "\n")
    tmp.replace(m_path)
    png = out / f"{scenario.name}.png"
    plot(trace, f"{scenario.name}: {scenario.description}"
         + ("" if meta.get("feedforward", True) else " (no feedforward)"), png)
    csv = out / f"{scenario.name}.csv"
    trace.write_csv(csv)
    return [m_path, png, csv]


def table(name: str, metrics: dict, rad_per_count: dict[str, float]) -> str:
    """A short text table of one scenario's metrics (rad and counts)."""
    lines = [f"{name}:",
             f"  {'axis':8s} {'max|e| rad':>11s} {'(counts)':>9s} {'rms e':>9s} {'final e':>9s}"
             f" {'max|u|':>7s} {'sat %':>6s} {'overshoot':>10s} {'min pos':>9s}"]
    for axis, m in metrics.items():
        lines.append(
            f"  {axis:8s} {m['max_abs_error_rad']:11.5f} "
            f"{m['max_abs_error_rad'] / rad_per_count[axis]:9.2f} {m['rms_error_rad']:9.5f} "
            f"{m['final_error_rad']:9.5f} {m['max_abs_u']:7.3f} "
            f"{100 * m['saturated_fraction']:6.2f} {m['overshoot_rad']:10.5f} "
            f"{m['min_position_rad']:9.5f}")
    return "\n".join(lines)
