"""The state-feedback benchmarks of Yang, Dai, Shi, Tedrake and Zhang (ICML 2024): pendulum and path tracking.

Both controllers are 2-8-8-8-1 ReLU networks with biases whose applied input is
``u = clamp(net(x) - net(0) + u_eq, lo, hi)``: ``-net(0) + u_eq`` is folded into the output layer's bias (so
``u(0) = u_eq`` up to rounding) and the clamp is an input saturation (the pair of ReLU neurons). The plants are the
true ones of the READMEs in ``data/``:

* ``pendulum-lsnc2024``: ``theta+ = theta + dt w``, ``w+ = w + dt (-beta/(m l^2) w + g/l sin(theta) + u/(m l^2))``
  (dt 0.05, m 0.15, l 0.5, beta 0.1, g 9.81, clamp +-0.75, u_eq 0);
* ``path-tracking-lsnc2024``: ``d+ = d + dt v sin(theta)``, ``theta+ = theta + dt (v u / L - cos(theta) /
  (r/v - sin(theta)))`` (dt 0.05, v 2, L 1, r 10, clamp +-0.5, u_eq = L / r): lifts ``sin`` and the quotient
  ``-dt cos(theta) / (r/v - sin(theta))`` as one ``univariate`` function of ``theta`` (lifted factor by factor,
  ``cos * 1/(5 - sin)`` made the successor map quadratic in the lifts and problem A too large or infeasible).

The peer region is the published ``{x^T P x < level}`` (``lyapunov_P.csv``) inside the box.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nnsos.analysis.options import SequentialOptions, Settings
from nnsos.examples.benchmarks import Peer, benchmark_problem, data_dir, direct_step
from nnsos.models.builders import plant_loop
from nnsos.models.loop import NeuralLoop
from nnsos.models.networks import FeedForward, Layer
from nnsos.models.plant import PlantExpressions, PlantLift
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import Problem


@dataclass(frozen=True)
class Benchmark:
    """One of the two benchmarks: data folder, clamp, equilibrium input, the peer's level and the box."""

    folder: str
    clamp: tuple[float, float]
    u_eq: float
    level: float
    half_width: float

    @property
    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """The box of the peer's certificate (areas and figures)."""
        return -np.full(2, self.half_width), np.full(2, self.half_width)

    def peer_P(self) -> np.ndarray:
        """The peer's Lyapunov matrix ``P`` (``lyapunov_P.csv``)."""
        return np.loadtxt(data_dir(self.folder) / "lyapunov_P.csv", delimiter=",", ndmin=2)


PENDULUM = Benchmark("pendulum-lsnc2024", (-0.75, 0.75), 0.0, 75.2487, 12.0)
PATH_TRACKING = Benchmark("path-tracking-lsnc2024", (-0.5, 0.5), 0.1, 1.8576, 3.0)


def pendulum_plant(dt: float = 0.05, m: float = 0.15, length: float = 0.5, beta: float = 0.1,
                   g: float = 9.81) -> PlantExpressions:
    """The pendulum in ``[theta, w, u, s]`` with ``s = sin(theta)``."""
    theta, w, u, s = Polynomial.variables(4)
    ml2 = m * length * length
    polys = [theta + w * dt, w + (w * (-beta / ml2) + s * (g / length) + u * (1.0 / ml2)) * dt]
    return PlantExpressions(polys, [PlantLift("sin", {}, theta, "sin(theta)")], [], ["theta", "w"], ["u"])


def path_tracking_plant(dt: float = 0.05, v: float = 2.0, length: float = 1.0, radius: float = 10.0
                        ) -> PlantExpressions:
    """Path tracking in ``[d, theta, u, s, g]`` with ``s = sin(theta)`` and the quotient lifted whole,
    ``g = -dt cos(theta) / (radius / v - sin(theta))`` (``univariate``), so that ``x+`` is affine in the lifts."""
    d, theta, u, s, g = Polynomial.variables(5)
    quotient = f"-{dt!r}*cos(v)/({radius / v!r} - sin(v))"
    lifts = [PlantLift("sin", {}, theta, "sin(theta)"),
             PlantLift("univariate", {"expr": quotient}, theta, quotient.replace("(v)", "(theta)"))]
    polys = [d + s * (dt * v), theta + u * (dt * v / length) + g]
    return PlantExpressions(polys, lifts, [], ["d", "theta"], ["u"])


def controller(bench: Benchmark) -> FeedForward:
    """``net(x) - net(0) + u_eq`` (without the clamp): the published network, output bias shifted."""
    net = FeedForward.from_csv_dir(data_dir(bench.folder), "relu")
    out = net.layers[-1]
    shift = bench.u_eq - net.forward(np.zeros(net.n_inputs))
    last = Layer.build("layers[-1]", out.W.copy(), out.b + shift, "identity")
    return FeedForward(list(net.layers[:-1]) + [last])


def loop(bench: Benchmark, expressions: PlantExpressions, name: str) -> NeuralLoop:
    """The closed loop with the clamp as an input saturation (the pair of ReLU neurons)."""
    return plant_loop(expressions, controller(bench), bench.clamp, "relu_pair", name)


def _problem(name: str, bench: Benchmark, expressions: PlantExpressions, bounds_half: np.ndarray,
             **sequential) -> Problem:
    settings = Settings(sequential=SequentialOptions(bounds_box=(-bounds_half, bounds_half), **sequential))
    peer = Peer(f"published {{x^T P x < {bench.level:g}}} (Yang et al. 2024)", bench.peer_P(), bench.level)
    step = direct_step(expressions, controller(bench), bench.clamp)
    return benchmark_problem(name, loop(bench, expressions, name), bench.box, settings, peer, step)


def pendulum_problem() -> Problem:
    """Algorithm 1 on the pendulum of ``pendulum-lsnc2024`` from the paper's start ``P - A^T P A = I`` (started from
    the peer's ``P`` scaled to level 1, problem A is infeasible down to alpha = 6e-6; the ``iqc`` start finds no
    ellipse), with problem B's growth objective (``grow``) and cuts over ``|theta| <= 1.6``, ``|w| <= 12``.

    Certified areas measured in the box (one run each): cuts over ``[-6, 6] x [-12, 12]`` 8.19 (``grow`` off);
    over ``|theta| <=`` 1.2 / 1.5 / 2 with ``grow`` off 13.2 / 11.2 / 10.4; with ``grow`` on 12.6 / 14.7 / 10.9,
    1.4 / 1.6 / 1.8 14.0 / 15.1 / 12.1, and ``|w| <= 16`` (1.6) 14.8. Tighter cuts let the thin ellipse grow
    until its ``theta`` extent (1.3 at 1.5) nears the box; ``lyapunov_degree: 4`` gave 10.3 at 1.5."""
    return _problem("pendulum_lsnc", PENDULUM, pendulum_plant(), np.array([1.6, 12.0]), rel_tol=0.01,
                    ls_tol=0.01, time_budget_s=480.0, grow=True)


def path_tracking_problem() -> Problem:
    """Algorithm 1 on the path tracking of ``path-tracking-lsnc2024``, started from the peer's ``P`` scaled to
    level 1 (from the default start, problem A was infeasible down to alpha = 6e-6)."""
    return _problem("path_tracking_lsnc", PATH_TRACKING, path_tracking_plant(), np.array([3.0, 3.0]), rel_tol=0.01,
                    ls_tol=0.01, time_budget_s=480.0, initial_P=PATH_TRACKING.peer_P() / PATH_TRACKING.level,
                    delta_alpha=0.25)
