"""Measure ``climbgen identify`` on a large log: wall time and peak memory (docs/identify.md).

    PYTHONPATH=. python tests/identify_bench.py [MB] [--log FILE]

writes (once; reused while it exists) a step log of about MB megabytes (default 100) of a
Table 1 wheel with noise and glitches (tests/identify_plant.py, the paper's 8-step protocol
repeated, 1 kHz), then runs ``python -m climbgen identify LOG --out robot.toml`` in a child
process and prints its wall time, its peak resident memory (getrusage of the child) and the
fitted A and B.  Not part of the test suite: generating 100 MB takes about a minute.
"""

from __future__ import annotations

import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import identify_plant as ip  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
S8 = [1.0, -2.0, 1.5, -0.5, -1.0, 1.0, -0.8, 0.4]


def make_log(path: Path, megabytes: float) -> None:
    """Append 8-step blocks (8 s each) until the file holds ``megabytes`` MB."""
    w = ip.Wheel(159, 11, 0.06, 0.06, torque_noise=0.003, glitch_prob=0.001)
    rows = ip.step_log(w, S8 * 50, 1.0, seed=11)       # 400 s, about 17 MB
    block = ip.to_csv(rows).split("\n", 1)[1]
    n, t_block = len(rows), len(rows) * 0.001
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("t,ref,pos,u\n")
        fh.write(block)
        k, written = 1, n
        while fh.tell() < megabytes * 1e6:
            # the same experiment again, later and from where the last one ended (in whole
            # counts; the wheel rests at the seam), until the file has its size
            dp = k * rows[-1][2]
            for j, (t_s, r, p, u) in enumerate(rows):
                fh.write(f"{t_s + k * t_block:.6f},{r + dp:.9g},{p + dp:.12g},{u:.9g}\n")
                if j % 8000 == 7999 and fh.tell() >= megabytes * 1e6:
                    written += j + 1
                    break
            else:
                written += n
            k += 1
    print(f"wrote {path}: {path.stat().st_size / 1e6:.0f} MB, {written} samples")


def main() -> None:
    args = sys.argv[1:]
    megabytes = float(args[0]) if args and not args[0].startswith("--") else 100.0
    log = Path(args[args.index("--log") + 1]) if "--log" in args else \
        ROOT / "build" / f"identify-bench-{megabytes:g}MB.csv"
    if not log.exists():
        log.parent.mkdir(parents=True, exist_ok=True)
        make_log(log, megabytes)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "climbgen", "identify", str(log),
                               "--out", str(Path(tmp) / "robot.toml")], cwd=ROOT,
                              capture_output=True, text=True)
        wall = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(proc.stderr, end="")
    print(proc.stdout, end="")
    print(f"identify of {log.stat().st_size / 1e6:.0f} MB: {wall:.1f} s wall, peak RSS "
          f"{peak_mb:.0f} MB, exit {proc.returncode}")
    sys.exit(proc.returncode)


if __name__ == "__main__":
    main()
