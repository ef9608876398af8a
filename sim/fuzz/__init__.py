"""Fuzzing and sanitized random runs of the generated C (``climbgen fuzz``, ``make fuzz``,
tests/test_fuzz.py): the C drivers ``fz_*.c`` / ``fz_check.h`` (package data) and
:mod:`.build`, which builds and runs them (docs/verification.md)."""
