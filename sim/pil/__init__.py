"""Processor-in-the-loop: the generated C on the CPUs it is flashed to, back to back with the
bit-exact Python model, and what it costs there (cycles, instructions, flash, RAM).

Modules: :mod:`.vectors` (vector format, expected outputs), :mod:`.cases` (input sequences),
:mod:`.uut` (units under test: driver, model, vectors), :mod:`.targets` (build and run per CPU),
:mod:`.tick` (the whole control tick as a unit), :mod:`.compare`, :mod:`.run` (back-to-back runs,
``climbgen pil``), :mod:`.cost` (cost measurement, ``make bench`` and ``COST.md``),
:mod:`.profile` (where the cycles go), :mod:`.cost_report` (keys, table, COST.md).
C support code is in ``support/``.  See docs/pil.md.
"""
