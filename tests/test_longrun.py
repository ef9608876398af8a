"""Long run, bounded slice (sim/longrun.py; ``make longrun`` runs the full hour).

The firmware runs every tick from position 0 to past 2^24 counts (more than 256 wraps of the
16-bit counters), the bulk against the integer reduced-model wheel in C, the recorded parts
against the nonlinear plant on the wall; a 30 s climb against the nonlinear plant is part of
it.  The same move profile at 0 and far away must give the same error trace within 1 count,
and no fault detector may trip anywhere.
"""

from __future__ import annotations

import pytest

from climbgen.codegen import config
from climbgen.sim import longrun

from claims import check, numbers, table_rows

pytestmark = pytest.mark.slow  # a long simulated run

GOAL = 2**24 + 2**20


@pytest.fixture(scope="module")
def result(tmp_path_factory: pytest.TempPathFactory) -> longrun.LongRun:
    return longrun.run(config.paper_robot(), tmp_path_factory.mktemp("longrun"), GOAL,
                       physical_s=30.0)


def test_position_passes_2_24_with_hundreds_of_wraps(result: longrun.LongRun) -> None:
    s = result.summary()
    print(s)
    for name, counts in result.final_counts.items():
        assert counts > GOAL > 2**24
        assert result.wraps[name] == counts // 65536 >= 256
        assert result.reference.start_counts[name] == 0
    assert result.transit_ticks > 19_000_000          # every one of them a firmware tick
    assert result.physical_ticks >= 30_000 + 2 * 2400 + 3000


def test_no_fault_anywhere(result: longrun.LongRun) -> None:
    assert result.faults == {"left": 0, "right": 0}
    assert result.reference.fault == result.far.fault == {"left": 0, "right": 0}
    for err in result.transit_max_error_counts.values():
        assert err < 10                                  # the toy wheel follows theta*


def test_same_error_trace_far_away(result: longrun.LongRun) -> None:
    ref, far = result.reference.error_counts, result.far.error_counts
    for name in ref:
        assert len(ref[name]) == len(far[name]) == 2400
        assert max(map(abs, ref[name])) < 3 and max(map(abs, far[name])) < 3
    diff = result.max_difference_counts()
    print("max |error far - error at 0| (counts):", diff)
    assert all(d <= 1.0 for d in diff.values()), diff



def test_docs_state_this_run(result: longrun.LongRun) -> None:
    """docs/faults.md's row of this test: position, wraps, errors and differences (counts),
    to the digits it states (the run is deterministic)."""
    (row,) = table_rows("docs/faults.md", "tests/test_longrun.py")
    _, _, position, wraps, errors, differences, faults, _ = row
    s = result.summary()
    at0, far = s["max_abs_error_counts_at_0"], s["max_abs_error_counts_far"]
    diff = s["max_difference_counts"]
    log2 = numbers(position)[-1]
    bad = check("docs/faults.md", "long-run slice: log2 position, wraps, errors, differences",
                [log2] + numbers(wraps) + numbers(errors) + numbers(differences),
                [max(s["final_log2_counts"].values()), max(s["counter16_wraps"].values()),
                 at0["left"], far["left"], at0["right"], far["right"], diff["left"],
                 diff["right"]])
    assert faults == "none" and not bad, "\n".join(bad)
