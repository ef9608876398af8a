"""The whole AVR image in the loop (docs/emulate.md).

The ``climbgen.elf`` that ``make avr`` builds (with a scenario's moves compiled in, SCENARIO=)
runs on an emulated ATmega328P (libsimavr, ``emulate_runner.c``) against a C port of the
co-simulation's wheel model; the runner writes a trace and real-time evidence, and
:mod:`climbgen.sim.emulate.run` turns them into the co-simulation's metrics and plots.
"""
