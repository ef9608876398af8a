"""Processor-in-the-loop: the generated C on host, Cortex-M3, Cortex-M0+ (QEMU) and ATmega328P
(simavr), back to back with the bit-exact model; the vector format; the cost measurement, the
flash and RAM sizes and ``climbgen --measure``."""

from __future__ import annotations

import hashlib
import re
import shutil
from pathlib import Path
from typing import Any, Iterator

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fwbuild
from conftest import ROOT, need_target, need_tool, run_cli, write_tree
from climbgen.codegen import output, render
from climbgen.codegen.jinja_cache import cache_root
from climbgen.codegen.models.gpi import wrapdiff32
from climbgen.sim import bench_sizes
from climbgen.sim.pil import compare, cost, run, targets, tick, uut, vectors
from climbgen.sim.pil.vectors import Case, Event, Step

pytestmark = [pytest.mark.toolchain, pytest.mark.slow]  # QEMU and simavr

SEED = run.DEFAULT_SEED
I32 = st.integers(-(2**31), 2**31 - 1)


@pytest.fixture(scope="session")
def unit(paper_tree: Path) -> uut.ControllerUut:
    found = {u.name: u for u in run.units(run.load_design(paper_tree), paper_tree)}
    assert "controller" in found
    assert ("tick" in found) == (paper_tree / "trajectory.c").is_file()
    return found["controller"]  # type: ignore[return-value]


@pytest.fixture(scope="session")
def full_cases(unit: uut.ControllerUut) -> list[Case]:
    return unit.cases(SEED)


@pytest.fixture(scope="session")
def expected_full(unit: uut.ControllerUut, full_cases: list[Case]) -> vectors.Expected:
    return vectors.expected(full_cases, unit.model)


# --------------------------------------------------------------------------- vector format
@st.composite
def case_lists(draw: st.DrawFn) -> tuple[int, list[Case]]:
    nin = draw(st.integers(1, 5))
    step = st.tuples(*[I32] * nin).map(Step)
    event = st.builds(Event, st.integers(0, 255), st.lists(I32, max_size=4).map(tuple))
    runs = st.tuples(step, st.integers(1, 4)).map(lambda sr: [sr[0]] * sr[1])
    items = st.lists(st.one_of(runs, event.map(lambda e: [e])), max_size=12)
    cases = draw(st.lists(items.map(lambda xs: Case("c", "p", [i for x in xs for i in x])),
                          min_size=1, max_size=4))
    return nin, cases


@settings(max_examples=200, deadline=None)
@given(case_lists())
def test_bytecode_round_trips(nc: tuple[int, list[Case]]) -> None:
    nin, cases = nc
    data = vectors.encode(cases, nin)
    assert vectors.decode(data, nin) == [c.items for c in cases]


def test_bytecode_is_compact_for_idle_and_constant_speed() -> None:
    idle = Case("idle", "", [Event(0, (5,))] + [Step((80, 5))] * 5000)
    ramp = Case("ramp", "", [Step((16 * k, k)) for k in range(-2000, 2000, 7)])
    assert len(vectors.encode([idle], 2)) < 20
    assert len(vectors.encode([ramp], 2)) < 30


def test_full_vector_covers_the_edge_cases(unit: uut.ControllerUut, full_cases: list[Case],
                                           expected_full: vectors.Expected) -> None:
    assert all(isinstance(c.items[0], Event) and c.items[0].kind == uut.EV_INIT
               for c in full_cases), "every case must start from a full reset"
    plans = unit.plans()
    steps = [(it.inputs, c.name) for c in full_cases for it in c.items if isinstance(it, Step)]
    outs = [ln.split() for ln in expected_full.lines if ln[:1] not in "CEH"]
    assert len(outs) == len(steps) == vectors.total_steps(full_cases) > 10_000
    for i, p in enumerate(plans):
        refs = [s[0][2 * i] for s in steps]
        poss = [s[0][2 * i + 1] for s in steps]
        us = [int(o[4 * i], 16) for o in outs]
        assert 16384 in us and -16384 in us                                  # saturation
        dys = [wrapdiff32(b, a) for a, b in zip(poss, poss[1:])]
        assert any(abs(b - a) > 2**31 and abs(d) <= p.dy_max for a, b, d in
                   zip(poss, poss[1:], dys))                                 # position wraps
        assert {p.dy_max, -p.dy_max} <= set(dys)                             # maximum speed
        assert any(abs(d) > p.dy_max for d in dys)                           # beyond the clamp
        errs = [wrapdiff32(r, (q << 4) & 0xFFFFFFFF) for r, q in zip(refs, poss)]
        assert {p.e_max, -p.e_max} <= set(errs)                              # maximum error
        assert any(abs(e) > p.e_max for e in errs)
        ref_wraps = [(a, b) for a, b in zip(poss, poss[1:]) if abs(a) < 2**30 and
                     ((a << 4) < 2**31) != ((b << 4) < 2**31) and abs(b - a) < 100]
        assert ref_wraps                                                     # pos * 16 wraps
    idle = next(c for c in full_cases if c.name == "long_idle")
    assert idle.steps >= 5000
    names = {c.name for c in full_cases}
    assert {"cosim_step_wrap_up", "random_walk", "random_raw", "bumpless_reset"} <= names


def test_random_sequences_are_seeded(unit: uut.ControllerUut) -> None:
    enc = lambda seed: vectors.encode(unit.cases(seed), len(unit.inputs))  # noqa: E731
    assert enc(7) == enc(7)
    assert enc(7) != enc(8)


def test_cosim_case_replays_the_closed_loop(unit: uut.ControllerUut,
                                            full_cases: list[Case]) -> None:
    """The co-simulation case is a real closed loop: the wheel reaches the reference."""
    case = next(c for c in full_cases if c.name == "cosim_step_wrap_up")
    last = case.items[-1]
    assert isinstance(last, Step)
    for i in range(len(unit.axes)):
        ref, pos = last.inputs[2 * i], last.inputs[2 * i + 1]
        assert abs(wrapdiff32(ref, (pos << 4) & 0xFFFFFFFF)) <= 16 * 3


# --------------------------------------------------------------------------- comparison
def _host_text(unit: uut.ControllerUut, tree: Path, work: Path, cases: list[Case]) -> str:
    t = need_target("host")
    data = vectors.encode(cases, len(unit.inputs))
    prog = targets.build(t, unit.sources(tree), tree, unit.driver(),
                         vectors.c_source(data, run.vector_label(unit, 0, len(cases))), work)
    res = targets.run(prog, work)
    assert res.status == 0, res.stderr
    return res.text


def test_compare_names_the_first_difference(unit: uut.ControllerUut, paper_tree: Path,
                                            tmp_path: Path, full_cases: list[Case],
                                            expected_full: vectors.Expected) -> None:
    text = _host_text(unit, paper_tree, tmp_path, full_cases)
    assert compare.compare(expected_full, text, full_cases, unit.outputs).ok
    assert re.search(r"^R [0-9a-f]{8}$", text, re.M), "idle runs are run-length coded"
    lines = text.splitlines()
    k = next(i for i, ln in enumerate(lines) if ln[:1] not in "CEHRZ" and i > 500
             and ln.split()[2] != ".")
    fields = lines[k].split()
    fields[2] = vectors.num(int(fields[2], 16) ^ 1)
    bad = "\n".join(lines[:k] + [" ".join(fields)] + lines[k + 1:]) + "\n"
    v = compare.compare(expected_full, bad, full_cases, unit.outputs)
    assert not v.ok and "acc2_left" in v.message and "step" in v.message
    v = compare.compare(expected_full, "\n".join(lines[:-3]) + "\n", full_cases, unit.outputs)
    assert not v.ok and "ends after" in v.message


def test_a_changed_coefficient_is_caught(unit: uut.ControllerUut, paper_data: dict,
                                         tmp_path: Path, full_cases: list[Case],
                                         expected_full: vectors.Expected) -> None:
    """The PIL detects a one-LSB change of one coefficient in the generated C."""
    tree = write_tree(render.render(paper_data), tmp_path / "fw")
    cfg = tree / "climbgen_config.h"
    text, n = re.subn(r"(#define CLIMBGEN_RIGHT_T0 \(?)(-?\d+)",
                      lambda m: m.group(1) + str(int(m.group(2)) + 1), cfg.read_text())
    assert n == 1
    cfg.write_text(text)
    out = _host_text(unit, tree, tmp_path / "work", full_cases)
    v = compare.compare(expected_full, out, full_cases, unit.outputs)
    assert not v.ok and "_right" in v.message, v.message


def test_a_broken_vector_stops_the_target(unit: uut.ControllerUut, paper_tree: Path,
                                          tmp_path: Path) -> None:
    t = need_target("host")
    data = vectors.encode(unit.cost_cases()[:1], len(unit.inputs))[:-40]
    prog = targets.build(t, unit.sources(paper_tree), paper_tree, unit.driver(),
                         vectors.c_source(data, "truncated"), tmp_path)
    res = targets.run(prog, tmp_path)
    assert res.status == 2 and res.text.splitlines()[-1].startswith("! ")


def test_the_simavr_runner_is_built_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every AVR run of every work directory shares one runner in the climbgen cache; with an
    unusable cache it is built in the work directory."""
    need_target("avr")
    exe = targets.simavr_runner(tmp_path / "a")
    assert exe == targets.simavr_runner(tmp_path / "b") and exe.is_file()
    assert exe.parent == cache_root() / "simavr" and not (tmp_path / "a").exists()
    blocker = tmp_path / "not a directory"
    blocker.write_text("")
    monkeypatch.setenv("CLIMBGEN_CACHE_DIR", str(blocker))
    assert targets.simavr_runner(tmp_path / "c") == tmp_path / "c" / "pil_simavr"
    assert (tmp_path / "c" / "pil_simavr").is_file()


# --------------------------------------------------------------------------- three builds
@pytest.mark.parametrize("target", ["host", "m3", "m0plus", "avr"])
def test_target_matches_the_model_bit_for_bit(unit: uut.ControllerUut, paper_tree: Path,
                                              tmp_path: Path, full_cases: list[Case],
                                              expected_full: vectors.Expected,
                                              target: str) -> None:
    t = need_target(target)
    out = run.run_unit(unit, t, paper_tree, tmp_path, full_cases)
    assert out.ok, out.message
    assert out.lines == len(expected_full.lines)
    assert out.hashes == [f"{expected_full.hash:08x}"]
    assert out.state_bytes == 12 * len(unit.axes)


def test_make_pil_entry_point(paper_tree: Path, tmp_path: Path) -> None:
    need_target("host")
    status, out, err = fwbuild.climbgen("pil", "--tree", str(paper_tree), "--work",
                                        str(tmp_path), "--targets", "host")
    assert status == 0, err
    assert re.search(r"controller\s+host\s+ok", out)
    make = (ROOT / "Makefile").read_text()
    assert re.search(r"^pil: setup\n(\t.*\n)*\t\$\(VENV\)/bin/climbgen pil ", make, re.M)


# --------------------------------------------------------------------------- cost
def _tree_digest(tree: Path) -> str:
    """SHA-256 of every file of a generated tree (relative path and bytes)."""
    h = hashlib.sha256()
    for p in sorted(q for q in tree.rglob("*") if q.is_file()):
        h.update(p.relative_to(tree).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


@pytest.fixture(scope="module", autouse=True)
def cost_runs_once() -> Iterator[None]:
    """In this module, each unit's cost vector and its run on each cost target are measured
    once per tree contents (``cost.cost_vector`` and ``cost.measure``, keyed by the unit, the
    target and a hash of every file of the tree), and so are a tree's flash and RAM sizes
    (``bench_sizes.measure``, every module and port built): the controller and tick cost
    tests, the sizes test and the ``--measure`` report of the same design share the builds and
    emulator runs instead of repeating them (each takes seconds).  A tree that differs in any
    byte is measured anew."""
    vecs: dict[tuple[str, str], Any] = {}
    runs: dict[tuple[str, str, str], Any] = {}
    sizes: dict[str, dict[str, Any]] = {}
    real_vector, real_measure, real_sizes = cost.cost_vector, cost.measure, bench_sizes.measure

    def cost_vector(u: Any, tree: Path, work: Path) -> cost.CostVector:
        key = (u.name, _tree_digest(tree))
        if key not in vecs:
            vecs[key] = real_vector(u, tree, work)
        return vecs[key]

    def measure(u: Any, t: targets.Target, tree: Path, work: Path,
                vec: cost.CostVector | None = None) -> Any:
        key = (u.name, repr(t), _tree_digest(tree))
        if key not in runs:
            runs[key] = real_measure(u, t, tree, work, vec)
        return runs[key]

    def measure_sizes(tree: Path) -> dict[str, Any]:
        key = _tree_digest(tree)
        if key not in sizes:
            sizes[key] = real_sizes(tree)
        return sizes[key]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cost, "cost_vector", cost_vector)
        mp.setattr(cost, "measure", measure)
        mp.setattr(bench_sizes, "measure", measure_sizes)
        yield


@pytest.fixture(scope="session")
def cost_report(paper_tree: Path, tmp_path_factory: pytest.TempPathFactory) -> cost.CostReport:
    for name in cost.COST_TARGETS:
        need_target(name)
    return cost.collect(paper_tree, tmp_path_factory.mktemp("cost"), unit_names=["controller"])


def test_cost_figures_are_measured_and_split_exactly(cost_report: cost.CostReport,
                                                     unit: uut.ControllerUut) -> None:
    keys = cost_report.keys()
    for k in ("avr_controller_cycles_per_axis", "m3_controller_instructions_per_axis",
              "m0plus_controller_instructions_per_axis", "flash_bytes_avr_generated",
              "ram_bytes_avr_generated", "flash_bytes_m3_generated", "ram_bytes_m3_generated",
              "flash_bytes_m0plus_generated", "ram_bytes_m0plus_generated", "avr_load_pct",
              "avr_load_mean_pct"):
        assert keys[k] > 0, k
    assert len([p for p in cost_report.probes if p.unit == "controller"]) == 3 * len(unit.axes)
    for pc in (p for p in cost_report.probes if p.unit == "controller"):
        assert len(pc.values) == vectors.total_steps(unit.cost_cases())
        assert pc.min > 20                     # a real call, not the mark overhead
        split = sum(v for _, v in pc.by_function)
        assert split == pytest.approx(pc.mean, abs=1e-6), (pc.target, pc.by_function)
        assert sum(v for _, v in pc.by_class) == pytest.approx(pc.mean, abs=1e-6)
        assert pc.by_line and pc.by_line[0][0].startswith("gpi_controller.c:")
        if pc.target == "avr":
            assert pc.stack is not None and pc.stack >= 4
    ram = keys["ram_bytes_avr_generated"]
    assert ram == keys["ram_bytes_avr_gpi_controller"] + 12 * len(unit.axes)
    text = cost_report.table()
    assert "goal controller step alone" in text


def test_cost_report_is_a_generated_file(cost_report: cost.CostReport, paper_data: dict,
                                         tmp_path: Path) -> None:
    """COST.md carries a valid banner, so regenerating the tree removes the stale figures."""
    tree = write_tree(render.render(paper_data), tmp_path / "fw")
    body = cost_report.markdown()
    (tree / "COST.md").write_text(render.with_banner("COST.md", "md", body, paper_data))
    recorded, got = render.split_banner((tree / "COST.md").read_text())
    assert recorded == render.body_hash(got)
    for heading in ("## Per call", "## CPU load at Ts", "## Goals", "## Flash and RAM"):
        assert heading in body
    assert body == cost_report.markdown()          # deterministic
    output.write_tree(tree, render.render(paper_data))
    assert not (tree / "COST.md").exists()


# --------------------------------------------------------------------------- the whole tick
@pytest.fixture(scope="session")
def tick_unit(tmp_path_factory: pytest.TempPathFactory) -> tick.TickUut:
    """The tick of the paper robot: with the generated trajectory module once it exists, until
    then with the project's test stand-in (tests/fwbuild.py, written into the scratch tree)."""
    tree = tmp_path_factory.mktemp("tick") / "firmware"
    fwbuild.generate(tree)
    found = {u.name: u for u in run.units(run.load_design(tree), tree)}
    assert "tick" in found
    return found["tick"]  # type: ignore[return-value]


@pytest.fixture(scope="session")
def tick_vector(tick_unit: tick.TickUut, tmp_path_factory: pytest.TempPathFactory
                ) -> tuple[list[Case], list[vectors.Record]]:
    need_target("host")
    need_tool("make")
    work = tmp_path_factory.mktemp("tick-work")
    cases = tick_unit.cases(SEED, closed_loop=True)
    return cases, run.reference(tick_unit, cases, tick_unit.tree, work)


def _field(u: tick.TickUut, rec: vectors.Record, case: Case, name: str) -> list[int]:
    """One output field of every step of a record."""
    k = u.outputs.index(name)
    vals, i, out = rec.values, 0, []
    for item in case.items:
        if isinstance(item, Step):
            out.append(vals[i + k])
            i += len(u.outputs)
        else:
            i += 1
    return out


def test_tick_reference_agrees_with_the_models(tick_unit: tick.TickUut,
                                               tick_vector: tuple) -> None:
    cases, records = tick_vector
    assert tick_unit.verify(records, cases) == ""
    ci = next(i for i, c in enumerate(cases) if c.name == "cosim_case2_and_back")
    pos = _field(tick_unit, records[ci], cases[ci], "pos_left")
    turn = 1200 // 6
    assert abs(pos[1000] - turn) <= 2 and abs(pos[-1]) <= 2     # the closed loop was real
    bad = [vectors.Record(list(r.lines), list(r.values)) for r in records]
    k = len(tick_unit.outputs) * 500 + 1 + tick_unit.outputs.index("cmd_q14_right")
    bad[ci].values[k + 2 * len(tick_unit.axes)] += 1          # +1 LSB, past the move events
    assert "cmd_q14_right" in tick_unit.verify(bad, cases)


def test_tick_vector_covers_the_edge_cases(tick_unit: tick.TickUut, tick_vector: tuple) -> None:
    cases, records = tick_vector
    by = {c.name: (c, r) for c, r in zip(cases, records)}
    up, _ = by["counter_wrap_up"]
    cs = [it.inputs[0] for it in up.items if isinstance(it, Step)]
    assert any(a > 65000 and b < 1000 for a, b in zip(cs, cs[1:]))
    down, _ = by["counter_wrap_down"]
    cs = [it.inputs[0] for it in down.items if isinstance(it, Step)]
    assert any(a < 1000 and b > 65000 for a, b in zip(cs, cs[1:]))
    jumps, _ = by["counter_max_steps"]
    cs = [it.inputs[0] for it in jumps.items if isinstance(it, Step)]
    assert {(b - a) & 0xFFFF for a, b in zip(cs, cs[1:])} >= {32767, 32768, 32769}
    queue, rec = by["motion_queue"]
    accepted = [v for it, line in zip(queue.items, rec.lines[1:]) if isinstance(it, Event)
                and it.kind == tick.EV_MOVE for v in [int(line.split()[1], 16)]]
    assert 0 in accepted and 1 in accepted                     # the queue fills up and rejects
    assert by["long_idle"][0].steps >= 2000
    case, rec = by["plausibility_and_reactions"]               # the model-based check ...
    faults = _field(tick_unit, rec, case, "fault_left")
    reactions = _field(tick_unit, rec, case, "reaction_left")
    assert faults[-1] & 0x20 and {1, 2} <= set(reactions)      # ... and both holds


@pytest.mark.parametrize("target", ["m3", "m0plus", "avr"])
def test_tick_matches_the_host_bit_for_bit(tick_unit: tick.TickUut, tick_vector: tuple,
                                          tmp_path: Path, target: str) -> None:
    t = need_target(target)
    cases, records = tick_vector
    out = run.run_unit(tick_unit, t, tick_unit.tree, tmp_path, cases, records)
    assert out.ok, out.message
    assert out.lines == sum(len(r.lines) for r in records) + out.programs


@pytest.fixture(scope="session")
def checked_tick(tmp_path_factory: pytest.TempPathFactory
                 ) -> tuple[tick.TickUut, list[Case], list[vectors.Record]]:
    """The tick with the power-up wiring check on (fault_check = true) and a short vector: the
    co-simulation (the check passes, the moves run), a wheel counting against the push
    (REVERSED), one counting one way under both pushes (UNDECIDED), counter jumps during the
    check (ENCODER_JUMP aborts it)."""
    need_target("host")
    need_tool("make")
    tree = tmp_path_factory.mktemp("tick-check") / "firmware"
    fwbuild.generate(tree, fwbuild.robot(fault_check=True))
    unit = {u.name: u for u in run.units(run.load_design(tree), tree)}["tick"]
    work = tmp_path_factory.mktemp("tick-check-work")
    n = len(unit.axes)
    cases = [c for c in unit.cases(SEED, closed_loop=True)
             if c.name in ("cosim_case2_and_back", "counter_max_steps", "long_idle")]
    cases.append(tick._counter_case("check_reversed", "the encoder counts against the push",
                                    [500] * n, [[-1] * n] * 200))
    return unit, cases, run.reference(unit, cases, unit.tree, work)  # type: ignore[return-value]


def test_power_up_check_on_every_target(checked_tick: tuple, tmp_path: Path) -> None:
    """host = the models (models/tick.py with the check) = QEMU (M3, M0+) = simavr, bit for bit."""
    unit, cases, records = checked_tick
    assert unit.verify(records, cases) == ""
    by = {c.name: (c, r) for c, r in zip(cases, records)}
    finals = {name: _field(unit, r, c, "fault_left")[-1] for name, (c, r) in by.items()}
    assert finals["cosim_case2_and_back"] == 0                  # passed, then the moves ran
    pos = _field(unit, by["cosim_case2_and_back"][1], by["cosim_case2_and_back"][0], "pos_left")
    assert abs(pos[1000] - 1200 // 6) <= 2
    assert finals["check_reversed"] == finals["long_idle"] == 0x80      # WIRING
    assert finals["counter_max_steps"] & 0x04                           # a jump aborted it
    for target in ("m3", "m0plus", "avr"):
        t = need_target(target)
        out = run.run_unit(unit, t, unit.tree, tmp_path / target, cases, records)
        assert out.ok, (target, out.message)


def test_tick_cost_is_split_by_module(tick_unit: tick.TickUut, tmp_path: Path) -> None:
    for name in cost.COST_TARGETS:
        need_target(name)
    rep = cost.collect(tick_unit.tree, tmp_path, unit_names=["tick"])
    keys = rep.keys()
    for k in ("avr_tick_cycles", "m3_tick_instructions", "m0plus_tick_instructions",
              "avr_tick_encoder_cycles_left_max", "avr_tick_controller_cycles_right_max",
              "avr_tick_output_cycles_left_max", "m3_tick_trajectory_instructions_left_max",
              "avr_load_pct"):
        assert keys[k] > 0, k
    split = dict(rep.module_split("avr"))
    assert set(split) == {"encoder", "trajectory", "controller", "output", "tick glue + HAL"}
    assert split["tick glue + HAL"] > 0                        # the tick is more than its parts
    assert rep.tick_cost("avr") == keys["avr_tick_cycles"]
    # the period: the tick plus the main loop's look-ahead after it (and one service slice)
    for t, m in (("avr", "cycles"), ("m3", "instructions"), ("m0plus", "instructions")):
        tick_vals = next(p.values for p in rep.probes if p.target == t and p.probe.module == "tick")
        look = next(p.values for p in rep.probes if p.target == t and p.probe.module == "lookahead")
        assert keys[f"{t}_period_{m}_max"] == max(a + b for a, b in zip(tick_vals, look))
        assert keys[f"{t}_period_prep_{m}_max"] >= keys[f"{t}_period_{m}_max"]
        assert keys[f"{t}_tick_lookahead_{m}_max"] > 0    # the moves were looked ahead
    if "STAND-IN" in (tick_unit.tree / "trajectory.c").read_text():
        assert "TEST STAND-IN" in rep.markdown()


def test_bench_sizes_measures_and_writes(paper_tree: Path, paper_data: dict,
                                        tmp_path: Path) -> None:
    """Flash and RAM of every module and port (``make bench``'s sizes, SIZES.md; in this module:
    the same builds as the ``--measure`` report's, see :func:`cost_runs_once`)."""
    tree, data = tmp_path / "fw", paper_data
    shutil.copytree(paper_tree, tree)
    sizes = bench_sizes.measure(tree)
    ports = sizes["ports"]
    assert len(ports) == 1 + len(data["firmware"]["ports"]["cortex_m"]["targets"])
    for flash, ram in ports.values():
        assert 1000 < flash < 32 * 1024 and 0 < ram < 2048
    for label, row in sizes["modules"].items():
        assert set(row) == set(data["firmware"]["core_sources"])
        for src in ("climbgen.c", "encoder.c", "l298n.c"):
            assert row[src][0] > 0
            if not label.startswith("avr"):
                assert row[src][1] == 0, (label, src)   # no RAM: no globals in the modules
    path = bench_sizes.write(tree, sizes)
    recorded, body = render.split_banner(path.read_text())
    assert recorded == render.body_hash(body) and "| gpi_controller.c |" in body
    # the next generation into the tree drops the stale SIZES.md (it is a generated file)
    output.write_tree(tree, render.render(data))
    assert not path.exists()
    assert (tree / "trajectory.c").exists() or not (tree / "ports").exists()


def test_measure_puts_sizes_and_cycles_into_the_report(tmp_path: Path) -> None:
    """``climbgen --measure`` (in this module: its builds and cycle runs are those of the cost
    and sizes tests above, the same tree, see :func:`cost_runs_once`)."""
    for name in cost.COST_TARGETS:
        need_target(name)
    out = tmp_path / "fw"
    r = run_cli("--pole", "-50", "--out", str(out), "--measure")
    assert r.returncode == 0, r.stderr
    report = (out / "REPORT.md").read_text()
    assert "Measured on this machine" in report
    assert "Per port (linked example image" in report and "Per call" in report
    assert "gpi_step_left" in report and "CPU load at Ts" in report
    # the measured report is still a generated file: regeneration replaces it without --force
    assert run_cli("--pole", "-50", "--out", str(out)).returncode == 0
    assert "Measured on this machine" not in (out / "REPORT.md").read_text()


def test_bench_runs_the_cost_hook() -> None:
    from climbgen.sim import bench

    assert "pil_cost" in [name for name, _, _ in bench.BENCHES]
