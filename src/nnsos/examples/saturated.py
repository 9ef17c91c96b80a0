"""Saturated linear loops that are locally but not globally stable, with independently known regions of attraction.

* ``sat1d``: ``x+ = 1.5 x - sat(x)``. On ``|x| <= 1`` this is ``x+ = x/2``; for ``x > 1`` it is ``x+ = 1.5 x - 1``
  with the unstable fixed point ``x = 2``. The region of attraction is exactly ``(-2, 2)``.
* ``sat_lqr``: the paper's open-loop-unstable plant ``x+ = A x + B sat(K x)`` (``A = [[1, 0.1], [0, 1.05]]``,
  ``B = [0, 0.1]``) with its LQR gain for ``Q = 5 I``, ``R = 1``; no controller can make it globally stable
  (``|x2| >= 2`` is invariant). Its region of attraction is computed by simulation
  (:func:`nnsos.check.simulation.empirical_roa`).
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as la

from nnsos.models.activations import Saturation
from nnsos.models.loop import NeuralLoop
from nnsos.poly.polynomial import Polynomial

A = np.array([[1.0, 0.1], [0.0, 1.05]])
B = np.array([[0.0], [0.1]])


def sat1d() -> NeuralLoop:
    """``x+ = 1.5 x - sat(x)``; region of attraction ``(-2, 2)``."""
    x, w = Polynomial.variables(2)
    return NeuralLoop(np.array([[1.0]]), np.zeros((1, 1)), np.zeros(1), [Saturation(-1, 1)], [1.5 * x - w], ["x"],
                      ["sat"], name="sat1d")


def lqr_gain(q: float = 5.0, r: float = 1.0) -> np.ndarray:
    """Discrete LQR gain ``K`` (``u = K x``) of the paper's plant."""
    p = la.solve_discrete_are(A, B, q * np.eye(2), r * np.eye(1))
    return -np.linalg.solve(r * np.eye(1) + B.T @ p @ B, B.T @ p @ A)


def sat_lqr() -> NeuralLoop:
    """``x+ = A x + B sat(K x)`` with the LQR gain."""
    k = lqr_gain()
    x1, x2, w = Polynomial.variables(3)
    f = [x1 + 0.1 * x2, 1.05 * x2 + 0.1 * w]
    return NeuralLoop(k, np.zeros((1, 1)), np.zeros(1), [Saturation(-1, 1)], f, ["x1", "x2"], ["sat_u"], name="sat_lqr")
