"""climbgen's application layer: the ``climbgen`` command (climbgen.cli) over the generator
(codegen/), the simulator and the targets (sim/); docs/architecture.md maps the layers."""
