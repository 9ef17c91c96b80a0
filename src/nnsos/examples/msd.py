"""The paper's implicit mass-spring-damper example (section "Implicit Mass-Spring-Damper System").

``m q'' = -k q - d2 lambda_tanh(d1 q') + sat(u)``, backward Euler with ``Ts = 0.05`` (``x+ = x + Ts f(x+, u+)``),
controller ``u(x) = lambda_sp(K_hat x + 1) - lambda_sp(K_hat x - 1) - 1`` with ``K_hat = 2 sqrt(c_sp + 1/4) K``
and the paper's LQR gain ``K = -[0.0714, 0.742]``, ``c_sp = ln(2)^2``, ``c_tanh = 1``. The loop is the
paper's five-neuron implicit network (two identity neurons for ``x+``, one tanh approximation, two softplus
approximations) with ``F(x, w) = [w1, w2]``. Since ``u`` lies in ``[-1, 1]`` the saturation is inactive.
"""
from __future__ import annotations

import numpy as np

from nnsos.models.activations import Identity, SoftplusApprox, TanhApprox
from nnsos.models.loop import NeuralLoop
from nnsos.poly.polynomial import Polynomial

PARAMS = {"m": 1.0, "k": 0.5, "d1": 0.1, "d2": 0.5, "c_tanh": 1.0, "Ts": 0.05, "c_sp": float(np.log(2.0) ** 2),
          "K": [-0.0714, -0.742]}


def build(params: dict | None = None) -> NeuralLoop:
    """The closed loop as a :class:`NeuralLoop` (the paper's D11, biases and activations)."""
    p = {**PARAMS, **(params or {})}
    m, k, d1, d2, ts = p["m"], p["k"], p["d1"], p["d2"], p["Ts"]
    khat = 2.0 * np.sqrt(p["c_sp"] + 0.25) * np.asarray(p["K"], dtype=float)
    c = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    d = np.array([
        [0.0, ts, 0.0, 0.0, 0.0],
        [-ts * k / m, 0.0, -ts * d2 / m, ts / m, -ts / m],
        [0.0, d1, 0.0, 0.0, 0.0],
        [khat[0], khat[1], 0.0, 0.0, 0.0],
        [khat[0], khat[1], 0.0, 0.0, 0.0],
    ])
    b = np.array([0.0, -ts / m, 0.0, 1.0, -1.0])
    acts = [Identity(), Identity(), TanhApprox(p["c_tanh"]), SoftplusApprox(p["c_sp"]), SoftplusApprox(p["c_sp"])]
    xw = Polynomial.variables(7)
    return NeuralLoop(c, d, b, acts, [xw[2], xw[3]], ["q", "qdot"], ["x1p", "x2p", "a", "s1", "s2"], name="msd")


def control(loop: NeuralLoop, x: np.ndarray) -> np.ndarray:
    """The controller's output ``u = w4 - w5 - 1`` along the loop (applied at the successor state)."""
    w = loop.neurons(x)
    return w[:, 3] - w[:, 4] - 1.0
