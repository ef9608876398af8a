"""The table-driven controller variant, measured against the generated per-axis copies.

Issue #10 asks whether one ``gpi_step(const gpi_coef_t *, ...)`` for every axis beats the
generated per-axis ``gpi_step_<axis>`` copies in cycles and flash.  This module writes that
variant into a copy of a generated tree (``gpi_step_<axis>`` become one-line wrappers around the
shared ``gpi_step``, so the caller's call is the same; coefficients, scales and shift counts come
from a ``const gpi_coef_t`` table), runs the controller unit of :mod:`climbgen.sim.pil.cost` on both
trees (the result hash is checked against the bit-exact model, so the variant computes the same
numbers) and prints per target the worst cycles / instructions per axis and the flash and RAM of
``gpi_controller.o``::

    climbgen table-variant --tree DIR

Measurement only: the generator keeps the per-axis copies (docs/pil.md has the numbers).
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

from climbgen.codegen.output import write_files

from .c_text import driver_text
from .cost import collect
from .run import load_design
from .targets import PilError

#: the per-axis constants that the table holds, in gpi_coef_t's field order
FIELDS = ("DY_MAX", "E_MAX", "Y_ROUND", "V_ROUND", "LAM", "G1", "G2", "ALPHA", "M0", "T0", "S",
          "V_SHIFT", "UW_SHIFT", "Y2_SHIFT", "G1_K", "G2_K", "ALPHA_K", "M0_K", "T0_K")


def variant_source(generated: str, axes: list[str]) -> str:
    """``gpi_controller.c`` of the generated tree with the per-axis steps replaced by the
    table-driven ``gpi_step`` and one-line wrappers; the AVR term helpers are dropped (they
    would be unused)."""
    src = re.sub(r"/\* GPI_BYTE_SHIFTS:.*?\n#endif\n(?=\nvoid gpi_init)", "", generated, count=1,
                 flags=re.S)
    if "GPI_TERM" in src.split("void gpi_init", 1)[0]:
        raise PilError("table_variant: unexpected gpi_controller.c layout (GPI_BYTE_SHIFTS block)")
    rows = []
    for name in axes:
        n = f"CLIMBGEN_{re.sub(r'[^A-Za-z0-9]', '_', name).upper()}"
        rows.append([f"{n}_{f}" for f in FIELDS])
    table = driver_text("table_variant.c", rows=rows, axes=axes)
    for name in axes:
        step = re.search(rf"\nint16_t gpi_step_{name}\(.*?\n}}\n", src, flags=re.S)
        if step is None:
            raise PilError(f"table_variant: gpi_step_{name} not found")
        src = src[:step.start()] + "\n" + src[step.end():]
    head, tail = src.split("\nconst gpi_axis_t gpi_axes", 1)
    return head + "\n" + table + "\nconst gpi_axis_t gpi_axes" + tail


def compare(tree: Path, work: Path, targets: tuple[str, ...] = ("avr", "m3", "m0plus")) -> str:
    """Measure the per-axis copies of ``tree`` and the table-driven variant; a text table."""
    axes = list(load_design(tree)["axis_order"])
    variant = work / "table_variant"
    shutil.copytree(tree, variant)
    gpi = variant / "gpi_controller.c"
    write_files({gpi: variant_source(gpi.read_text(), axes)})
    lines = [f"{'target':8s} {'variant':12s} {'per axis (max)':>15s} {'flash B':>8s} {'RAM B':>6s}"]
    for label, t in (("copies", tree), ("table", variant)):
        rep = collect(t, work / label, targets, ("controller",))
        for name in targets:
            costs = [p.max for p in rep.probes if p.target == name]
            size = next(s for s in rep.sizes if s.target == name and s.module == "gpi_controller")
            lines.append(f"{name:8s} {label:12s} {max(costs):15d} {size.flash:8d} {size.ram:6d}")
    return "\n".join(lines)
