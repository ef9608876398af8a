"""climbgen.sim.pil.table_variant: the table-driven gpi_step variant computes the model's
numbers."""

from __future__ import annotations

import ctypes
import random
from pathlib import Path

from climbgen.codegen.model import GpiModel
from climbgen.sim.pil import table_variant
from climbgen.sim.pil.uut import plan_from_design

from conftest import build_shared


class _State(ctypes.Structure):
    _fields_ = [("acc1", ctypes.c_int32), ("acc2", ctypes.c_int32), ("pos_prev", ctypes.c_int32)]


def test_table_variant_matches_the_model(paper_tree: Path, paper_data: dict,
                                         tmp_path: Path) -> None:
    axes = list(paper_data["axis_order"])
    src = table_variant.variant_source((paper_tree / "gpi_controller.c").read_text(), axes)
    assert "static int16_t gpi_step(const gpi_coef_t *c" in src
    assert "GPI_TERM" not in src
    (tmp_path / "gpi_controller.c").write_text(src)
    lib = build_shared([tmp_path / "gpi_controller.c"], tmp_path / "libvariant.so", [paper_tree])
    rng = random.Random(5)
    for name in axes:
        step = getattr(lib, f"gpi_step_{name}")
        step.restype = ctypes.c_int16
        step.argtypes = [ctypes.POINTER(_State), ctypes.c_int32, ctypes.c_int32]
        model = GpiModel(plan_from_design(paper_data["axes"][name]))
        st = _State(0, 0, 0)
        pos = 0
        for k in range(3000):
            pos += rng.randint(-9, 9)
            ref = pos * 16 + rng.randint(-20000, 20000) if k % 7 else rng.randint(-2**31, 2**31 - 1)
            u = step(ctypes.byref(st), ref, pos)
            assert u == model.step(ref, pos), (name, k)
            assert (st.acc1, st.acc2) == (model.state.acc1, model.state.acc2), (name, k)
