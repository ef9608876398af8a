"""Symbolic design: closed forms = corrected Table 2, (s-p)^4, M(s), Table 3 numbers."""

from __future__ import annotations

import sympy as sp

from climbgen.codegen import design
from climbgen.codegen.design import A, B, p, s


def test_closed_forms_equal_corrected_table_2() -> None:
    g = design.solve().gains
    expected = {  # ERRATA.md: c_a = -4p - B, b2 = (5p^2 + 4pB + B^2)/A
        "a0": p**4 / A, "a1": -2 * p**3 / A, "a2": p**2 / A, "b0": sp.Integer(0),
        "b1": -2 * p**3 / A, "b2": (5 * p**2 + 4 * p * B + B**2) / A, "ca": -4 * p - B,
    }
    assert set(g) == set(expected)
    for k, v in expected.items():
        assert sp.simplify(g[k] - v) == 0, k
    # the misprints really are wrong
    assert sp.simplify(g["b2"] - (-5 * p**2 / A + (4 * p + B) * B / A)) != 0
    assert sp.simplify(g["ca"] - (-4 * p)) != 0


def test_characteristic_polynomial_is_s_minus_p_to_the_fourth() -> None:
    d = design.solve()
    assert sp.expand(d.char_poly - (s - p) ** 4) == 0


def test_closed_loop_is_second_order_with_alpha() -> None:
    alpha = -1 / p
    m = design.solve().closed_loop
    assert sp.simplify(m - 1 / (1 + alpha * s) ** 2) == 0


def _printed(x: float, digits: int) -> float:
    return round(x, digits)


def test_table_3_with_row_swap() -> None:
    # Table 3 row theta1 uses A=260, B=13 (Table 1's *right* motor), theta2 uses A=159, B=11.
    rows = {
        (260, 13): {"a0": 24038, "a1": 962, "a2": 10, "b0": 0, "b1": 962, "b2": 38.7, "ca": 187},
        (159, 11): {"a0": 39308, "a1": 1572, "a2": 16, "b0": 0, "b1": 1572, "b2": 65.5, "ca": 189},
    }
    for (a, b), printed in rows.items():
        g = design.evaluate(a, b, -50.0)
        for k, v in printed.items():
            digits = 1 if k == "b2" else 0
            assert _printed(g[k], digits) == v, (a, b, k, g[k])
    # exact a2 values (Table 3 rounds them)
    assert abs(design.evaluate(260, 13, -50)["a2"] - 9.615384615) < 1e-8
    assert abs(design.evaluate(159, 11, -50)["a2"] - 15.72327044) < 1e-8
