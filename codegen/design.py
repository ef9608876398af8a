"""Symbolic GPI design: solve the pole-placement conditions of the paper with sympy.

Plant (eq. 13): G(s) = A / (s (s + B)).  Controller (14)-(16):
``n1 = a2 s^2 + a1 s + a0``, ``n2 = b2 s^2 + b1 s + b0``, ``d = s (s + c_a)`` and
``u = (n1 (theta* - theta) - n2 theta) / d``.  Conditions: (18) the characteristic polynomial
``d g_d + g_n (n1 + n2)`` equals ``(s - p)^4``; (20) ``n1 = a2 (s - p)^2``; and ``b0 = 0`` (zero
static error).  Solving gives the corrected Table 2 (docs/errata.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

from . import symbolic_cache

if TYPE_CHECKING:
    import sympy as sp

SYMBOL_NAMES = ("s", "A", "B", "p")
GAIN_NAMES = ("a0", "a1", "a2", "b0", "b1", "b2", "ca")


@lru_cache(maxsize=1)
def _symbols() -> SimpleNamespace:
    """The sympy symbols; sympy (~0.5 s to import) is loaded only when a derivation runs,
    i.e. when :mod:`symbolic_cache` does not already hold the answer."""
    import sympy

    names = (*SYMBOL_NAMES, *GAIN_NAMES)
    return SimpleNamespace(sp=sympy, **dict(zip(names, sympy.symbols(" ".join(names)))))


def __getattr__(name: str) -> Any:
    """``design.A``, ``design.s``, ``design.b2`` ...: the symbols, created on first use."""
    if name in SYMBOL_NAMES or name in GAIN_NAMES:
        return getattr(_symbols(), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True)
class SymbolicDesign:
    """Closed forms of the seven gains in A, B and p, plus the polynomials they came from."""

    gains: dict[str, sp.Expr]
    n1: sp.Expr
    n2: sp.Expr
    d: sp.Expr
    char_poly: sp.Expr
    closed_loop: sp.Expr


@lru_cache(maxsize=1)
def solve() -> SymbolicDesign:
    """Solve (18), (20) and b0 = 0 for a0, a1, a2, b0, b1, b2, c_a in closed form."""
    y = _symbols()
    sp, s, A, B, p = y.sp, y.s, y.A, y.B, y.p
    a0, a1, a2, b0, b1, b2, ca = (getattr(y, n) for n in GAIN_NAMES)
    n1 = a2 * s**2 + a1 * s + a0
    n2 = b2 * s**2 + b1 * s + b0
    d = s * (s + ca)
    gn, gd = A, s * (s + B)
    eq18 = sp.Poly(sp.expand(d * gd + gn * (n1 + n2) - (s - p) ** 4), s).all_coeffs()
    eq20 = sp.Poly(sp.expand(n1 - a2 * (s - p) ** 2), s).all_coeffs()
    equations = [*eq18, *eq20, b0]
    unknowns = [a0, a1, a2, b0, b1, b2, ca]
    (solution,) = sp.solve(equations, unknowns, dict=True)
    gains = {str(k): sp.factor(v) for k, v in solution.items()}
    subs = {sp.Symbol(k): v for k, v in gains.items()}
    char = sp.factor(sp.expand((d * gd + gn * (n1 + n2)).subs(subs)))
    closed = sp.factor(sp.cancel((gn * n1 / (d * gd + gn * (n1 + n2))).subs(subs)))
    return SymbolicDesign(gains=gains, n1=n1.subs(subs), n2=n2.subs(subs), d=d.subs(subs),
                          char_poly=char, closed_loop=closed)


def evaluate(a_val: float, b_val: float, pole: float) -> dict[str, float]:
    """Numeric gains for one axis (units: PWM per rad times the powers of s in n1, n2; 1/s).

    sympy evaluates the closed forms (exact for integer inputs, 53-bit Floats otherwise); the
    result is kept in :mod:`symbolic_cache`, so a design generated before needs no sympy."""
    key = symbolic_cache.number_key(a_val, b_val, pole)
    if key is not None and (hit := symbolic_cache.get("gains", key)) is not None:
        return hit
    y = _symbols()
    values = {y.A: a_val, y.B: b_val, y.p: pole}
    gains = {name: float(expr.subs(values)) for name, expr in solve().gains.items()}
    if key is not None:
        symbolic_cache.put("gains", key, gains)
    return gains


def derivation() -> dict[str, Any]:
    """The closed forms as text for the report: gains (sympy strings and LaTeX), the
    characteristic polynomial and the closed loop M(s).  Constant, so kept in
    :mod:`symbolic_cache` after the first derivation."""
    if (hit := symbolic_cache.get("derivation", "paper")) is not None:
        return hit
    sym = solve()
    text = {"gains": text_gains(), "latex": latex_gains(),
            "characteristic_polynomial": str(sym.char_poly), "closed_loop": str(sym.closed_loop)}
    symbolic_cache.put("derivation", "paper", text)
    return text


def latex_gains() -> dict[str, str]:
    """The closed forms as LaTeX strings, for the report."""
    return {name: _symbols().sp.latex(expr) for name, expr in solve().gains.items()}


def text_gains() -> dict[str, str]:
    """The closed forms as plain sympy strings, for the report."""
    return {name: _symbols().sp.sstr(expr) for name, expr in solve().gains.items()}
