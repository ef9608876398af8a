"""Write a campaign's results: robust.json, robots.csv, histograms, replay files, a table.

``robust.json``: the campaign (scenario, samples, seed, spread, faults, design), and per axis
for each of max_abs_error_rad, final_error_rad (its magnitude), max_abs_u and saturated_fraction
the p50 / p95 / p99 / max / mean over the robots, the number of robots whose firmware latched a
fault (and per fault kind), and the worst robots (by max |error|) with their seed, parameters,
metrics and the scenario file in ``worst/`` that ``climbgen sim --scenario FILE`` replays.
Everything is written into a temporary directory first and moved into --out file by file.
"""

from __future__ import annotations

import csv
import json
import math
import tempfile
from pathlib import Path
from typing import Any, Callable, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from climbgen.codegen import output  # noqa: E402

from .robust import PERCENTILES, STAT_METRICS, Robot  # noqa: E402
from .scenarios import Scenario  # noqa: E402

FORMAT_VERSION = 1
UNITS = {"max_abs_error_rad": "rad", "final_error_rad": "rad", "max_abs_u": "PWM fraction",
         "saturated_fraction": "fraction of the run"}


def scenario_toml(sc: Scenario) -> str:
    """A scenario file (sim/scenarios.py format) that reproduces ``sc`` exactly."""
    def num(x: float) -> str:
        return repr(float(x))
    lines = [f'name = "{sc.name}"', f'description = {json.dumps(sc.description)}',
             f"duration_s = {num(sc.duration_s)}", f"feedforward = {str(sc.feedforward).lower()}",
             f'encoder = "{sc.encoder}"', "", "[plant]",
             f"disturbances = {str(sc.plant.disturbances).lower()}",
             f"inclination_deg = {num(sc.plant.inclination_deg)}",
             f"heading_deg = {num(sc.plant.heading_deg)}",
             f"payload_kg = {num(sc.plant.payload_kg)}"]
    axes: dict[str, list[str]] = {}
    for axis, key, value in sc.plant.axis_overrides:
        axes.setdefault(axis, []).append(f"{key} = {num(value)}")
    for axis, rows in axes.items():
        lines += ["", f"[plant.axes.{axis}]", *rows]
    for m in sc.moves:
        lines += ["", "[[moves]]", f"target_rad = {num(m.target_rad)}",
                  f"duration_s = {num(m.duration_s)}", f"dwell_s = {num(m.dwell_s)}"]
        if m.axis is not None:
            lines.append(f'axis = "{m.axis}"')
        if m.start_s is not None:
            lines.append(f"start_s = {num(m.start_s)}")
    for f in sc.faults:
        lines += ["", "[[faults]]", f'kind = "{f.kind}"', f'axis = "{f.axis}"',
                  f"at_s = {num(f.at_s)}"]
        for key in ("until_s", "clear_s"):
            if getattr(f, key) is not None:
                lines.append(f"{key} = {num(getattr(f, key))}")
        if f.kind in ("encoder_lost", "encoder_miswired"):
            lines.append(f'mode = "{f.mode}"')
        if f.kind == "encoder_lost" and f.mode == "jump":
            lines.append(f"jump_counts = {f.jump_counts}")
        if f.kind == "tracking":
            lines.append(f"torque_nm = {num(f.torque_nm)}")
    return "\n".join(lines) + "\n"


def _robot_metrics(m: dict[str, np.ndarray], i: int, a: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in m.items():
        x = v[i, a]
        out[k] = int(x) if k == "fault_code" else (None if math.isnan(float(x)) else float(x))
    return out


def document(meta: dict[str, Any], stats: dict[str, Any], m: dict[str, np.ndarray],
             robots: dict[int, Robot], names: Sequence[str],
             replay: Callable[[str], str]) -> dict[str, Any]:
    """The robust.json content; ``replay(file)`` is the command that replays a worst robot."""
    axes: dict[str, Any] = {}
    for a, name in enumerate(names):
        st = dict(stats[name])
        st["worst"] = [{"robot": i, "seed": list(robots[i].seed), "params": robots[i].params,
                        "metrics": _robot_metrics(m, i, a),
                        "scenario_file": f"worst/{robots[i].scenario.name}.toml",
                        "replay": replay(f"worst/{robots[i].scenario.name}.toml")}
                       for i in st["worst"]]
        axes[name] = st
    return {"format_version": FORMAT_VERSION, **meta, "percentiles": list(PERCENTILES),
            "axes": axes}


def histograms(m: dict[str, np.ndarray], names: Sequence[str], title: str,
               out: Path) -> list[Path]:
    """One PNG per campaign metric, every axis overlaid."""
    paths = []
    for key in STAT_METRICS:
        fig, ax = plt.subplots(figsize=(7, 4))
        for a, name in enumerate(names):
            v = m[key][:, a]
            if key == "final_error_rad":
                v = np.abs(v)
            ax.hist(v, bins=40, alpha=0.55, label=f"{name} (p99 {np.percentile(v, 99):.4g})")
        label = "|final error|" if key == "final_error_rad" else key
        ax.set_xlabel(f"{label} ({UNITS[key]})")
        ax.set_ylabel("robots")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=8)
        fig.tight_layout()
        p = out / f"hist_{key}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        paths.append(p)
    return paths


def write_csv(m: dict[str, np.ndarray], robots: Sequence[dict[str, float]],
              names: Sequence[str], path: Path) -> None:
    """robots.csv: one row per robot, its drawn parameters and every axis' metrics."""
    keys = list(m)
    pkeys = list(robots[0])
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["robot", *pkeys, *[f"{n}.{k}" for n in names for k in keys]])
        for i, p in enumerate(robots):
            w.writerow([i, *[repr(p[k]) for k in pkeys],
                        *[repr(float(m[k][i, a])) for a in range(len(names)) for k in keys]])


def write(out: Path, doc: dict[str, Any], m: dict[str, np.ndarray],
          params: Sequence[dict[str, float]], worst: dict[int, Robot],
          names: Sequence[str], title: str) -> list[Path]:
    """Write everything into ``out`` (created); return the paths written.

    Rendered into a private temporary directory, then written with
    climbgen.codegen.output.write_files (each file staged beside its target and renamed; a failure
    changes nothing in ``out``).
    """
    output.check_dir(out)
    with tempfile.TemporaryDirectory(prefix="climbgen-robust-") as name:
        tmp = Path(name)
        (tmp / "worst").mkdir()
        (tmp / "robust.json").write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n",
                                         encoding="utf-8")
        write_csv(m, params, names, tmp / "robots.csv")
        for r in worst.values():
            (tmp / "worst" / f"{r.scenario.name}.toml").write_text(scenario_toml(r.scenario),
                                                                   encoding="utf-8")
        histograms(m, names, title, tmp)
        files = {out / p.relative_to(tmp): p.read_bytes()
                 for p in sorted(tmp.rglob("*")) if p.is_file()}
    stale = _listed_replays(out / "robust.json") - set(files)
    output.write_files(files)
    for path in sorted(stale):            # an earlier campaign's worst robots, not this one's
        if path.is_file() and not path.is_symlink():
            path.unlink()
    return list(files)


def _listed_replays(path: Path) -> set[Path]:
    """The worst/*.toml files an earlier robust.json in the same directory lists (its own
    outputs: every "scenario_file" value under worst/), or none when there is no such file."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return set()
    found: set[Path] = set()

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                if (key == "scenario_file" and isinstance(value, str)
                        and value.startswith("worst/") and value.endswith(".toml")
                        and "/" not in value[len("worst/"):]):
                    found.add(path.parent / value)
                else:
                    walk(value)
        elif isinstance(node, list):
            for item in node:
                walk(item)

    walk(doc)
    return found


def table(doc: dict[str, Any]) -> str:
    """The short text table: per axis and metric p50 / p95 / p99 / max; trips; worst robot."""
    lines = [f"{doc['scenario']}: {doc['samples']} robots, seed {doc['seed']}, spread "
             + ", ".join(f"{k} {v}" for k, v in doc["spread"].items()),
             f"  {'axis':8s} {'metric':22s} {'p50':>10s} {'p95':>10s} {'p99':>10s} "
             f"{'max':>10s}"]
    for name, ax in doc["axes"].items():
        for key in STAT_METRICS:
            s = ax[key]
            label = "|final_error_rad|" if key == "final_error_rad" else key
            lines.append(f"  {name:8s} {label:22s} {s['p50']:10.5f} {s['p95']:10.5f} "
                         f"{s['p99']:10.5f} {s['max']:10.5f}")
        w = ax["worst"][0]
        kinds = ", ".join(f"{k} {n}" for k, n in ax["fault_trips_by_kind"].items()) or "none"
        lines.append(f"  {name:8s} fault trips {ax['fault_trips']} ({kinds}); worst robot "
                     f"{w['robot']} (max|e| {w['metrics']['max_abs_error_rad']:.5f} rad): "
                     f"{w['scenario_file']}")
    return "\n".join(lines)
