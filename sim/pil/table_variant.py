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

from .cost import collect
from .run import load_design
from .targets import PilError

#: the per-axis constants that the table holds, in gpi_coef_t's field order
FIELDS = ("DY_MAX", "E_MAX", "Y_ROUND", "V_ROUND", "LAM", "G1", "G2", "ALPHA", "M0", "T0", "S",
          "V_SHIFT", "UW_SHIFT", "Y2_SHIFT", "G1_K", "G2_K", "ALPHA_K", "M0_K", "T0_K")

_SHARED = """/* Table-driven variant (sim/pil/table_variant.py, a measurement, not generated firmware). */
typedef struct {
    int32_t dy_max, e_max, y_round, v_round;
    int16_t lam, g1, g2, alpha, m0, t0;
    uint8_t s, v_shift, uw_shift, y2_shift, g1_k, g2_k, alpha_k, m0_k, t0_k;
} gpi_coef_t;

static const gpi_coef_t gpi_coef[CLIMBGEN_NUM_AXES] = {
%ROWS%
};

/* x 2^n for a variable n, proven to fit (whole bytes first on AVR). */
static int32_t gpi_shl_var(int32_t x, uint8_t n)
{
    uint32_t ux = (uint32_t)x;
    int32_t result;
#if defined(__AVR__)
    while (n >= 8U) {
        ux <<= 8;
        n = (uint8_t)(n - 8U);
    }
#endif
    ux <<= n;
    if (ux <= (uint32_t)0x7FFFFFFFUL) {
        result = (int32_t)ux;
    } else {
        uint32_t inverted = ~ux;
        result = -(int32_t)inverted - 1;
    }
    return result;
}

static int16_t gpi_step(const gpi_coef_t *c, gpi_state_t *st, int32_t ref_q4, int32_t pos)
{
    int16_t dy;
    int16_t e;
    int16_t y1;
    int16_t y2;
    int16_t d12;
    int16_t u;
    int16_t u_w;
    int32_t v;

    dy = (int16_t)gpi_clamp(gpi_wrapdiff((uint32_t)pos, (uint32_t)st->pos_prev), c->dy_max);
    st->pos_prev = pos;
    e = (int16_t)gpi_clamp(gpi_wrapdiff((uint32_t)ref_q4, (uint32_t)pos << GPI_REF_FRAC_BITS),
                           c->e_max);
    y1 = (int16_t)gpi_asr(st->acc1 + c->y_round, c->s);
    y2 = (int16_t)gpi_asr(st->acc2 + c->y_round, c->s);
    d12 = (int16_t)(y1 - y2);
    v = gpi_shl_var((int32_t)y2, c->y2_shift)
        + gpi_shl_var((int32_t)c->alpha * d12, c->alpha_k)
        + gpi_shl_var((int32_t)c->m0 * dy, c->m0_k);
    v += gpi_shl_var((int32_t)c->t0 * e, c->t0_k);
    u = (int16_t)gpi_clamp(gpi_asr(v + c->v_round, c->v_shift), GPI_CMD_ONE);
    u_w = (int16_t)gpi_asr(u, c->uw_shift);
    st->acc1 += ((int32_t)c->lam * (int16_t)(u_w - y1)) + gpi_shl_var((int32_t)c->g1 * dy, c->g1_k);
    st->acc2 += ((int32_t)c->lam * d12) + gpi_shl_var((int32_t)c->g2 * dy, c->g2_k);
    return u;
}
"""

_WRAPPER = """
int16_t gpi_step_%NAME%(gpi_state_t *st, int32_t ref_q4, int32_t pos)
{
    return gpi_step(&gpi_coef[%INDEX%], st, ref_q4, pos);
}
"""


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
        rows.append("    { " + ", ".join(f"{n}_{f}" for f in FIELDS) + " },")
    shared = _SHARED.replace("%ROWS%", "\n".join(rows))
    wrappers = "".join(_WRAPPER.replace("%NAME%", a).replace("%INDEX%", str(i))
                       for i, a in enumerate(axes))
    for name in axes:
        step = re.search(rf"\nint16_t gpi_step_{name}\(.*?\n}}\n", src, flags=re.S)
        if step is None:
            raise PilError(f"table_variant: gpi_step_{name} not found")
        src = src[:step.start()] + "\n" + src[step.end():]
    head, tail = src.split("\nconst gpi_axis_t gpi_axes", 1)
    return head + "\n" + shared + wrappers + "\nconst gpi_axis_t gpi_axes" + tail


def compare(tree: Path, work: Path, targets: tuple[str, ...] = ("avr", "m3", "m0plus")) -> str:
    """Measure the per-axis copies of ``tree`` and the table-driven variant; a text table."""
    axes = list(load_design(tree)["axis_order"])
    variant = work / "table_variant"
    shutil.copytree(tree, variant)
    gpi = variant / "gpi_controller.c"
    gpi.write_text(variant_source(gpi.read_text(), axes))
    lines = [f"{'target':8s} {'variant':12s} {'per axis (max)':>15s} {'flash B':>8s} {'RAM B':>6s}"]
    for label, t in (("copies", tree), ("table", variant)):
        rep = collect(t, work / label, targets, ("controller",))
        for name in targets:
            costs = [p.max for p in rep.probes if p.target == name]
            size = next(s for s in rep.sizes if s.target == name and s.module == "gpi_controller")
            lines.append(f"{name:8s} {label:12s} {max(costs):15d} {size.flash:8d} {size.ram:6d}")
    return "\n".join(lines)
