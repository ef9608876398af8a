"""Read the numbers README.md and docs/ state, to compare them with a measurement.

A stated number agrees with its measurement when the measurement, rounded to the digits the
text gives, is the stated number (half a unit of the last stated digit, plus a tenth of a unit
against ties that round the other way on another libm): the co-simulation is deterministic, so
a claim is either what the code does or it is stale.  The failure message names the file, the
claim and the measured value, so fixing the text is a copy.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NUMBER = re.compile(r"[-−+]?(?:\d{1,3}(?:[ \u2009\u202f]\d{3})+(?!\d)|\d+)(?:\.\d+)?")
#: 13 908 (thousands grouped by a space), −0.33 (U+2212), +1.46


def text(rel: str) -> str:
    """A document of the checkout, with its whitespace (line breaks) folded to one space."""
    return " ".join((ROOT / rel).read_text(encoding="utf-8").split())


def numbers(s: str) -> list[str]:
    """The numbers in ``s`` as written (digits kept, so their precision is known); the
    half-width of "+-0.14" is 0.14."""
    return [re.sub(r"[ \u2009\u202f]", "", m.group(0).replace("−", "-"))
            for m in NUMBER.finditer(s.replace("+-", "± "))]


def value(word: str) -> float:
    return float(word.replace("−", "-"))


def unit(word: str) -> float:
    """One unit of the last digit of a number as written: 0.01 for "0.68", 1 for "32"."""
    return 10.0 ** -len(word.split(".")[1]) if "." in word else 1.0


def agrees(word: str, measured: float) -> bool:
    """Does the measurement round to the stated number (0.6 of a unit of its last digit)?"""
    return abs(value(word) - measured) <= 0.6 * unit(word) + 1e-12


def check(doc: str, claim: str, stated: list[str], measured: list[float]) -> list[str]:
    """One line per stated number that its measurement does not round to."""
    assert len(stated) == len(measured), (doc, claim, stated, measured)
    return [f"{doc}: {claim}: states {w}, measured {m:.6g}"
            for w, m in zip(stated, measured) if not agrees(w, m)]


def find(doc_text: str, pattern: str) -> list[str]:
    """The groups of the one match of ``pattern`` (a regex of the folded text)."""
    found = re.findall(pattern, doc_text)
    assert len(found) == 1, f"{pattern!r} matches {len(found)} times: the claim moved"
    groups = found[0] if isinstance(found[0], tuple) else (found[0],)
    return [g.replace("−", "-") for g in groups]


def table_rows(rel: str, first_cell: str, columns: int | None = None) -> list[list[str]]:
    """The cells of every markdown table row of ``rel`` whose first cell starts with
    ``first_cell`` (the cells stripped, the first one included), of tables with ``columns``
    columns if given (to tell two tables with the same row names apart)."""
    rows = []
    for line in (ROOT / rel).read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]
        if line.startswith("|") and cells[0].startswith(first_cell) and \
                columns in (None, len(cells)):
            rows.append(cells)
    assert rows, f"{rel}: no table row starting with {first_cell!r}: the claim moved"
    return rows
