"""A bounded slice of the plausibility sweep (``make faultsweep`` runs 200; docs/faults.md):
case3 with a random plant (A, B within +-30 %, friction, payload), with and without a frozen or
reversed encoder: no false trip, every fault found within 50 ms and 0.1 rad of travel."""

from __future__ import annotations

from pathlib import Path

from climbgen.sim import faultsweep


def test_sweep_slice_has_no_false_trip_and_finds_every_fault(tmp_path: Path) -> None:
    result = faultsweep.sweep(6, seed=3, work=tmp_path)
    s = result["summary"]
    print(s)
    assert s["runs"] == 6 and s["runs_with_fault"] == 3
    assert s["false_trips"] == 0 and s["missed"] == 0
    assert s["detected_within_50ms"] == 3 and s["travel_within_0.1rad"] == 3
    for r in result["runs"]:
        if r["fault"]:
            assert r["code"] & 0x20 and r["reaction"] == 2      # PLAUSIBILITY, open-loop hold


def test_cli_rejects_a_bad_run_count(tmp_path: Path, capsys) -> None:
    from climbgen.cli import main

    assert main(["faultsweep", "--runs", "0", "--out", str(tmp_path / "o")]) == 2
    assert "--runs" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())
