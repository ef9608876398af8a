"""Back-to-back runs: every unit under test, on every target, against the bit-exact model.

:func:`back_to_back` is what ``make pil`` and tests/test_pil.py call: for each unit of the
generated tree and each target it builds one program per vector chunk (AVR flash holds about
26 kB of vector; less when the unit's code is larger), runs it, and compares every printed line
with the reference: the bit-exact model's prediction, or for a unit whose model is incomplete
(the tick: the trajectory has no Python model) the host (SIL) run of the same vector, itself
checked against the partial models.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from . import compare, targets, vectors
from .targets import PilError, Target
from .tick import TickUut, has_tick
from .uut import ControllerUut, Uut

#: Bytes of vector per program, per target (None: no limit).  ATmega328P: 32 kB flash minus
#: about 6 kB of runner, driver and generated code.
VECTOR_BUDGET: dict[str, int | None] = {"host": None, "m3": None, "m0plus": None,
                                        "avr": 26_000}
DEFAULT_SEED = 20240611


def units(design: dict[str, Any], tree: Path) -> list[Uut]:
    """Every unit under test that the generated tree ``tree`` supports: the controller, and the
    whole tick once the tree has every module it needs (trajectory.c included)."""
    found: list[Uut] = []
    if (tree / "gpi_controller.c").is_file():
        found.append(ControllerUut(design, tree))
    if has_tick(tree):
        found.append(TickUut(design, tree))
    return found


def load_design(tree: Path) -> dict[str, Any]:
    """The render input of a generated tree (its design.json, banner entry dropped)."""
    data = json.loads((tree / "design.json").read_text())
    data.pop("_generated", None)
    return data


@dataclass
class Outcome:
    """One unit on one target."""

    unit: str
    target: str
    ok: bool
    skipped: str = ""
    steps: int = 0
    lines: int = 0
    programs: int = 0
    vector_bytes: int = 0
    state_bytes: int | None = None
    seconds: float = 0.0
    hashes: list[str] = field(default_factory=list)
    message: str = ""


def reference(u: Uut, cases: Sequence[vectors.Case], tree: Path, work: Path) -> list[vectors.Record]:
    """What every target must print, per case: the model's prediction, or, for a unit without a
    complete model, the host (gcc, SIL) run of the same vector checked by ``u.verify``."""
    if u.has_model:
        return vectors.model_records(cases, u.model)
    t = targets.TARGETS["host"]
    missing = t.missing()
    if missing:
        raise PilError(f"{u.name}: the host reference needs {', '.join(missing)}")
    data = vectors.encode(cases, len(u.inputs))
    wdir = work / u.name / "reference"
    # labelled like the whole vector's program on a target, so the host target's run of the
    # same vector is the same program (targets.build builds it once)
    prog = targets.build(t, u.sources(tree), tree, u.driver(),
                         vectors.c_source(data, vector_label(u, 0, len(cases))), wdir)
    res = targets.run(prog, wdir)
    _, lines = compare.expand(res.text)
    if res.status != 0 or not lines or not lines[-1].startswith("H "):
        raise PilError(f"{u.name}: host reference run failed (status {res.status}): "
                       f"{res.stderr.strip()[-300:]}")
    try:
        records = vectors.text_records(lines[:-1], cases)
    except ValueError as exc:
        raise PilError(f"{u.name}: host reference: {exc}") from None
    problem = u.verify(records, cases)
    if problem:
        raise PilError(f"{u.name}: the host reference disagrees with the models: {problem}")
    return records


def vector_label(u: Uut, first: int, n: int) -> str:
    """The comment of a vector's C file: the unit and its cases."""
    return f"{u.name}, cases {first}..{first + n - 1}"


def run_unit(u: Uut, t: Target, tree: Path, work: Path, cases: Sequence[vectors.Case],
             records: Sequence[vectors.Record] | None = None) -> Outcome:
    """Build, run and compare one unit on one target (every chunk of its vector).

    records: the reference (:func:`reference`), computed here if not given.
    """
    out = Outcome(u.name, t.name, ok=True, steps=vectors.total_steps(cases))
    missing = t.missing()
    if missing:
        return Outcome(u.name, t.name, ok=False, skipped="missing " + ", ".join(missing))
    if records is None:
        records = reference(u, cases, tree, work)
    nin = len(u.inputs)
    budget = VECTOR_BUDGET[t.name]
    while True:
        try:
            return _run_chunks(u, t, tree, work, cases, records, budget, out)
        except targets.DoesNotFit as exc:
            total = len(vectors.encode(cases, nin))
            budget = int(0.75 * (budget or total))
            if budget < 1024:
                raise PilError(f"{exc} even with 1 kB of vector") from None


def _run_chunks(u: Uut, t: Target, tree: Path, work: Path, cases: Sequence[vectors.Case],
                records: Sequence[vectors.Record], budget: int | None, out: Outcome) -> Outcome:
    nin = len(u.inputs)
    for k, (first, chunk) in enumerate(vectors.split(cases, nin, budget)):
        data = vectors.encode(chunk, nin, first)
        exp = vectors.assemble(records[first:first + len(chunk)], chunk)
        wdir = work / u.name / t.name / f"chunk{k}"
        prog = targets.build(t, u.sources(tree), tree, u.driver(),
                             vectors.c_source(data, vector_label(u, first, len(chunk))), wdir)
        res = targets.run(prog, wdir)
        out.programs += 1
        out.vector_bytes += len(data)
        out.seconds += res.seconds
        verdict = compare.compare(exp, res.text, chunk, u.outputs, first)
        out.lines += verdict.lines
        out.state_bytes = verdict.state_bytes
        out.hashes.append(f"{exp.hash:08x}")
        if res.status != 0 or not verdict.ok:
            out.ok = False
            out.message = (f"chunk {k}: exit status {res.status}"
                           + (f" ({res.stderr.strip()[-200:]})" if res.status else "")
                           + (f"; {verdict.message}" if verdict.message else ""))
            break
    return out


def back_to_back(tree: Path, work: Path, target_names: list[str] | None = None,
                 seed: int = DEFAULT_SEED, unit_names: list[str] | None = None) -> list[Outcome]:
    """Every unit of ``tree`` on every named target; build products go under ``work``."""
    design = load_design(tree)
    found = [u for u in units(design, tree) if not unit_names or u.name in unit_names]
    if not found:
        raise PilError(f"{tree}: no unit under test found (no gpi_controller.c?)")
    results = []
    for u in found:
        try:
            cases = u.cases(seed, closed_loop=True)
            records = reference(u, cases, tree, work)
        except PilError as exc:
            results.append(Outcome(u.name, "-", ok=False, message=str(exc)))
            continue
        for t in targets.which_targets(target_names):
            try:
                results.append(run_unit(u, t, tree, work, cases, records))
            except PilError as exc:
                results.append(Outcome(u.name, t.name, ok=False, message=str(exc)))
    return results


def table(results: Sequence[Outcome]) -> str:
    """The results as a fixed-width text table."""
    rows = [f"{'unit':12s} {'target':8s} {'result':8s} {'steps':>7s} {'lines':>7s} "
            f"{'vector B':>9s} {'progs':>5s} {'run s':>6s}  hash / note"]
    for r in results:
        res = "SKIP" if r.skipped else ("ok" if r.ok else "MISMATCH")
        note = r.skipped or r.message or ",".join(r.hashes)
        rows.append(f"{r.unit:12s} {r.target:8s} {res:8s} {r.steps:7d} {r.lines:7d} "
                    f"{r.vector_bytes:9d} {r.programs:5d} {r.seconds:6.2f}  {note}")
    return "\n".join(rows)
