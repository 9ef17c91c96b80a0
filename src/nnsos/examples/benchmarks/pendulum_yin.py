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
from nnsos.analysis.sequential_sdp import FAMILIES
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


IQC_START = {"start": "iqc", "alpha0": 0.9, "delta_alpha": 0.1}
"""Algorithm 1 from the ``iqc`` ellipse ``{x^T P x <= 1}`` of its box, its levels on that ellipse's scale."""
KINK_PAIRS = {"families": FAMILIES + ("g_pairs",), "pair_degree": 2, "pairs_keep": 512}
"""The products ``g_i g_j`` of the linear inequalities with a non-negative constant each: the quadratic constraints
that relate two neurons switching together at their kinks (multipliers of single inequalities cannot)."""
VARIANT_SEQUENTIAL: dict[str, dict] = {
    "tanh32": {"cut_multipliers": "constant", **IQC_START, "time_budget_s": 300.0},
    "relu32": {**KINK_PAIRS, **IQC_START, "iqc_pairs": True, "time_budget_s": 300.0},
    "leaky_relu32": {**KINK_PAIRS, **IQC_START, "time_budget_s": 300.0}}
"""Algorithm 1's settings per variant (measured, one run each; each keeps the example under 10 minutes).

* ``tanh32``: the smooth functions' cuts with one non-negative constant each (``cut_multipliers: constant``; with
  polynomial multipliers the decrease remainder has 200 monomials and the size guard refuses problem A, an
  estimated 24 GB), from the ``iqc`` ellipse (from the linearisation's ellipse problem A is then infeasible down
  to ``alpha = 2.4e-5``): LAS on 0.98 of that ellipse (level 0.98125; 0.975 the stop before).
* ``relu32`` (every neuron at its kink at the equilibrium): the pair products, from the ``iqc`` ellipse with the
  pairs too (``iqc_pairs``; without them ``iqc`` finds no ellipse over the box), which it certifies whole (area
  11.76, as the peer's ``iqc`` with the pairs, the same search). From the common quadratic Lyapunov function of
  the kinked loop near 0 (:func:`nnsos.analysis.iqc.quadratic_lyapunov_P`, ``start: linearisation``) it reached
  0.256 (levels ``alpha0 = 1``, ``delta_alpha = 1000`` on that start's scale; without the pairs problem A was
  infeasible down to ``alpha = 6.1e-6``), each SDP with all 8,128 products taking about a minute.
* ``leaky_relu32`` (kinks too, slope 0.6 below them): the pair products from the ``iqc`` ellipse, which it
  certifies whole (area 10.0 against the ellipse's 9.90 on the lattice); from the kinked loop's start it reached
  2.56 when the budget ended it.
"""


def problem(variant: str = "tanh32") -> Problem:
    """Algorithm 1 over :data:`BOUNDS_BOX`, compared with the ``iqc`` ellipse over the same box (with the pair
    products where the variant's start has them, ``iqc_pairs``: then it is that start's search, run once)."""
    seq = {"bounds_box": BOUNDS_BOX, "rel_tol": 0.01, "ls_tol": 0.01, "time_budget_s": 480.0,
           **VARIANT_SEQUENTIAL.get(variant, {})}
    settings = Settings(sequential=SequentialOptions(**seq),
                        iqc=IQCOptions(bounds_box=BOUNDS_BOX, pairs=bool(seq.get("iqc_pairs"))))
    name = "pendulum_yin" if variant == "tanh32" else f"pendulum_yin_{variant}"
    net = controller(variant)
    return benchmark_problem(name, plant_loop(plant(), net, name=name), BOX, settings,
                             Peer("quadratic-constraint ellipse (iqc)"), direct_step(plant(), net), compare=("iqc",))
