"""Known-unstable loops must never be certified, by any method."""
from __future__ import annotations

import numpy as np
import pytest

from nnsos.models.activations import ReLU
from nnsos.models.builders import feedforward_loop
from nnsos.models.networks import FeedForward, Layer
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import METHODS, Problem, run_method


def relu_loop_unstable() -> Problem:
    """x+ = A x + B u with a ReLU net whose closed-loop linearisation has spectral radius > 1."""
    x1, x2, u = Polynomial.variables(3)
    plant = [x1 + 0.1 * x2, 1.05 * x2 + 0.1 * u]
    w1 = np.array([[1.0, 0.5], [-1.0, -0.5], [0.3, 1.0], [-0.3, -1.0]])
    b1 = np.array([0.1, 0.1, 0.2, 0.2])
    w2 = np.array([[1.0, -1.0, 1.5, -1.5]])  # positive feedback: destabilising
    ctrl = FeedForward([Layer(w1, b1, (ReLU(),) * 4), Layer.build("out", w2, -w2 @ np.maximum(b1, 0))])
    loop = feedforward_loop(plant, ctrl, ["x1", "x2"])
    q = [0.25 - x1 * x1 - x2 * x2]
    return Problem("unstable_relu", loop, "global", [Polynomial.from_terms(qq.exps[:, :2], qq.coefs, 2) for qq in q],
                   (np.array([-1.0, -1.0]), np.array([1.0, 1.0])), {"local": {"sublevel": "fixed"}})


def linear_unstable() -> Problem:
    x1, x2 = Polynomial.variables(2)
    from nnsos.models.loop import NeuralLoop

    loop = NeuralLoop(np.zeros((0, 2)), np.zeros((0, 0)), np.zeros(0), [], [1.02 * x1 + 0.1 * x2, 0.9 * x2], ["x1", "x2"])
    return Problem("unstable_linear", loop, "global", [0.25 - x1 * x1 - x2 * x2],
                   (np.array([-1.0, -1.0]), np.array([1.0, 1.0])))


def test_relu_loop_linearisation_is_unstable():
    a = relu_loop_unstable().loop.linearization()
    assert max(abs(np.linalg.eigvals(a))) > 1.0


@pytest.mark.parametrize("make", [relu_loop_unstable, linear_unstable])
@pytest.mark.parametrize("method", METHODS)
def test_unstable_never_certified(make, method):
    r = run_method(make(), method)
    assert r.verdict == "not_certified", (method, r.reason)
