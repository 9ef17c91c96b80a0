"""Polynomial expressions of a problem file (``"x1 + 0.1*x2"``): parsed once, with sympy, outside any hot loop.

Only numbers, the given variable names, ``+ - * / ^ **`` and parentheses are accepted, and the expansion is
bounded before it is computed (``MAX_DEGREE``, ``MAX_TERMS``), so that no text can run code or never finish.
Every error is an :class:`~nnsos.errors.InputError` naming the entry.
"""
from __future__ import annotations

import re
from typing import Any

import numpy as np

from nnsos.errors import InputError
from nnsos.poly.polynomial import Polynomial

_EXPR_OK = re.compile(r"^[\w\s.+\-*/^()]*$")
_TOKEN = re.compile(r"\d+\.?\d*(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?|[^\W\d]\w*|\*\*|[-+*/^()]")
MAX_DEGREE = 100  # of any expression in a problem file
MAX_TERMS = 100_000  # of its expansion


def parse_polynomial(text: Any, names: list[str], where: str) -> Polynomial:
    """Parse a polynomial expression in the given variable names (sympy, once, outside any hot loop)."""
    import sympy

    if isinstance(text, (int, float)) and not isinstance(text, bool):
        try:
            value = float(text)
        except OverflowError:
            value = float("inf")
        if not np.isfinite(value):
            raise InputError(f"{where}: expected a finite number, got {text!r:.60}")
        return Polynomial.constant(len(names), value)
    if not isinstance(text, str) or not text.strip() or not _EXPR_OK.match(text):
        raise InputError(f"{where}: expected a polynomial expression string, got {text!r}")
    tokens = _TOKEN.findall(text)
    if "".join(tokens) != "".join(text.split()):
        raise InputError(f"{where}: expected a polynomial expression string, got {text!r}")
    unknown = sorted({t for t in tokens if t[0].isalpha() or t[0] == "_"} - set(names))
    if unknown:
        raise InputError(f"{where}: unknown variable(s) {', '.join(unknown)} in {text!r}; known: {', '.join(names)}")
    symbols = {n: sympy.Symbol(n) for n in names}
    try:
        unevaluated = sympy.parse_expr(text.replace("^", "**"), local_dict=symbols, evaluate=False)
        _expansion_guard(unevaluated, text, names, where)
        expr = sympy.parse_expr(text.replace("^", "**"), local_dict=symbols, evaluate=True)
        poly = sympy.Poly(sympy.expand(expr), *symbols.values())
        terms = poly.terms()
        coefs = np.array([float(t[1]) for t in terms])
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - sympy raises many types for malformed text
        raise InputError(f"{where}: cannot parse {text!r} as a polynomial in {', '.join(names)} ({type(exc).__name__})") from None
    if not np.all(np.isfinite(coefs)):
        raise InputError(f"{where}: coefficients of {text!r} overflow to infinity")
    exps = np.array([t[0] for t in terms], dtype=np.int64).reshape(-1, len(names))
    return Polynomial.from_terms(exps, coefs, nvars=len(names))


def _expansion_guard(expr: Any, text: str, names: list[str], where: str) -> None:
    """Refuse, before expanding, powers that are not integer literals of at most ``MAX_DEGREE`` and expressions
    whose expansion could exceed degree ``MAX_DEGREE`` or ``MAX_TERMS`` terms (``x^9^9^9`` would never finish)."""
    import math

    import sympy

    def walk(e) -> tuple[int, int]:  # (degree bound, term-count bound)
        if e.is_Symbol:
            return 1, 1
        if e.is_Number:
            return 0, 1
        if e.is_Add or e.is_Mul:
            parts = [walk(a) for a in e.args]
            deg = max(d for d, _ in parts) if e.is_Add else sum(d for d, _ in parts)
            terms = sum(t for _, t in parts) if e.is_Add else math.prod(t for _, t in parts)
        elif e.is_Pow and isinstance(e.exp, sympy.Integer) and abs(int(e.exp)) <= MAX_DEGREE:
            (d, t), k = walk(e.base), int(e.exp)
            if d > 0 and k < 0:
                raise InputError(f"{where}: cannot parse {text!r} as a polynomial in {', '.join(names)} (negative power)")
            deg, terms = d * abs(k), math.comb(abs(k) + t - 1, abs(k)) if d else 1
        elif e.is_Pow:
            raise InputError(f"{where}: powers must be integer literals of at most {MAX_DEGREE}, "
                             f"got {str(e.exp)!r} in {text!r}")
        else:
            raise InputError(f"{where}: cannot parse {text!r} as a polynomial in {', '.join(names)} ({type(e).__name__})")
        if deg > MAX_DEGREE or terms > MAX_TERMS:
            raise InputError(f"{where}: {text!r} expands beyond degree {MAX_DEGREE} or {MAX_TERMS} terms")
        return deg, terms

    walk(expr)
