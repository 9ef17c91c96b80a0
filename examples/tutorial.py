"""Tutorial: from a PyTorch controller to a plotted, independently checked certificate.

Run it with ``.venv/bin/python examples/tutorial.py [output folder]`` (about a minute on two cores). It

1. trains a small tanh network to imitate a saturated LQR controller of an inverted pendulum,
2. states the pendulum in sympy (``sin`` is lifted exactly, its enclosure is exact at the equilibrium),
3. verifies the closed loop with Algorithm 1 of the paper, which also checks the certificate independently,
4. plots the certified region of attraction and saves ``result.json``, ``report.md`` and the figures,
5. re-checks the saved certificate from scratch, as ``nnsos check`` does.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import scipy.linalg
import sympy as sp
import torch

import nnsos

# -- 1. the plant: an inverted pendulum, Euler-discretised with step 0.05 s, torque limited to |u| <= 2 -------------
DT, G, DAMPING, GAIN, U_MAX = 0.05, 9.81, 0.5, 10.0, 2.0
theta, omega, u = sp.symbols("theta omega u")
plant = nnsos.Plant.from_sympy([theta + DT * omega, omega + DT * (G * sp.sin(theta) - DAMPING * omega + GAIN * u)],
                               states=[theta, omega], inputs=[u], input_saturation=(-U_MAX, U_MAX))

# -- 2. a controller: a tanh network trained to imitate the LQR gain of the linearised pendulum -----------------
A = np.array([[1.0, DT], [DT * G, 1.0 - DT * DAMPING]])
B = np.array([[0.0], [DT * GAIN]])
P = scipy.linalg.solve_discrete_are(A, B, np.eye(2), np.eye(1))
K = np.linalg.solve(np.eye(1) + B.T @ P @ B, B.T @ P @ A)          # u = -K x

torch.manual_seed(0)
# without biases, tanh(0) = 0 makes x = 0 an equilibrium of the closed loop exactly
net = torch.nn.Sequential(torch.nn.Linear(2, 8, bias=False), torch.nn.Tanh(), torch.nn.Linear(8, 1, bias=False))
x_train = torch.empty(4000, 2).uniform_(-1.0, 1.0) * torch.tensor([1.0, 2.0])
u_train = torch.clamp(-x_train @ torch.tensor(K.T, dtype=torch.float32), -U_MAX, U_MAX)
opt = torch.optim.Adam(net.parameters(), lr=1e-2)
for _ in range(600):
    opt.zero_grad()
    loss = torch.mean((net(x_train) - u_train) ** 2)
    loss.backward()
    opt.step()
print(f"imitation loss {loss.item():.2e}")

# -- 3. verify: Algorithm 1 grows a certified region inside the box -----------------------------------------------
loop = nnsos.Loop(plant, nnsos.Controller.from_torch(net), name="tutorial_pendulum")
box = [[-1.0, 1.0], [-2.0, 2.0]]  # the states of interest; tanh's local enclosures are proven over it
result = nnsos.verify(loop, "sequential", box=box, sequential={"bounds_box": box, "max_iter": 4})
print(result.verdict, "-", result.reason)
print("V =", result.V)
print("region:", result.region)

# -- 4. look at it and keep it ----------------------------------------------------------------------------------
out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("results/tutorial")
out.mkdir(parents=True, exist_ok=True)
result.plot().savefig(out / "tutorial_region.png", dpi=120)
print("wrote", result.save(out))

# -- 5. re-check the certificate from scratch (what `nnsos check results/tutorial/result.json` does) -------------
report = result.check(samples=5000)
print("independent re-check:", report["verdict"], "-", report["reason"])
