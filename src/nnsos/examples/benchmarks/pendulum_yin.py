"""The inverted pendulum of Yin, Seiler and Arcak (IEEE TAC 2021) with its published 2-32-32-1 controllers.

Plant (``data/pendulum-yin2021/README.md``; dt 0.02, g 10, m 0.15, l 0.5, mu 0.05), state ``[theta, w]``::

    theta+ = theta + dt w
    w+     = w + dt (g/l sin(theta) - mu/(m l^2) w + u/(m l^2))

with ``sin(theta)`` a lifting variable (the true sine, :class:`~nnsos.models.smooth.Sin`), and ``u = phi(x)`` the
network without biases (hidden activations tanh, ReLU or leaky ReLU, linear output). The leaky ReLU's slope is
0.6: ``tf.nn.leaky_relu(x, alpha=0.6)`` in ``pendulum_training/train_pg_f18_nobias_leaky_relu.py`` of the
source repository, the script that trained those weights.

The peer region is the quadratic-constraint ellipse of that work, computed in the same run by method ``iqc``
over the same symmetric box as Algorithm 1's cuts.
"""
from __future__ import annotations

import numpy as np

from nnsos.analysis.options import IQCOptions, SequentialOptions, Settings
from nnsos.examples.benchmarks import Peer, benchmark_problem, data_dir, direct_step
from nnsos.models.builders import plant_loop
from nnsos.models.networks import FeedForward
from nnsos.models.plant import PlantExpressions, PlantLift
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import Problem

DT, G, M, L, MU = 0.02, 10.0, 0.15, 0.5, 0.05
LEAKY_SLOPE = 0.6
ACTIVATIONS: dict[str, str | dict] = {"tanh32": "tanh", "relu32": "relu",
                                      "leaky_relu32": {"name": "leaky_relu", "slope": LEAKY_SLOPE}}
BOX = (np.array([-5.0, -9.0]), np.array([5.0, 9.0]))
"""The README's box, where the true loop converges: areas and figures."""
BOUNDS_BOX = (np.array([-1.25, -3.0]), np.array([1.25, 3.0]))
"""Box of the cuts (true tanh and sin) for Algorithm 1 and the iqc ellipse; both prove their region inside it.

It is 0.5 times ``[-2.5, 2.5] x [-6, 6]``: over that box and 0.6 times it the local sectors of the 64 tanh neurons
and of sin are too wide for any quadratic-constraint ellipse (iqc infeasible); at 0.5 iqc certifies an ellipse of
area 11.6 (measured; 7.5 at 0.4)."""


def plant() -> PlantExpressions:
    """The pendulum in ``[theta, w, u, s]`` with the lift ``s = sin(theta)``."""
    theta, w, u, s = Polynomial.variables(4)
    ml2 = M * L * L
    polys = [theta + w * DT, w + (s * (G / L) - w * (MU / ml2) + u * (1.0 / ml2)) * DT]
    return PlantExpressions(polys, [PlantLift("sin", {}, theta, "sin(theta)")], [], ["theta", "w"], ["u"])


def controller(variant: str = "tanh32") -> FeedForward:
    """The published 2-32-32-1 network of ``variant`` (``tanh32``, ``relu32``, ``leaky_relu32``)."""
    return FeedForward.from_csv_dir(data_dir("pendulum-yin2021") / variant, ACTIVATIONS[variant])


def problem(variant: str = "tanh32") -> Problem:
    """Algorithm 1 over :data:`BOUNDS_BOX`, compared with the ``iqc`` ellipse over the same box."""
    settings = Settings(sequential=SequentialOptions(bounds_box=BOUNDS_BOX, rel_tol=0.01, ls_tol=0.01,
                                                     time_budget_s=480.0),
                        iqc=IQCOptions(bounds_box=BOUNDS_BOX))
    name = "pendulum_yin" if variant == "tanh32" else f"pendulum_yin_{variant}"
    net = controller(variant)
    return benchmark_problem(name, plant_loop(plant(), net, name=name), BOX, settings,
                             Peer("quadratic-constraint ellipse (iqc)"), direct_step(plant(), net), compare=("iqc",))
