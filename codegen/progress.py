"""Progress on a terminal: one self-rewriting line on stderr, silent everywhere else.

Shown only when the stream is a terminal and the command was not given ``--quiet`` (or
``--json``): a pipe, a log file or CI never sees it.  ``climbgen sim`` uses click's bar over its
scenarios (climbgen.cli.progress); the long single jobs use this one: ``--measure`` (its
stages), ``identify`` on large logs (reading, fitting), ``tune`` (runs) and ``robust`` (robots).
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO


class Progress:
    """``progress(done)`` redraws ``label: [####      ] done/total unit  elapsed s``;
    ``progress.note(text)`` redraws ``label: text``; the line ends when done reaches total or
    at :meth:`close`.  Off (every call a no-op) unless ``stream`` is a terminal and not quiet.
    """

    def __init__(self, total: int | None, label: str, unit: str = "",
                 stream: TextIO | Any = None, quiet: bool = False) -> None:
        self.total, self.label, self.unit = total, label, unit
        self.stream = sys.stderr if stream is None else stream
        self.on = not quiet and bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self.open = False

    def _draw(self, text: str) -> None:
        self.stream.write(f"\r{self.label}: {text}\033[K")
        self.stream.flush()
        self.open = True

    def __call__(self, done: int) -> None:
        if not self.on:
            return
        total = self.total or 0
        frac = min(done / total, 1.0) if total else 1.0
        bar = "#" * int(30 * frac)
        el = time.perf_counter() - self.t0
        self._draw(f"[{bar:<30s}] {done}/{total} {self.unit}  {el:6.1f} s")
        if total and done >= total:
            self.close()

    def note(self, text: str) -> None:
        """Show ``text`` (a stage, a percentage) in place of the bar."""
        if self.on:
            self._draw(text)

    def close(self) -> None:
        """End the line (once), leaving the last state visible."""
        if self.on and self.open:
            self.stream.write("\n")
            self.stream.flush()
            self.open = False
