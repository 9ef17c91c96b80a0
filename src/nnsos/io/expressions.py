"""Expressions of a problem file, parsed once, with sympy, outside any hot loop.

* :func:`parse_polynomial` -- a polynomial (``"x1 + 0.1*x2"``): numbers, the given variable names,
  ``+ - * / ^ **`` and parentheses;
* :func:`parse_plant` -- plant dynamics that may also use :data:`FUNCTIONS` and quotients
  (``"w + 0.02*(20*sin(theta) - 2.667*w + 26.67*u)"``), brought into lifted polynomial form
  (:class:`~nnsos.models.plant.PlantExpressions`) by :func:`plant_from_sympy`, which is also the code API.

Lifting (:func:`plant_from_sympy`): every distinct non-polynomial sub-expression, innermost first, becomes one
lifting variable ``s_k``: ``f(a)`` for ``f`` in :data:`FUNCTIONS` (``a`` affine in the states, inputs and
earlier lifts), ``1/d`` (``reciprocal``, ``d`` affine and provably bounded away from zero for all states and
inputs) and ``sqrt(a)`` (``a`` provably positive); the proofs are ball arithmetic
(:func:`~nnsos.models.plant.lift_ranges`). Each ``sin(a)``/``cos(a)`` pair adds the relation ``s^2 + c^2 = 1``.
With ``lift_products`` (problem entry ``plant.lift_products: true``) a product of a number and two or more factors
of one and the same state or input, one of them not polynomial (``cos(t)/(5 - sin(t))``, ``t*sin(t)``), is lifted
whole as one ``univariate`` function of that variable (:mod:`nnsos.models.univariate`), so that the successor map
stays affine in the lifts (smaller programs for the methods with box cuts; its enclosure holds only over a box,
while factor-by-factor lifts keep exact global relations such as ``r d = 1``); its denominators are proven first.

No text can run code or never finish: a token check comes before sympy sees the text, and the expansion is
bounded before it is computed (``MAX_DEGREE``, ``MAX_TERMS``). Every error is an
:class:`~nnsos.errors.InputError` naming the entry.
"""
from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

import numpy as np

from nnsos.errors import InputError
from nnsos.models.plant import (Interval, PlantExpressions, PlantLift, affine_range, lift_range, proven_params)
from nnsos.poly.polynomial import Polynomial

_EXPR_OK = re.compile(r"^[\w\s.+\-*/^()]*$")
_TOKEN = re.compile(r"\d+\.?\d*(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?|[^\W\d]\w*|\*\*|[-+*/^()]")
MAX_DEGREE = 100  # of any expression in a problem file
MAX_TERMS = 100_000  # of its expansion
FUNCTIONS = ("sin", "cos", "tanh", "exp", "sigmoid", "sqrt")
"""The functions a plant expression may use (``sigmoid`` is the logistic function ``1 / (1 + exp(-a))``)."""


def parse_polynomial(text: Any, names: list[str], where: str) -> Polynomial:
    """Parse a polynomial expression in the given variable names (sympy, once, outside any hot loop)."""
    import sympy

    value = _number(text, where)
    if value is not None:
        return Polynomial.constant(len(names), value)
    _check_tokens(text, names, (), where)
    symbols = {n: sympy.Symbol(n) for n in names}
    try:
        _expansion_guard(sympy.parse_expr(text.replace("^", "**"), local_dict=symbols, evaluate=False), text, names,
                         where, lifted=False)
        return _to_polynomial(sympy.parse_expr(text.replace("^", "**"), local_dict=symbols), list(symbols.values()),
                              text, where)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - sympy raises many types for malformed text
        raise InputError(f"{where}: cannot parse {text!r} as a polynomial in {', '.join(names)} "
                         f"({type(exc).__name__})") from None


def parse_plant(texts: list, states: list[str], inputs: list[str], where: str = "plant.dynamics",
                lift_products: bool = False) -> PlantExpressions:
    """Parse plant dynamics (one expression per state, numbers allowed) into lifted polynomial form.

    Parameters
    ----------
    texts
        One expression per state: the successor ``x+_i`` as text in the states, the inputs, ``+ - * / ^ **``,
        parentheses and the functions :data:`FUNCTIONS`.
    states, inputs
        The variable names.
    where
        The entry, for messages (``plant.dynamics[i]``).
    lift_products
        Lift a one-variable product of non-polynomial factors whole (``univariate``, module docstring).

    Returns
    -------
    PlantExpressions
        See :func:`plant_from_sympy`; a polynomial text gives no lifts and the polynomial
        :func:`parse_polynomial` gives.
    """
    import sympy

    names = list(states) + list(inputs)
    local = {**{f: getattr(sympy, f) for f in FUNCTIONS if f != "sigmoid"}, "sigmoid": sympy.Function("sigmoid"),
             **{n: sympy.Symbol(n) for n in names}}
    exprs = []
    for i, text in enumerate(texts):
        entry = f"{where}[{i}]"
        value = _number(text, entry)
        if value is not None:
            exprs.append(sympy.Float(value))
            continue
        _check_tokens(text, names, FUNCTIONS, entry)
        try:
            _expansion_guard(sympy.parse_expr(text.replace("^", "**"), local_dict=local, evaluate=False), text, names,
                             entry, lifted=True)
            exprs.append(sympy.parse_expr(text.replace("^", "**"), local_dict=local))
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - sympy raises many types for malformed text
            raise InputError(f"{entry}: cannot parse {text!r} ({type(exc).__name__})") from None
    return plant_from_sympy(exprs, states, inputs, where, lift_products)


def plant_from_sympy(exprs: list, states: list[str], inputs: list[str], where: str = "plant.dynamics",
                     lift_products: bool = False) -> PlantExpressions:
    """Lifted polynomial form of plant dynamics given as sympy expressions.

    Parameters
    ----------
    exprs
        One sympy expression (or number) per state, in symbols named like the states and inputs, using
        ``+ - * /``, integer powers and :data:`FUNCTIONS` (``sigmoid`` as ``sympy.Function("sigmoid")``).
    states, inputs
        The variable names.
    where
        The entry, for messages.
    lift_products
        Lift a one-variable product of non-polynomial factors whole (``univariate``, module docstring).

    Returns
    -------
    PlantExpressions
        ``polys`` in ``[states, inputs, lifts]``, the lifts (innermost first, one per distinct sub-expression)
        and the ``sin^2 + cos^2 - 1`` relations.
    """
    import sympy

    lifter = _Lifter(list(states), list(inputs), lift_products)
    bodies = [lifter.guarded(lambda e, entry: lifter.body(sympy.sympify(e), entry), e, f"{where}[{i}]")
              for i, e in enumerate(exprs)]
    symbols = lifter.symbols()
    nv = len(symbols)
    polys = [lifter.guarded(lambda b, entry: _to_polynomial(b, symbols, str(e), entry), b, f"{where}[{i}]")
             for i, (b, e) in enumerate(zip(bodies, exprs))]
    lifts = [PlantLift(lf.function, lf.params, lf.arg.embed(nv, list(range(lf.arg.nvars))), lf.text)
             for lf in lifter.lifts]
    zv = Polynomial.variables(nv)
    n_free = len(states) + len(inputs)
    relations = [zv[n_free + k] ** 2 + zv[n_free + lifter.keys[("cos", arg)]] ** 2 - 1.0
                 for (fn, arg), k in lifter.keys.items() if fn == "sin" and ("cos", arg) in lifter.keys]
    return PlantExpressions(polys, lifts, relations, list(states), list(inputs))


class _Lifter:
    """Replaces non-polynomial sub-expressions by lifting symbols, bottom-up, one per distinct sub-expression."""

    def __init__(self, states: list[str], inputs: list[str], lift_products: bool = False) -> None:
        import sympy

        self.lift_products = lift_products
        self.by_name = {n: sympy.Symbol(n) for n in states + inputs}
        self.n_free = len(self.by_name)
        self.keys: dict[tuple[str, Any], int] = {}  # (function, expanded argument) -> lift index
        self.lifts: list[PlantLift] = []  # arguments in the variables at their creation
        self.dummies: list[Any] = []
        self.ranges: list[Interval] = []

    def symbols(self) -> list:
        """The states', inputs' and lifts' symbols, in this order (the variables of the polynomials)."""
        return list(self.by_name.values()) + self.dummies

    @staticmethod
    def guarded(fn: Callable[[Any, str], Any], expr: Any, entry: str) -> Any:
        """``fn(expr, entry)``, with what sympy raises on an odd expression turned into an :class:`InputError`."""
        try:
            return fn(expr, entry)
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - sympy raises many types for odd expressions
            raise InputError(f"{entry}: cannot read {str(expr)[:80]!r} as a plant expression "
                             f"({type(exc).__name__})") from None

    def body(self, expr: Any, where: str) -> Any:
        """One plant expression in the states' and inputs' symbols, rewritten in :meth:`symbols` and guarded."""
        expr = expr.xreplace({s: self.by_name[s.name] for s in expr.free_symbols if s.name in self.by_name})
        unknown = sorted({s.name for s in expr.free_symbols} - set(self.by_name))
        if unknown:
            raise InputError(f"{where}: unknown variable(s) {', '.join(unknown)}; known: {', '.join(self.by_name)}")
        out = self.rewrite(expr, where)
        _expansion_guard(out, str(expr), [str(s) for s in self.symbols()], where, lifted=False)
        return out

    def rewrite(self, e: Any, where: str) -> Any:
        """``e`` with every non-polynomial part replaced by a lifting symbol (a polynomial in :meth:`symbols`)."""
        import sympy

        if e.is_Symbol or e.is_Rational or e.is_Float:  # a number's size is checked with the coefficients
            return e
        if e.is_number:  # sqrt(2), sin(1), but also I, zoo, nan
            value = float(e.evalf()) if e.is_extended_real and e.is_finite else float("nan")
            if not np.isfinite(value):
                raise InputError(f"{where}: the constant {e} is not a finite real number")
            return sympy.Float(value)
        if e.is_Mul and self.lift_products and self.one_variable_product(e):
            return self.lift_univariate(e, where)
        if e.is_Add or e.is_Mul:
            return e.func(*[self.rewrite(a, where) for a in e.args])
        if e.is_Pow:
            exp = e.exp
            if not exp.is_Rational or exp.q not in (1, 2):
                raise InputError(f"{where}: powers must be integers or square roots (sqrt), got {e}")
            base, original = self.rewrite(e.base, where), e.base
            if exp.q == 2:
                base = self.lift("sqrt", base, original, where, f"sqrt({original})")
                original = sympy.sqrt(original)
            if exp.p < 0:
                base = self.lift("reciprocal", base, original, where, f"1/({original})")
            return base ** abs(int(exp.p))
        name = type(e).__name__
        if name in FUNCTIONS and len(e.args) == 1:
            return self.lift(name, self.rewrite(e.args[0], where), e.args[0], where, str(e))
        raise InputError(f"{where}: cannot read {e} ({type(e).__name__}); accepted functions: "
                         f"{', '.join(FUNCTIONS)}")

    def one_variable_product(self, e: Any) -> bool:
        """``e`` is a product of a number and at least two factors of one and the same state or input, at least one
        of them not polynomial (``cos(t) / (5 - sin(t))``, ``t sin(t)``): it is lifted whole (``univariate``)."""
        factors = [a for a in e.args if not a.is_number]
        syms = e.free_symbols
        return (len(factors) >= 2 and len(syms) == 1 and next(iter(syms)).name in self.by_name
                and any(not a.is_polynomial(*syms) for a in factors))

    def lift_univariate(self, e: Any, where: str) -> Any:
        """The lifting symbol of the one-variable product ``e`` as ``univariate`` of its variable, once its factors'
        denominators and square roots are proven away from their singular points for every real argument (the
        factor-by-factor lifting of a scratch lifter does that), so that it is finite on all of R."""
        import sympy

        (sym,) = e.free_symbols
        scratch = _Lifter(list(self.by_name), [])
        for factor in e.args:
            scratch.rewrite(factor, where)
        text = str(e.xreplace({sym: sympy.Symbol("v")}))
        return self.lift("univariate", sym, sym, where, str(e), {"expr": text})

    def lift(self, function: str, arg: Any, original: Any, where: str, text: str, extra: dict | None = None) -> Any:
        """The lifting symbol of ``function(arg)`` (``arg`` already rewritten), created on first use."""
        import sympy

        _expansion_guard(arg, text, [str(s) for s in self.symbols()], where, lifted=False)
        key = (function + (f":{extra['expr']}" if extra else ""), sympy.expand(arg))
        if key in self.keys:
            return self.dummies[self.keys[key]]
        poly = _to_polynomial(key[1], self.symbols(), text, where)
        what = "the denominator" if function == "reciprocal" else f"the argument of {function}"
        if poly.degree > 1:
            raise InputError(f"{where}: {what} must be affine in the states, inputs and lifted functions; "
                             f"got {original}")
        arg_range = affine_range(poly, self.n_free, self.ranges)
        params = proven_params(function, arg_range)
        if params is None and function == "reciprocal":
            raise InputError(f"{where}: cannot prove that the denominator {original} is bounded away from zero for "
                             f"all states and inputs (its range contains 0)")
        if params is None:
            raise InputError(f"{where}: sqrt argument must be provably positive for all states and inputs; cannot "
                             f"prove {original} >= c > 0 (its range is [{arg_range.lo:g}, {arg_range.hi:g}])")
        self.keys[key] = len(self.lifts)
        self.lifts.append(PlantLift(function, {**params, **(extra or {})}, poly, text))
        self.ranges.append(lift_range(function, arg_range))
        self.dummies.append(sympy.Dummy(f"s{len(self.dummies) + 1}"))
        return self.dummies[-1]


def _number(text: Any, where: str) -> float | None:
    """A finite number given as a number (not a string), else ``None``."""
    if not isinstance(text, (int, float)) or isinstance(text, bool):
        return None
    try:
        value = float(text)
    except OverflowError:
        value = float("inf")
    if not np.isfinite(value):
        raise InputError(f"{where}: expected a finite number, got {text!r:.60}")
    return value


def _check_tokens(text: Any, names: list[str], functions: tuple[str, ...], where: str) -> None:
    """The text is made only of numbers, ``names``, ``functions``, operators and parentheses."""
    allowed = f" (functions allowed: {', '.join(functions)})" if functions else ""
    if not isinstance(text, str) or not text.strip() or not _EXPR_OK.match(text):
        raise InputError(f"{where}: expected a polynomial expression string{allowed}, got {text!r}")
    tokens = _TOKEN.findall(text)
    if "".join(tokens) != "".join(text.split()):
        raise InputError(f"{where}: expected a polynomial expression string{allowed}, got {text!r}")
    unknown = sorted({t for t in tokens if t[0].isalpha() or t[0] == "_"} - set(names) - set(functions))
    if unknown:
        accepted = f"; accepted functions: {', '.join(functions)}" if functions else ""
        raise InputError(f"{where}: unknown variable(s) {', '.join(unknown)} in {text!r}; known: {', '.join(names)}"
                         f"{accepted}")


def _to_polynomial(expr: Any, symbols: list, text: str, where: str) -> Polynomial:
    """A sympy polynomial expression in ``symbols`` as a :class:`Polynomial` (float coefficients)."""
    import sympy

    terms = sympy.Poly(sympy.expand(expr), *symbols).terms()
    coefs = np.array([float(t[1]) for t in terms])
    if not np.all(np.isfinite(coefs)):
        raise InputError(f"{where}: coefficients of {text!r} overflow to infinity")
    exps = np.array([t[0] for t in terms], dtype=np.int64).reshape(-1, len(symbols))
    return Polynomial.from_terms(exps, coefs, nvars=len(symbols))


def _expansion_guard(expr: Any, text: str, names: list[str], where: str, lifted: bool) -> None:
    """Refuse, before expanding, powers that are not integer literals of at most ``MAX_DEGREE`` and expressions
    whose expansion could exceed degree ``MAX_DEGREE`` or ``MAX_TERMS`` terms (``x^9^9^9`` would never finish).

    With ``lifted``, the functions of :data:`FUNCTIONS`, negative powers and square roots count as one lifting
    variable each (their arguments are guarded in turn).
    """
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
        elif lifted and e.is_Pow and e.exp == sympy.Rational(1, 2):
            walk(e.base)
            deg, terms = 1, 1
        elif e.is_Pow and isinstance(e.exp, sympy.Integer) and abs(int(e.exp)) <= MAX_DEGREE:
            (d, t), k = walk(e.base), int(e.exp)
            if d > 0 and k < 0 and not lifted:
                raise InputError(f"{where}: cannot parse {text!r} as a polynomial in {', '.join(names)} (negative power)")
            # a negative power of a non-constant base is one lifting variable (reciprocal) to the power -k
            deg, terms = (d * k, math.comb(k + t - 1, k) if d else 1) if k >= 0 else (-k if d else 0, 1)
        elif e.is_Pow:
            raise InputError(f"{where}: powers must be integer literals of at most {MAX_DEGREE}, "
                             f"got {str(e.exp)!r} in {text!r}")
        elif lifted and type(e).__name__ in FUNCTIONS and len(e.args) == 1:
            walk(e.args[0])
            deg, terms = 1, 1
        else:
            raise InputError(f"{where}: cannot parse {text!r} as a polynomial in {', '.join(names)} ({type(e).__name__})")
        if deg > MAX_DEGREE or terms > MAX_TERMS:
            raise InputError(f"{where}: {text!r} expands beyond degree {MAX_DEGREE} or {MAX_TERMS} terms")
        return deg, terms

    walk(expr)
