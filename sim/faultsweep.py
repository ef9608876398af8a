"""Monte-Carlo sweep of the plausibility check (``make faultsweep``, docs/faults.md).

Every run is the paper's case3 (three moves of pi/3 up, three down, vertical wall) with the
firmware designed for the nominal robot and a plant that differs: per axis A and B within
+-30 % of the design, break-away friction 0.03 ... 0.12 duty with Coulomb friction 50 ... 100 %
of it, a payload of 0 ... 1 kg.  Every second run also gets a fault on a random axis: the
encoder freezes or turns reversed, at a random moment 0.15 ... 0.5 s into a random move (while
the wheel moves; a frozen encoder of a wheel at rest cannot be told from a wheel at rest).

Counted per run: a false trip (any fault in a run without one, on the healthy axis, or before
the injection), the detection latency from the injection and the true wheel travel until then.
``climbgen faultsweep --runs 200 --out build/faultsweep`` writes faultsweep.json and prints
the latency distribution.
"""

from __future__ import annotations

import math
import random
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from climbgen.codegen import config

from . import cosim
from .scenarios import BUILTIN, Fault, PlantSetup

#: Ranges of the random plant (relative to the design for A and B).
MISMATCH = 0.3
STATIC_DUTY = (0.03, 0.12)
COULOMB_FRACTION = (0.5, 1.0)
PAYLOAD_KG = (0.0, 1.0)
#: case3: move i starts at 1.2 i s and lasts 0.8 s; faults start this far into a move.
MOVE_PERIOD_S = 1.2
FAULT_INTO_MOVE_S = (0.15, 0.5)


def draw(rng: random.Random, spec: config.RobotSpec, with_fault: bool) -> dict[str, Any]:
    """One run's random plant and fault."""
    over: list[tuple[str, str, float]] = []
    for ax in spec.axes:
        static = rng.uniform(*STATIC_DUTY)
        over += [(ax.name, "A", ax.A * rng.uniform(1 - MISMATCH, 1 + MISMATCH)),
                 (ax.name, "B", ax.B * rng.uniform(1 - MISMATCH, 1 + MISMATCH)),
                 (ax.name, "static_duty", static),
                 (ax.name, "coulomb_duty", static * rng.uniform(*COULOMB_FRACTION))]
    run: dict[str, Any] = {"plant": over, "payload_kg": rng.uniform(*PAYLOAD_KG), "fault": None}
    if with_fault:
        mode = rng.choice(["freeze", "reversed"])
        run["fault"] = {"mode": mode, "axis": rng.choice([a.name for a in spec.axes]),
                        "at_s": round(MOVE_PERIOD_S * rng.randrange(6)
                                      + rng.uniform(*FAULT_INTO_MOVE_S), 3)}
    return run


def simulate(run: dict[str, Any], spec: config.RobotSpec, work: Path) -> dict[str, Any]:
    """Co-simulate one drawn run; returns its outcome (times in s, travel in rad)."""
    f = run["fault"]
    faults: tuple[Fault, ...] = ()
    if f:
        kind = "encoder_lost" if f["mode"] == "freeze" else "encoder_miswired"
        faults = (Fault(kind, f["axis"], f["at_s"], mode=f["mode"]),)
    sc = replace(BUILTIN["case3"], name="sweep", faults=faults,
                 plant=PlantSetup(payload_kg=run["payload_kg"],
                                  axis_overrides=tuple(tuple(o) for o in run["plant"])))
    trace, _ = cosim.run(sc, spec, work)
    out: dict[str, Any] = {**run, "false_trip": False, "latency_s": None, "travel_rad": None,
                           "reaction": None}
    for name, a in trace.axes.items():
        codes = np.asarray(a.fault)
        first = int(np.argmax(codes != 0)) if codes.any() else None
        if f and name == f["axis"]:
            k0 = int(round(f["at_s"] / spec.ts_s))
            if first is not None and first < k0:
                out["false_trip"] = True
            elif first is not None:
                out["latency_s"] = round((first - k0) * spec.ts_s, 6)
                out["travel_rad"] = round(abs(a.angle_rad[first] - a.angle_rad[k0]), 6)
                out["reaction"] = int(a.reaction[first])
                out["code"] = int(codes[first])
        elif first is not None:
            out["false_trip"] = True
            out["false_axis"], out["false_s"] = name, round(first * spec.ts_s, 6)
    return out


def summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts and the latency / travel distribution of the detected faults."""
    faulty = [r for r in results if r["fault"]]
    lat = np.array([r["latency_s"] for r in faulty if r["latency_s"] is not None])
    trav = np.array([r["travel_rad"] for r in faulty if r["travel_rad"] is not None])

    def pct(x: np.ndarray) -> dict[str, float] | None:
        if not x.size:
            return None
        return {p: round(float(np.percentile(x, q)), 6)
                for p, q in (("min", 0), ("p50", 50), ("p90", 90), ("p99", 99), ("max", 100))}

    edges = [0, 0.005, 0.01, 0.02, 0.03, 0.05, 0.1, math.inf]
    hist = {f"{lo * 1e3:g}-{hi * 1e3:g} ms" if hi != math.inf else f">{lo * 1e3:g} ms":
            int(((lat >= lo) & (lat < hi)).sum()) for lo, hi in zip(edges, edges[1:])}
    return {
        "runs": len(results), "runs_with_fault": len(faulty),
        "false_trips": sum(r["false_trip"] for r in results),
        "detected": int(lat.size), "missed": len(faulty) - int(lat.size),
        "detected_within_50ms": int((lat <= 0.05).sum()),
        "travel_within_0.1rad": int((trav <= 0.1).sum()),
        "latency_s": pct(lat), "travel_rad": pct(trav), "latency_histogram": hist,
        "by_mode": {m: pct(np.array([r["latency_s"] for r in faulty
                                     if r["fault"]["mode"] == m and r["latency_s"] is not None]))
                    for m in ("freeze", "reversed")},
    }


def sweep(n: int, seed: int, work: Path, spec: config.RobotSpec | None = None,
          progress: bool = False) -> dict[str, Any]:
    """``n`` runs (every second with a fault) from ``seed``; returns summary and runs."""
    spec = config.paper_robot() if spec is None else spec
    rng = random.Random(seed)
    results = []
    for i in range(n):
        results.append(simulate(draw(rng, spec, with_fault=bool(i % 2)), spec, work))
        if progress and (i + 1) % 20 == 0:
            print(f"  {i + 1}/{n} runs", file=sys.stderr, flush=True)
    return {"seed": seed, "summary": summary(results), "runs": results}

