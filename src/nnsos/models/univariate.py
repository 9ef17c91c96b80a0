"""A plant nonlinearity of one variable lifted whole: ``univariate`` (``cos(v) / (5 - sin(v))``).

A product or quotient of non-polynomial factors of one state, such as the path-tracking plant's
``cos(theta_e) / (r / v - sin(theta_e))``, lifted factor by factor makes the successor map a product of lifting
variables (``cos * 1/(5 - sin)``), which multiplies the degree of every identity. Lifted as *one* function ``g`` of
that state it keeps the successor map affine in the lifts. :class:`Univariate` is that function: an expression in
``v`` of ``+ - * /``, integer powers, numbers and ``sin cos exp tanh sigmoid sqrt``, read once by a small parser
(Python's :mod:`ast`, a whitelist of nodes: no text can run code), evaluated by numpy for the forward pass and by
python-flint ``arb`` (balls and Taylor series) for the proofs of :mod:`nnsos.models.smooth_bounds`.

Its graph has no global constraint (nothing about ``g`` is known on all of R); its cuts over a pre-activation
interval are those of every :class:`~nnsos.models.smooth.SmoothActivation` (pinched sector, Taylor bounds, range),
exact at the equilibrium, so only methods that prove their region inside the cuts' box can use it. The parser
(:func:`nnsos.io.expressions.plant_from_sympy`) lifts such a product only after proving, factor by factor, that
its denominators are bounded away from zero for every real argument, so ``g`` is finite on all of R.
"""
from __future__ import annotations

import ast
from dataclasses import dataclass
from typing import Any, Callable, ClassVar

import numpy as np
from scipy.special import expit

from nnsos.errors import InputError
from nnsos.models.activations import ActivationGraph, register_activation
from nnsos.models.smooth import SmoothActivation, _widened
from nnsos.models.smooth_bounds import SmoothFunction, down, up

FUNCTIONS = ("sin", "cos", "exp", "tanh", "sigmoid", "sqrt")
_BINARY = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
           ast.Div: lambda a, b: a / b}


def _tanh_series(x: Any) -> Any:
    e2 = (2 * x).exp()
    return (e2 - 1) / (e2 + 1)


BACKENDS: dict[str, dict[str, Callable[[Any], Any]]] = {
    "numpy": {"sin": np.sin, "cos": np.cos, "exp": np.exp, "tanh": np.tanh, "sigmoid": expit, "sqrt": np.sqrt},
    "arb": {"sin": lambda x: x.sin(), "cos": lambda x: x.cos(), "exp": lambda x: x.exp(), "tanh": lambda x: x.tanh(),
            "sigmoid": lambda x: 1 / (1 + (-x).exp()), "sqrt": lambda x: x.sqrt()},
    "series": {"sin": lambda x: x.sin(), "cos": lambda x: x.cos(), "exp": lambda x: x.exp(), "tanh": _tanh_series,
               "sigmoid": lambda x: 1 / (1 + (-x).exp()), "sqrt": lambda x: x.sqrt()},
}
"""The elementary functions of each evaluation backend (arb series have no ``tanh``: it is written by ``exp``)."""


def parse_univariate(text: str) -> ast.expr:
    """The syntax tree of an expression in ``v``, checked against the whitelist (an :class:`InputError` else)."""
    try:
        tree = ast.parse(text, mode="eval").body
    except SyntaxError:
        raise InputError(f"univariate.expr: cannot parse {text!r}") from None
    for node in ast.walk(tree):
        ok = (isinstance(node, (ast.BinOp, ast.UnaryOp, ast.operator, ast.unaryop, ast.Load))
              or (isinstance(node, ast.Constant) and isinstance(node.value, (int, float))
                  and not isinstance(node.value, bool))
              or (isinstance(node, ast.Name) and (node.id == "v" or node.id in FUNCTIONS))
              or (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in FUNCTIONS
                  and len(node.args) == 1 and not node.keywords))
        if isinstance(node, ast.BinOp) and not (type(node.op) in _BINARY or (
                isinstance(node.op, ast.Pow) and isinstance(node.right, ast.Constant)
                and isinstance(node.right.value, int) and 0 <= node.right.value <= 100)):
            ok = False
        if isinstance(node, ast.UnaryOp) and not isinstance(node.op, (ast.USub, ast.UAdd)):
            ok = False
        if not ok:
            raise InputError(f"univariate.expr: {text!r} may only use v, numbers, + - * /, integer powers and "
                             f"{', '.join(FUNCTIONS)} (found {type(node).__name__})")
    return tree


def evaluate(node: ast.expr, v: Any, backend: str) -> Any:
    """The expression's value at ``v`` (an array, an arb ball or an arb series) with the backend's functions."""
    funcs = BACKENDS[backend]
    if isinstance(node, ast.Constant):
        assert isinstance(node.value, (int, float))  # the whitelist of parse_univariate
        return float(node.value)
    if isinstance(node, ast.Name):
        return v
    if isinstance(node, ast.UnaryOp):
        inner = evaluate(node.operand, v, backend)
        return -inner if isinstance(node.op, ast.USub) else inner
    if isinstance(node, ast.Call):
        assert isinstance(node.func, ast.Name)
        return funcs[node.func.id](evaluate(node.args[0], v, backend))
    assert isinstance(node, ast.BinOp)
    left = evaluate(node.left, v, backend)
    if isinstance(node.op, ast.Pow):
        assert isinstance(node.right, ast.Constant) and isinstance(node.right.value, int)
        out = 1.0 + 0.0 * left
        for _ in range(int(node.right.value)):
            out = out * left
        return out
    return _BINARY[type(node.op)](left, evaluate(node.right, v, backend))


_FUNCTIONS: dict[str, SmoothFunction] = {}


def smooth_function(text: str) -> SmoothFunction:
    """The arb forms of an expression, one object per text (so that the proven constants are cached per text)."""
    if text not in _FUNCTIONS:
        tree = parse_univariate(text)
        _FUNCTIONS[text] = SmoothFunction(f"univariate({text})", lambda x: evaluate(tree, x, "arb"),
                                          lambda s: evaluate(tree, s, "series"), monotone=0)
    return _FUNCTIONS[text]


@register_activation
@dataclass
class Univariate(SmoothActivation):
    """``y = g(v)`` for the expression ``expr`` in ``v`` (module docstring): no global constraint, the cuts of a
    :class:`~nnsos.models.smooth.SmoothActivation` over a box."""

    expr: str = "v"
    name: ClassVar[str] = "univariate"

    def __post_init__(self) -> None:
        if not isinstance(self.expr, str):
            raise InputError(f"univariate.expr: expected an expression string in v, got {self.expr!r}")
        self._tree = parse_univariate(self.expr)
        self._fn = smooth_function(self.expr)

    @property
    def smooth(self) -> SmoothFunction:
        return self._fn

    def __reduce__(self) -> tuple:
        """Pickled by its expression (the arb forms are closures, rebuilt on unpickling: worker processes)."""
        return (Univariate, (self.expr,))

    def forward(self, v):
        with np.errstate(all="ignore"):
            v = np.asarray(v, dtype=float)
            return np.asarray(evaluate(self._tree, v, "numpy"), dtype=float) + 0.0 * v  # constants broadcast

    def derivative(self, v):
        v = np.asarray(v, dtype=float)
        h = 1e-6 * (1.0 + np.abs(v))
        return (self.forward(v + h) - self.forward(v - h)) / (2 * h)

    def graph(self, v, y, aux):
        return ActivationGraph([], [])

    def cuts(self, v, y, lo, hi):
        k = self.domain_constants(lo, hi, v.coefficient([0] * v.nvars))
        if not all(np.isfinite(c) for pair in (k.chord, k.remainder, k.output) for c in pair):
            raise InputError(f"univariate {self.expr!r}: no finite enclosure on [{lo:g}, {hi:g}] (a singular point?)")
        return super().cuts(v, y, lo, hi)

    def output_range(self, lo, hi):
        from flint import arb

        lo, hi = np.atleast_1d(np.asarray(lo, dtype=float)), np.atleast_1d(np.asarray(hi, dtype=float))
        low, high = np.empty_like(lo), np.empty_like(hi)
        for k, (a, b) in enumerate(zip(lo, hi)):
            ball = self._fn.point(arb(float(a)).union(arb(float(b))))
            if not ball.is_finite():
                raise InputError(f"univariate {self.expr!r} is not finite on [{a:g}, {b:g}]")
            low[k], high[k] = down(ball), up(ball)
        return _widened(low, high)

    def params(self):
        return {"expr": self.expr}
