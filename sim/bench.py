"""``make bench``: measured numbers, printed as a table and written to build/bench.json.

Every benchmark is a function returning {key: number}; they run in order and their results are
merged.  Nothing here asserts a target: it measures and prints.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

Bench = Callable[[], dict[str, float]]


def bench_generate(runs: int = 5) -> dict[str, float]:
    """Cold wall time of ``climbgen --pole -50 --out DIR`` (a new process each run)."""
    times = []
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "codegen.cli", "--pole", "-50", "--out",
                            str(Path(tmp) / "fw")], check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
    return {"generate_cold_s_min": min(times), "generate_cold_s_median": statistics.median(times)}


def bench_pil_cost() -> dict[str, float]:
    """Cycles (ATmega328P), instructions (Cortex-M3/M0+), flash and RAM of the generated code."""
    from sim.pil import cost

    return cost.bench()


BENCHES: list[tuple[str, Bench, str]] = [
    ("generate", bench_generate, "climbgen --pole -50 cold wall time (target < 2 s)"),
    ("pil_cost", bench_pil_cost, "cost on the target CPUs (sim/pil/cost.py; goals printed, "
     "not asserted)"),
]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("build/bench.json"))
    args = parser.parse_args(argv)
    results: dict[str, float] = {}
    for name, fn, what in BENCHES:
        got = fn()
        results.update(got)
        print(f"== {name}: {what}")
        for key, value in got.items():
            print(f"   {key:40s} {value:12.4g}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
