"""Back-to-back comparison of what a target printed with what the model predicts.

The target's text (see support/pil_runner.c) is expanded (``R n`` lines back into n copies of
the previous step line) and compared line by line with :class:`climbgen.sim.pil.vectors.Expected`;
the first difference is reported by case name, step number and output field.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from .vectors import Case, Expected


@dataclass
class Verdict:
    """Result of one comparison: ``ok``, the lines compared, and the first difference."""

    ok: bool
    lines: int
    state_bytes: int | None
    message: str = ""


def _is_tag(line: str) -> bool:
    """Tag lines start with an upper-case tag (or '!'); step fields are lower-case hex, '-', '.'."""
    return line[:1] in ("C", "E", "H", "R", "Z", "!")


def expand(text: str) -> tuple[int | None, list[str]]:
    """(state bytes from the Z line, every other line with ``R n`` and ``.`` expanded)."""
    raw = text.splitlines()
    state = None
    out: list[str] = []
    prev: list[str] | None = None          # fields of the previous line if it was a step line
    for i, line in enumerate(raw):
        if i == 0 and line.startswith("Z "):
            state = int(line[2:], 16)
            continue
        if line.startswith("R ") and prev is not None:
            out.extend([out[-1]] * int(line[2:], 16))
            continue
        if _is_tag(line):
            out.append(line)
            prev = None
            continue
        fields = line.split()
        if prev is not None and len(fields) == len(prev):
            fields = [p if f == "." else f for f, p in zip(fields, prev)]
        out.append(" ".join(fields))
        prev = fields
    return state, out


def _describe(exp_line: str, got_line: str, fields: Sequence[str]) -> str:
    e, g = exp_line.split(), got_line.split()
    if len(e) != len(g) or len(e) != len(fields):
        return f"expected '{exp_line}', got '{got_line}'"
    diffs = [f"{f}: expected {a} got {b}" for f, a, b in zip(fields, e, g) if a != b]
    return "; ".join(diffs)


def compare(exp: Expected, text: str, cases: Sequence[Case], fields: Sequence[str],
            first_case_id: int = 0) -> Verdict:
    """Compare a target's output with the expected lines."""
    state, got = expand(text)
    for i, want in enumerate(exp.lines):
        if i >= len(got):
            last = got[-1] if got else "(nothing)"
            return Verdict(False, i, state, f"output ends after {i} of {len(exp.lines)} lines "
                           f"(last: '{last}')")
        if got[i] != want:
            ci, si = exp.where[i]
            if ci < 0:
                where = "final hash"
            else:
                name = cases[ci].name
                where = f"case {first_case_id + ci} '{name}'" + (
                    f" step {si}" if si >= 0 else " header")
            is_step = not _is_tag(want)
            detail = _describe(want, got[i], fields) if is_step else (
                f"expected '{want}', got '{got[i]}'")
            return Verdict(False, i, state, f"{where}: {detail}")
    if len(got) != len(exp.lines):
        return Verdict(False, len(got), state, f"{len(got) - len(exp.lines)} extra lines, first "
                       f"'{got[len(exp.lines)]}'")
    return Verdict(True, len(got), state)
