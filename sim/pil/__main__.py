"""``python -m sim.pil --tree DIR [--work DIR] [--targets host,m3,m0plus,avr]`` (``make pil``).

Runs every unit under test of the generated tree DIR on every target back to back with the
bit-exact model and prints one line per (unit, target).  Exit status 0 only if every output of
every target matched; a missing toolchain is a failure unless --allow-missing.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from .run import DEFAULT_SEED, back_to_back, table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.pil", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tree", type=Path, required=True, help="generated firmware directory")
    parser.add_argument("--work", type=Path, default=None,
                        help="build directory (default: a temporary one)")
    parser.add_argument("--targets", default="", help="comma-separated subset of "
                        "host,m3,m0plus,avr (default: all)")
    parser.add_argument("--units", default="", help="comma-separated subset of the units")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED,
                        help="seed of the random sequences")
    parser.add_argument("--allow-missing", action="store_true",
                        help="a missing toolchain skips that target instead of failing")
    args = parser.parse_args(argv)
    names = [n for n in args.targets.split(",") if n]
    unit_names = [n for n in args.units.split(",") if n]
    with tempfile.TemporaryDirectory(prefix="pil-") as tmp:
        work = args.work or Path(tmp)
        results = back_to_back(args.tree, work, names or None, args.seed, unit_names or None)
    print(table(results))
    bad = [r for r in results if not r.ok and not (r.skipped and args.allow_missing)]
    if bad:
        print(f"PIL: {len(bad)} of {len(results)} runs FAILED", file=sys.stderr)
        return 1
    print(f"PIL: all {len(results)} runs bit-identical with their reference (the model; for "
          "the tick the host build, checked against the encoder, controller and L298N models)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
