"""The paper's Example 1 (``exmp:CounterexampleLAS``): ``x+ = 2x`` over ``Q = {x : x^2 <= 1/4}``.

The loop is trivially unstable, yet the local SDP ``eq:SDPFormulationLocalAsymptoticStability`` is feasible,
e.g. with ``V(x) = (x - 2)^2 (x + 2)^2 / 5`` and ``sigma^{Delta V}_ineq = x^4``, whose identity
``eq:CounterexampleLASLyapunovDecrease`` has the explicit SOS decomposition given in the paper
(:func:`paper_identity`). No method may certify this loop.
"""
from __future__ import annotations

import numpy as np

from nnsos.models.loop import NeuralLoop
from nnsos.poly.polynomial import Polynomial

Q_BOUND = 0.25


def build() -> NeuralLoop:
    """``x+ = 2x`` as a loop without neurons."""
    (x,) = Polynomial.variables(1)
    return NeuralLoop(np.zeros((0, 1)), np.zeros((0, 0)), np.zeros(0), [], [2.0 * x], ["x"], name="counterexample")


def region() -> list[Polynomial]:
    """``q(x) = 1/4 - x^2``."""
    (x,) = Polynomial.variables(1)
    return [Q_BOUND - x * x]


def paper_lyapunov() -> Polynomial:
    """``V(x) = (x - 2)^2 (x + 2)^2 / 5``: a local maximum at the origin."""
    (x,) = Polynomial.variables(1)
    return (x - 2) ** 2 * (x + 2) ** 2 / 5


def paper_identity() -> tuple[Polynomial, Polynomial]:
    """Left-hand side of eq:CounterexampleLASLyapunovDecrease and the paper's SOS decomposition of it."""
    (x,) = Polynomial.variables(1)
    v = paper_lyapunov()
    lhs = v - v.compose([2.0 * x]) - x * x - x ** 4 * region()[0]
    sos = ((np.sqrt(95 / 25) * x - np.sqrt(4655 / 5776) * x ** 3) ** 2 + (0.5 * x * x) ** 2
           + (np.sqrt(1121 / 5776) * x ** 3) ** 2)
    return lhs, sos
