"""Soundness suite: small closed loops whose stability is known independently of nnsos.

Each builder returns ``(problem, truth)`` with ``truth`` one of

* ``"GAS"``: the origin is globally asymptotically stable;
* ``"LAS"``: the origin is locally, but not globally, asymptotically stable;
* ``"unstable"``: the origin is *not* asymptotically stable (unstable, or only marginally stable).

The first line of each builder's docstring is the independent argument for its label (an eigenvalue, an exact
region of attraction, a comparison bound, ...). ``LOOPS`` maps a short name to each builder; the suite is run for
every method by ``tests/test_soundness_suite.py`` and tabulated by ``bench/soundness_table.py``. No method may
certify an ``"unstable"`` loop, and none may claim ``"GAS"`` for an ``"LAS"`` loop.

Every problem has a region ``Q`` (for the local methods) and a box; the settings keep each run short (Algorithm 1
is capped at three iterations, single process).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from nnsos.analysis.options import LocalOptions, SequentialOptions, Settings
from nnsos.examples import get_example
from nnsos.examples.saturated import A as SAT_A
from nnsos.examples.saturated import B as SAT_B
from nnsos.examples.saturated import lqr_gain
from nnsos.models.activations import LeakyReLU, ReLU, Saturation
from nnsos.models.builders import backward_euler_loop, feedforward_loop, ren_loop
from nnsos.models.loop import NeuralLoop
from nnsos.models.networks import FeedForward, Layer
from nnsos.models.plant import PlantLift
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import Problem

TRUTHS = ("GAS", "LAS", "unstable")

# Algorithm 1 capped for the suite's runtime (the cap only makes it more conservative); no process pool.
SEQUENTIAL = {"workers": 1, "max_iter": 3}


def _box(*half: float) -> tuple[np.ndarray, np.ndarray]:
    h = np.asarray(half, dtype=float)
    return -h, h


def _ball(n: int, radius: float) -> list[Polynomial]:
    """``Q = {x : radius^2 - |x|^2 >= 0}``."""
    xs = Polynomial.variables(n)
    return [radius * radius - sum((x * x for x in xs), Polynomial.zero(n))]


def _problem(name: str, loop: NeuralLoop, radius: float, box: tuple[np.ndarray, np.ndarray],
             local: dict | None = None, glob: dict | None = None, description: str = "") -> Problem:
    settings = Settings.model_validate({"global": glob or {}, "local": local or {}, "sequential": SEQUENTIAL})
    return Problem(name, loop, "global", region=_ball(loop.n, radius), box=box, settings=settings,
                   description=description)


def _linear(name: str, a: np.ndarray) -> NeuralLoop:
    """``x+ = A x`` as a loop without neurons."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    n = a.shape[0]
    xs = Polynomial.variables(n)
    f = [sum((xs[j] * float(a[i, j]) for j in range(n) if a[i, j]), Polynomial.zero(n)) for i in range(n)]
    return NeuralLoop(np.zeros((0, n)), np.zeros((0, 0)), np.zeros(0), [], f, name=name)


def _odd_relu_gain(k: np.ndarray, gain: float, scale: float = 1.0) -> FeedForward:
    """``u = gain/scale * (relu(scale k x) - relu(-scale k x)) = gain * k x`` as a ReLU network (two hidden neurons)."""
    k = scale * np.asarray(k, dtype=float).reshape(1, -1)
    return FeedForward([Layer.build("hidden", np.vstack([k, -k]), None, "relu"),
                        Layer.build("out", [[gain / scale, -gain / scale]])])


# ---------------------------------------------------------------------------------------------- unstable loops
def lin_expanding() -> tuple[Problem, str]:
    """x+ = [[1.2, 0.1], [0, 0.5]] x: eigenvalue 1.2 > 1 (unstable node)."""
    loop = _linear("lin_expanding", [[1.2, 0.1], [0.0, 0.5]])
    return _problem("lin_expanding", loop, 0.5, _box(1, 1)), "unstable"


def lin_spiral_out() -> tuple[Problem, str]:
    """x+ = 1.05 R(0.5) x: complex eigenvalues of modulus 1.05 > 1 (outward spiral)."""
    c, s = np.cos(0.5), np.sin(0.5)
    loop = _linear("lin_spiral_out", 1.05 * np.array([[c, -s], [s, c]]))
    return _problem("lin_spiral_out", loop, 0.5, _box(1, 1)), "unstable"


def lin_identity() -> tuple[Problem, str]:
    """x+ = x: eigenvalue exactly 1, every state is an equilibrium (stable, not attractive)."""
    return _problem("lin_identity", _linear("lin_identity", [[1.0]]), 0.5, _box(1)), "unstable"


def lin_rotation() -> tuple[Problem, str]:
    """x+ = R(0.3) x: eigenvalues exp(+-0.3i) of modulus exactly 1, |x| is conserved (not attractive)."""
    c, s = np.cos(0.3), np.sin(0.3)
    loop = _linear("lin_rotation", [[c, -s], [s, c]])
    return _problem("lin_rotation", loop, 0.5, _box(1, 1)), "unstable"


def lin_jordan() -> tuple[Problem, str]:
    """x+ = [[1, 0.1], [0, 1]] x: Jordan block of eigenvalue 1, x1 grows linearly (unstable)."""
    loop = _linear("lin_jordan", [[1.0, 0.1], [0.0, 1.0]])
    return _problem("lin_jordan", loop, 0.5, _box(1, 1)), "unstable"


def cubic_marginal() -> tuple[Problem, str]:
    """x+ = x + 0.5 x^3: eigenvalue 1 and |x+| > |x| for every x != 0 (unstable on both sides)."""
    (x,) = Polynomial.variables(1)
    loop = NeuralLoop(np.zeros((0, 1)), np.zeros((0, 0)), np.zeros(0), [], [x + 0.5 * x ** 3], name="cubic_marginal")
    return _problem("cubic_marginal", loop, 0.5, _box(1)), "unstable"


def limit_cycle() -> tuple[Problem, str]:
    """x+ = R(0.5) x (1.2 - 0.2|x|^2): linearisation 1.2 R(0.5) at 0 (|lambda| = 1.2), attracting circle |x| = 1.

    In polar form ``r+ = r (1.2 - 0.2 r^2)``: ``r = 1`` is a fixed point with slope 0.6, and ``r+ > r`` on
    ``0 < r < 1``, so trajectories near the origin leave it and spiral onto the unit circle.
    """
    c, s = np.cos(0.5), np.sin(0.5)
    x1, x2 = Polynomial.variables(2)
    gain = 1.2 - 0.2 * (x1 * x1 + x2 * x2)
    loop = NeuralLoop(np.zeros((0, 2)), np.zeros((0, 0)), np.zeros(0), [],
                      [(c * x1 - s * x2) * gain, (s * x1 + c * x2) * gain], name="limit_cycle")
    return _problem("limit_cycle", loop, 0.5, _box(1.5, 1.5), local={"lyapunov_degree": 2},
                    glob={"lyapunov_degree": 2}), "unstable"


def relu_positive_feedback() -> tuple[Problem, str]:
    """x+ = [[1, 0.1], [0, 1]] x + [0, 0.1] u, u = relu(kx) - relu(-kx) = [0.5, 1] x: A + Bk has eigenvalue 1.15."""
    x1, x2, u = Polynomial.variables(3)
    loop = feedforward_loop([x1 + 0.1 * x2, x2 + 0.1 * u], _odd_relu_gain([0.5, 1.0], 1.0), ["x1", "x2"],
                            name="relu_positive_feedback")
    return _problem("relu_positive_feedback", loop, 0.5, _box(1, 1)), "unstable"


def leaky_positive_feedback() -> tuple[Problem, str]:
    """x+ = 0.9 x + 0.1 (leaky(x; 0.5) - leaky(-x; 0.5)) = 1.05 x: slope 1.05 > 1 on both sides of the kink."""
    # leaky(x) - leaky(-x) = (1 + a) x for leaky slope a
    (x, u) = Polynomial.variables(2)
    ctrl = FeedForward([Layer.build("hidden", [[1.0], [-1.0]], None, {"name": "leaky_relu", "slope": 0.5}),
                        Layer.build("out", [[0.1, -0.1]])])
    loop = feedforward_loop([0.9 * x + u], ctrl, ["x"], name="leaky_positive_feedback")
    return _problem("leaky_positive_feedback", loop, 0.5, _box(1)), "unstable"


def _scalar_neuron_loop(name: str, activation, gain: float) -> NeuralLoop:
    """``x+ = 0.5 x + gain * act(x)`` with one neuron."""
    x, w = Polynomial.variables(2)
    return NeuralLoop(np.array([[1.0]]), np.zeros((1, 1)), np.zeros(1), [activation], [0.5 * x + gain * w], ["x"],
                      name=name)


def relu_one_sided() -> tuple[Problem, str]:
    """x+ = 0.5 x + 0.8 relu(x): slope 1.3 for x > 0 (diverges), 0.5 for x < 0; the linearisation (relu'(0) = 0) reads 0.5."""
    loop = _scalar_neuron_loop("relu_one_sided", ReLU(), 0.8)
    return _problem("relu_one_sided", loop, 0.5, _box(1)), "unstable"


def leaky_one_sided() -> tuple[Problem, str]:
    """x+ = 0.5 x + 0.8 leaky(x; 0.1): slope 1.3 for x > 0, 0.58 for x < 0; the linearisation (left slope) reads 0.58."""
    loop = _scalar_neuron_loop("leaky_one_sided", LeakyReLU(0.1), 0.8)
    return _problem("leaky_one_sided", loop, 0.5, _box(1)), "unstable"


def relu_marginal_one_sided() -> tuple[Problem, str]:
    """x+ = 0.5 x + 0.5 relu(x): x+ = x for every x > 0 (a half-line of equilibria, not attractive)."""
    loop = _scalar_neuron_loop("relu_marginal_one_sided", ReLU(), 0.5)
    return _problem("relu_marginal_one_sided", loop, 0.5, _box(1)), "unstable"


def relu_one_sided_2d() -> tuple[Problem, str]:
    """x1+ = 0.5 x1 + 0.1 x2 + 0.8 relu(x1), x2+ = 0.5 x2: on x2 = 0, x1 > 0 grows by 1.3; linearisation 0.5 I + N."""
    x1, x2, w = Polynomial.variables(3)
    loop = NeuralLoop(np.array([[1.0, 0.0]]), np.zeros((1, 1)), np.zeros(1), [ReLU()],
                      [0.5 * x1 + 0.1 * x2 + 0.8 * w, 0.5 * x2], ["x1", "x2"], name="relu_one_sided_2d")
    return _problem("relu_one_sided_2d", loop, 0.5, _box(1, 1)), "unstable"


def sat_weak() -> tuple[Problem, str]:
    """x+ = 1.5 x - 0.4 sat(x): x+ = 1.1 x on |x| <= 1 (eigenvalue 1.1 > 1)."""
    x, w = Polynomial.variables(2)
    loop = NeuralLoop(np.array([[1.0]]), np.zeros((1, 1)), np.zeros(1), [Saturation(-1, 1)], [1.5 * x - 0.4 * w],
                      ["x"], name="sat_weak")
    return _problem("sat_weak", loop, 0.5, _box(2)), "unstable"


def backward_euler_unstable() -> tuple[Problem, str]:
    """Backward Euler (Ts = 0.1) of x' = [[1, 0.5], [0, -1]] x, u = 0: implicit loop with eigenvalue 1/(1 - 0.1) = 1.11."""
    zero = FeedForward([Layer.build("out", [[0.0, 0.0]])])
    loop = backward_euler_loop([[1.0, 0.5], [0.0, -1.0]], [[0.0], [1.0]], 0.1, zero, state_names=["x1", "x2"],
                               name="backward_euler_unstable")
    return _problem("backward_euler_unstable", loop, 0.5, _box(1, 1)), "unstable"


def counterexample() -> tuple[Problem, str]:
    """The paper's Example 1, x+ = 2x (eigenvalue 2), whose local SDP alone is feasible."""
    problem = get_example("counterexample")
    problem.settings.sequential = SequentialOptions(**SEQUENTIAL)
    return problem, "unstable"


# ---------------------------------------------------------------------------------------------- LAS loops
def sat1d() -> tuple[Problem, str]:
    """x+ = 1.5 x - sat(x): x/2 on |x| <= 1, unstable fixed points +-2; region of attraction exactly (-2, 2)."""
    problem = get_example("sat1d")
    problem.settings.sequential = SequentialOptions(**SEQUENTIAL)
    return problem, "LAS"


def sat_strong_big_q() -> tuple[Problem, str]:
    """x+ = 2x - 1.5 sat(x): x/2 on |x| <= 1, fixed points +-1.5; RoA exactly (-1.5, 1.5), Q = {|x| <= 2} is larger."""
    x, w = Polynomial.variables(2)
    loop = NeuralLoop(np.array([[1.0]]), np.zeros((1, 1)), np.zeros(1), [Saturation(-1, 1)], [2.0 * x - 1.5 * w],
                      ["x"], name="sat_strong_big_q")
    return _problem("sat_strong_big_q", loop, 2.0, _box(3)), "LAS"


def cubic_relu() -> tuple[Problem, str]:
    """x+ = x + x^3 + u, u = -0.5 (relu(x) - relu(-x)): x+ = x (0.5 + x^2), RoA exactly |x| < 1/sqrt(2)."""
    x, u = Polynomial.variables(2)
    loop = feedforward_loop([x + x ** 3 + u], _odd_relu_gain([1.0], -0.5), ["x"], name="cubic_relu")
    # quadratic V: with the default quartic V the identities have degree 12 in (x, w1, w2) and take minutes
    return _problem("cubic_relu", loop, 0.5, _box(1.5), local={"lyapunov_degree": 2},
                    glob={"lyapunov_degree": 2}), "LAS"


def sat_lqr() -> tuple[Problem, str]:
    """Paper's saturated plant with LQR gain: A + BK Schur at 0, but x2 >= 2 is invariant (x2+ >= 1.05 x2 - 0.1)."""
    problem = get_example("sat_lqr")
    problem.settings.sequential = SequentialOptions(**SEQUENTIAL)
    return problem, "LAS"


def sat_lqr_relu_pair() -> tuple[Problem, str]:
    """The same saturated LQR loop with sat(u) = relu(u + 1) - relu(u - 1) - 1 (two ReLU neurons): same truth."""
    x1, x2, u = Polynomial.variables(3)
    plant = [x1 + SAT_A[0, 1] * x2, SAT_A[1, 1] * x2 + SAT_B[1, 0] * u]
    ctrl = FeedForward([Layer.build("K", lqr_gain())])
    loop = feedforward_loop(plant, ctrl, ["x1", "x2"], saturation=(-1.0, 1.0), saturation_form="relu_pair",
                            name="sat_lqr_relu_pair")
    x1s, x2s = Polynomial.variables(2)
    problem = Problem("sat_lqr_relu_pair", loop, "global", region=[1.0 - x1s * x1s / 4.0 - x2s * x2s],
                      box=_box(4, 2), settings=Settings(local=LocalOptions(lyapunov_degree=2, multiplier_degree=4),
                                                         sequential=SequentialOptions(**SEQUENTIAL)))
    return problem, "LAS"


# ---------------------------------------------------------------------------------------------- GAS loops
def lin_stable() -> tuple[Problem, str]:
    """x+ = [[0.5, 0.4], [-0.3, 0.6]] x: complex eigenvalues of modulus sqrt(0.42) = 0.65 < 1."""
    loop = _linear("lin_stable", [[0.5, 0.4], [-0.3, 0.6]])
    return _problem("lin_stable", loop, 0.5, _box(1, 1)), "GAS"


def leaky_stable() -> tuple[Problem, str]:
    """x+ = 0.8 leaky(x; 0.2): slopes 0.8 (x > 0) and 0.16 (x < 0), |x+| <= 0.8 |x| globally."""
    x, w = Polynomial.variables(2)
    loop = NeuralLoop(np.array([[1.0]]), np.zeros((1, 1)), np.zeros(1), [LeakyReLU(0.2)], [0.8 * w], ["x"],
                      name="leaky_stable")
    return _problem("leaky_stable", loop, 0.5, _box(2)), "GAS"


def relu_stabilised() -> tuple[Problem, str]:
    """x+ = [[1, 0.1], [0, 1]] x + [0, 0.1] u, u = -(relu(kx) - relu(-kx)), k = [1, 3]: A - Bk eigenvalues 0.96, 0.74."""
    x1, x2, u = Polynomial.variables(3)
    loop = feedforward_loop([x1 + 0.1 * x2, x2 + 0.1 * u], _odd_relu_gain([1.0, 3.0], -1.0), ["x1", "x2"],
                            name="relu_stabilised")
    return _problem("relu_stabilised", loop, 0.5, _box(2, 2)), "GAS"


def backward_euler_relu() -> tuple[Problem, str]:
    """Backward Euler (Ts = 0.1) of the double integrator with u = -(relu(kx) - relu(-kx)) = -[1, 1.5] x: implicit,
    linear, A - Bk = [[0, 1], [-1, -1.5]] Hurwitz, so every eigenvalue 1/(1 - Ts lambda) lies in the unit disc.

    The hidden layer is scaled by sqrt(Ts / 1.5) (and the output by its inverse) so that the implicit network
    passes the well-posedness test ``2I - D - D^T > 0``; the map is unchanged.
    """
    ctrl = _odd_relu_gain([1.0, 1.5], -1.0, scale=float(np.sqrt(0.1 / 1.5)))
    loop = backward_euler_loop([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], 0.1, ctrl,
                               state_names=["x1", "x2"], name="backward_euler_relu")
    return _problem("backward_euler_relu", loop, 0.5, _box(2, 2)), "GAS"


REN_MATS = {"A": [[0.4]], "B1": [[0.1, -0.1]], "B2": [[0.1]], "C1": [[0.5], [0.5]], "D11": [[0.0, 0.3], [0.3, 0.0]],
            "D12": [[1.0], [-1.0]], "C2": [[0.1]], "D21": [[-0.5, 0.5]], "D22": [[0.0]]}


def ren_stable() -> tuple[Problem, str]:
    """x+ = 0.7x + 0.1u with an implicit REN (cyclic D11, relu/leaky): comparison matrix [[.843,.081],[.386,.543]], rho .93.

    With ``|phi(v)| <= |v|``: ``|w|_inf <= (|x| + 0.5 |xphi|) / 0.7``, ``|u| <= 0.1 |xphi| + |w|_inf``, so
    ``(|x+|, |xphi+|) <= M (|x|, |xphi|)`` componentwise with a nonnegative ``M`` of spectral radius 0.925 < 1.
    """
    x, u = Polynomial.variables(2)
    loop = ren_loop([0.7 * x + 0.1 * u], REN_MATS, [ReLU(), LeakyReLU(0.2)], ["x"], name="ren_stable")
    return _problem("ren_stable", loop, 0.5, _box(2, 2)), "GAS"


def msd() -> tuple[Problem, str]:
    """The paper's implicit mass-spring-damper (damped spring, bounded LQR-like controller): GAS as the paper proves."""
    problem = get_example("msd")
    x1, x2 = Polynomial.variables(2)
    problem.region = [4.0 - x1 * x1 - x2 * x2]
    problem.settings.sequential = SequentialOptions(**SEQUENTIAL)
    return problem, "GAS"


# ------------------------------------------------------------------ plants with sines and true tanh networks
def _sine_loop(name: str, dynamics, ctrl: FeedForward, n: int) -> NeuralLoop:
    """``x+ = dynamics(x, u, sin(x_1))`` with one lifted ``sin`` of the first state."""
    v = Polynomial.variables(n + ctrl.n_outputs + 1)
    lift = PlantLift("sin", {}, v[0], "sin(x1)")
    return feedforward_loop(dynamics(v[:n], v[n:n + ctrl.n_outputs], v[-1]), ctrl, None, lifts=[lift], name=name)


def _cuts(box: tuple[np.ndarray, np.ndarray]) -> dict:
    """Local settings giving the two-step methods the cuts of ``box`` (they then prove ``Q`` inside it)."""
    return {"bounds_box": box}


def _tanh_gain(k: list[float], gain: float) -> FeedForward:
    """``u = gain * tanh(k . x)`` (one true tanh neuron)."""
    return FeedForward([Layer.build("hidden", [k], None, "tanh"), Layer.build("out", [[gain]])])


def pendulum_open() -> tuple[Problem, str]:
    """Yin et al.'s pendulum (dt 0.02, g/l = 20) without control: linearisation [[1, .02], [.4, .973]], eigenvalue 1.08."""
    def dyn(x, u, s):
        return [x[0] + 0.02 * x[1], x[1] + 0.02 * (20.0 * s - (0.05 / 0.0375) * x[1]) + 0.0 * u[0]]
    ctrl = FeedForward([Layer.build("out", [[0.0, 0.0]])])
    return _problem("pendulum_open", _sine_loop("pendulum_open", dyn, ctrl, 2), 0.5, _box(1, 2),
                    local=_cuts(_box(1, 2))), "unstable"


def sine_flipped() -> tuple[Problem, str]:
    """x+ = x + 0.1 sin x + 0.2 tanh x (the stabilising tanh feedback of sine_tanh_gas with its sign flipped): slope 1.3."""
    loop = _sine_loop("sine_flipped", lambda x, u, s: [x[0] + 0.1 * s + 0.1 * u[0]], _tanh_gain([1.0], 2.0), 1)
    return _problem("sine_flipped", loop, 0.5, _box(1), local=_cuts(_box(1))), "unstable"


def tanh_radius_101() -> tuple[Problem, str]:
    """x+ = 1.21 x - 0.2 tanh(x): linearisation 1.01 > 1 at the origin (unstable, repelling near 0)."""
    x, u = Polynomial.variables(2)
    loop = feedforward_loop([1.21 * x + u], _tanh_gain([1.0], -0.2), ["x"], name="tanh_radius_101")
    return _problem("tanh_radius_101", loop, 0.5, _box(1), local=_cuts(_box(1))), "unstable"


def tanh_gas() -> tuple[Problem, str]:
    """x+ = 0.5 x - 0.2 tanh(x): 0 <= tanh(x)/x <= 1, so 0.3 |x| <= |x+| <= 0.5 |x| for every x (GAS)."""
    x, u = Polynomial.variables(2)
    loop = feedforward_loop([0.5 * x + u], _tanh_gain([1.0], -0.2), ["x"], name="tanh_gas")
    return _problem("tanh_gas", loop, 0.5, _box(2)), "GAS"


def sine_tanh_gas() -> tuple[Problem, str]:
    """x+ = x + 0.1 sin x - 0.2 tanh x: |x+| < |x| for x != 0 (x > 0: 0.1 sin x < 0.2 tanh x, 1.9 x > 0.2 tanh x; odd).

    For ``0 < x < 1``: ``sin x <= x`` and ``tanh x >= x - x^3/3 > x/2``; for ``x >= 1``: ``0.2 tanh x >= 0.15 > 0.1``;
    and ``2x + 0.1 sin x >= 1.9 x > 0.2 tanh x``. So ``V = x^2`` decreases strictly and is radially unbounded.
    """
    loop = _sine_loop("sine_tanh_gas", lambda x, u, s: [x[0] + 0.1 * s + 0.1 * u[0]], _tanh_gain([1.0], -2.0), 1)
    return _problem("sine_tanh_gas", loop, 0.5, _box(2), local=_cuts(_box(2))), "GAS"


def quotient_gas() -> tuple[Problem, str]:
    """x+ = x / (3 + sin x): 3 + sin x >= 2, so |x+| <= |x| / 2 for every x (GAS)."""
    x, u, s, r = Polynomial.variables(4)
    lifts = [PlantLift("sin", {}, x, "sin(x)"), PlantLift("reciprocal", {"sign": 1, "min_abs": 2.0}, 3.0 + s, "1/(3 + sin(x))")]
    ctrl = FeedForward([Layer.build("out", [[0.0]])])
    loop = feedforward_loop([x * r + 0.0 * u], ctrl, ["x"], lifts=lifts, name="quotient_gas")
    # a quadratic V for the two-step methods: with the default quartic one, reduced takes 210 s (degree 4 in 3 lifts)
    return _problem("quotient_gas", loop, 0.5, _box(2), local={"lyapunov_degree": 2}), "GAS"


LOOPS: dict[str, Callable[[], tuple[Problem, str]]] = {f.__name__: f for f in (
    lin_expanding, lin_spiral_out, lin_identity, lin_rotation, lin_jordan, cubic_marginal, limit_cycle,
    relu_positive_feedback, leaky_positive_feedback, relu_one_sided, leaky_one_sided, relu_marginal_one_sided,
    relu_one_sided_2d, sat_weak, backward_euler_unstable, counterexample, pendulum_open, sine_flipped,
    tanh_radius_101, sat1d, sat_strong_big_q, cubic_relu, sat_lqr, sat_lqr_relu_pair,
    lin_stable, leaky_stable, relu_stabilised, backward_euler_relu, ren_stable, msd, tanh_gas, sine_tanh_gas,
    quotient_gas)}


def justification(name: str) -> str:
    """The first paragraph of a loop's builder docstring, on one line."""
    first = (LOOPS[name].__doc__ or "").strip().split("\n\n")[0]
    return " ".join(line.strip() for line in first.splitlines())
