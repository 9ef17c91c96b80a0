"""Plant expressions with sin, cos, tanh, exp, sigmoid, sqrt and quotients (issue 15): lifting, proofs, loops."""
from __future__ import annotations

import json
import subprocess
import sys
from fractions import Fraction

import numpy as np
import pytest
import sympy
import yaml

from nnsos.errors import InputError
from nnsos.io.expressions import parse_plant, parse_polynomial, plant_from_sympy
from nnsos.io.problem_file import load_problem
import nnsos.models.smooth  # noqa: F401 - registers the plant functions' activations (sin, cos, reciprocal, ...)
from nnsos.models.builders import feedforward_loop, plant_loop, ren_loop
from nnsos.models.networks import FeedForward, Layer
from nnsos.models.plant import PlantExpressions, PlantLift
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.poly.polynomial import Polynomial

RNG = np.random.default_rng(15)
PENDULUM = ["theta + 0.02*w", "w + 0.02*(20*sin(theta) - 2.667*w + 26.67*u)"]
PATH = ["d + 0.05*2*sin(t)", "t + 0.05*(2*u/1 - cos(t)/(10/2 - sin(t)))"]


def _at(pe: PlantExpressions, x: np.ndarray, u: np.ndarray, lifts: list) -> np.ndarray:
    """The lifted polynomials at states ``x``, inputs ``u`` and lift values ``lifts`` (columns)."""
    z = np.column_stack([x, u] + lifts)
    return np.column_stack([p(z) for p in pe.polys])


def _lift(pe: PlantExpressions, function: str) -> int:
    (k,) = [k for k, lift in enumerate(pe.lifts) if lift.function == function]
    return k


def test_pendulum_sin_is_one_lift_and_exact():
    pe = parse_plant(PENDULUM, ["theta", "w"], ["u"])
    assert [lift.function for lift in pe.lifts] == ["sin"] and pe.relations == []
    assert pe.lifts[0].arg == Polynomial.variable(4, 0) and pe.lifts[0].params == {}
    th, w, u = RNG.uniform(-3, 3, (3, 200))
    truth = np.column_stack([th + 0.02 * w, w + 0.02 * (20 * np.sin(th) - 2.667 * w + 26.67 * u)])
    assert np.max(np.abs(_at(pe, np.column_stack([th, w]), u, [np.sin(th)]) - truth)) < 1e-12
    # the lift variable is really sin: a wrong value breaks the identity
    assert np.max(np.abs(_at(pe, np.column_stack([th, w]), u, [np.cos(th)]) - truth)) > 1e-3


def test_polynomial_text_is_parsed_as_before():
    texts = ["0.5*x1 + 0.1*x2^3 + u", "0.5*x2 - 0.1*x1^3 + x1/4"]
    pe = parse_plant(texts, ["x1", "x2"], ["u"])
    assert pe.lifts == [] and pe.relations == []
    assert pe.polys == [parse_polynomial(t, ["x1", "x2", "u"], "e") for t in texts]


def test_repeated_function_is_one_lift_and_sin_cos_relation():
    pe = parse_plant(["x1 + 0.1*sin(x1) - 0.2*sin(x1)^2", "x2 + cos(x1)*sin(x1) + cos(-x1)"], ["x1", "x2"], ["u"])
    assert sorted(lift.function for lift in pe.lifts) == ["cos", "sin"]
    s, c = 3 + _lift(pe, "sin"), 3 + _lift(pe, "cos")
    zv = Polynomial.variables(5)
    assert pe.relations == [zv[s] ** 2 + zv[c] ** 2 - 1.0]
    x = RNG.uniform(-4, 4, (100, 2))
    lifts = [np.sin(x[:, 0]) if lift.function == "sin" else np.cos(x[:, 0]) for lift in pe.lifts]
    z = np.column_stack([x, np.zeros(100)] + lifts)
    assert np.max(np.abs(pe.relations[0](z))) < 1e-12
    truth = np.column_stack([x[:, 0] + 0.1 * np.sin(x[:, 0]) - 0.2 * np.sin(x[:, 0]) ** 2,
                             x[:, 1] + np.cos(x[:, 0]) * np.sin(x[:, 0]) + np.cos(x[:, 0])])
    assert np.max(np.abs(_at(pe, x, np.zeros(100), lifts) - truth)) < 1e-12


def test_path_tracking_quotient_lifts():
    pe = parse_plant(PATH, ["d", "t"], ["u"])
    assert sorted(lift.function for lift in pe.lifts) == ["cos", "reciprocal", "sin"]
    rec = pe.lifts[_lift(pe, "reciprocal")]
    assert rec.params["sign"] == 1 and abs(rec.params["min_abs"] - 4.0) < 1e-12 and rec.params["min_abs"] <= 4.0
    zv = Polynomial.variables(6)
    assert rec.arg == 5.0 - zv[3 + _lift(pe, "sin")]
    assert len(pe.relations) == 1


def test_reciprocal_bound_is_rounded_down():
    """``1 - 0.1`` is not a float, and the nearest float, ``0.9``, lies above it: the proven ``min_abs`` must not
    exceed the exact value of the floats."""
    rec = parse_plant(["x/(1 + 0.1*sin(x))"], ["x"], ["u"]).lifts[1]
    exact = 1 - Fraction(0.1)
    assert Fraction(0.9) > exact
    assert rec.function == "reciprocal" and Fraction(rec.params["min_abs"]) <= exact
    assert float(exact - Fraction(rec.params["min_abs"])) < 1e-15
    neg = parse_plant(["1/(-2 + tanh(x))"], ["x"], ["u"]).lifts[1]
    assert neg.params == {"sign": -1, "min_abs": 1.0}


def test_nested_quotient_sqrt_and_exp():
    pe = parse_plant(["x + 1/sqrt(2 + sin(x)) + exp(-x)/(1 + exp(x)) + sigmoid(x)"], ["x"], ["u"])
    funcs = [lift.function for lift in pe.lifts]
    assert sorted(funcs) == ["exp", "exp", "reciprocal", "reciprocal", "sigmoid", "sin", "sqrt"]
    sq = pe.lifts[funcs.index("sqrt")]
    assert sq.params == {"min_arg": 1.0}
    # the reciprocal of the sqrt lift is proven from the sqrt's range [1, inf)
    x = RNG.uniform(-3, 3, 50)
    numeric = {"sin": np.sin, "exp": np.exp, "sqrt": np.sqrt, "reciprocal": lambda v: 1 / v,
               "sigmoid": lambda v: 1 / (1 + np.exp(-v))}
    z = np.zeros((50, 2 + len(pe.lifts)))
    z[:, 0] = x
    for k, lift in enumerate(pe.lifts):  # innermost first: an argument reads only earlier lifts
        z[:, 2 + k] = numeric[lift.function](lift.arg(z))
    vals = list(z[:, 2:].T)
    truth = x + 1 / np.sqrt(2 + np.sin(x)) + np.exp(-x) / (1 + np.exp(x)) + 1 / (1 + np.exp(-x))
    assert np.max(np.abs(_at(pe, x[:, None], np.zeros(50), vals)[:, 0] - truth)) < 1e-12


@pytest.mark.parametrize("text,message", [
    ("log(x1)", r"plant\.dynamics\[0\]: unknown variable\(s\) log .*accepted functions: sin, cos, tanh, exp, "
                r"sigmoid, sqrt"),
    ("sin(x1*x2)", r"argument of sin must be affine in the states, inputs and lifted functions; got x1\*x2"),
    ("x2 + 1/(x1 - 1)", r"plant\.dynamics\[0\]: cannot prove that the denominator x1 - 1 is bounded away from zero "
                        r"for all states and inputs \(its range contains 0\)"),
    ("5/(5 - x1)", r"denominator 5 - x1 is bounded away"),
    ("1/cos(x1)", r"denominator cos\(x1\) is bounded away"),
    ("sqrt(x1)", r"sqrt argument must be provably positive"),
    ("sqrt(1 + x1^2)", r"argument of sqrt must be affine"),
    ("x1^(1/3)", r"powers must be integer literals"),
    ("1e308*1e308*exp(x1)", r"overflow to infinity"),
    ("sqrt(0 - 1)", r"not a finite real number"),
])
def test_refusals_are_one_line_input_errors(text, message):
    with pytest.raises(InputError, match=message) as info:
        parse_plant([text, "x2"], ["x1", "x2"], ["u"])
    assert "\n" not in str(info.value)


def test_hand_built_lifts_are_proven():
    zv = Polynomial.variables(3)
    sin = PlantLift("sin", {}, zv[0], "sin(x)")
    ok = PlantExpressions([zv[0] + zv[2] * 0.0], [sin, PlantLift("reciprocal", {"sign": 1, "min_abs": 4.0}, 5.0 - zv[1],
                                                                "1/(5 - sin(x))")])
    assert ok.n_inputs == 0
    with pytest.raises(InputError, match="do not follow"):
        PlantExpressions([zv[0]], [sin, PlantLift("reciprocal", {"sign": 1, "min_abs": 4.5}, 5.0 - zv[1], "r")])
    with pytest.raises(InputError, match="do not follow"):
        PlantExpressions([zv[0]], [sin, PlantLift("reciprocal", {"sign": 1, "min_abs": 1.0}, 5.0 - zv[0], "r")])
    with pytest.raises(InputError, match="affine"):
        PlantExpressions([zv[0]], [sin, PlantLift("cos", {}, zv[1] * zv[1], "c")])
    with pytest.raises(InputError, match="affine"):  # a lift reading itself
        PlantExpressions([zv[0]], [PlantLift("sin", {}, zv[1], "s"), PlantLift("cos", {}, zv[0], "c")])


def test_sympy_code_api_matches_text():
    th, w, u = sympy.symbols("theta w u", real=True)
    exprs = [th + 0.02 * w, w + 0.02 * (20 * sympy.sin(th) - 2.667 * w + 26.67 * u)]
    pe = plant_from_sympy(exprs, ["theta", "w"], ["u"])
    ref = parse_plant(PENDULUM, ["theta", "w"], ["u"])
    assert pe.polys == ref.polys and [lift.arg for lift in pe.lifts] == [lift.arg for lift in ref.lifts]
    with pytest.raises(InputError, match="unknown variable"):
        plant_from_sympy([th + sympy.Symbol("q"), w], ["theta", "w"], ["u"])
    with pytest.raises(InputError, match="accepted functions"):
        plant_from_sympy([sympy.log(1 + th ** 2), w], ["theta", "w"], ["u"])


def _controller(hidden: bool) -> FeedForward:
    out = Layer.build("out", [[-0.4, -0.3]] if not hidden else [[0.5, -0.7]], [0.0], "identity")
    if not hidden:
        return FeedForward([out])
    return FeedForward([Layer.build("h", [[0.6, -0.2], [0.1, 0.9]], [0.0, 0.1], "tanh"), out])


def _true_path(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    d, t = x[:, 0], x[:, 1]
    return np.column_stack([d + 0.05 * 2 * np.sin(t), t + 0.05 * (2 * u - np.cos(t) / (5 - np.sin(t)))])


CONTROLLERS = [(False, None, "neuron"), (True, None, "neuron"), (True, (-0.3, 0.2), "neuron"),
               (True, (-0.3, 0.2), "relu_pair"), (False, (-0.3, 0.2), "neuron")]


@pytest.mark.parametrize("hidden,sat,form", CONTROLLERS)
def test_path_tracking_loop_steps_like_the_true_plant(hidden, sat, form):
    pe = parse_plant(PATH, ["d", "t"], ["u"])
    ctrl = _controller(hidden)
    loop = plant_loop(pe, ctrl, sat, form)
    assert loop.neuron_names[-3:] == [f"p{k + 1}_{lift.function}" for k, lift in enumerate(pe.lifts)]
    assert loop.explicit and len(loop.relations) == 1 and loop.state_names == ["d", "t"]
    x = RNG.uniform(-3, 3, (300, 2))
    u = ctrl.forward(x)[:, 0]
    if sat is not None:
        u = np.clip(u, *sat)
    assert np.max(np.abs(loop.step(x) - _true_path(x, u))) < 1e-12
    # the stored relation vanishes on the true neuron values
    z = np.hstack([x, loop.neurons(x)])
    assert np.max(np.abs(loop.relations[0](z))) < 1e-12


ALL = ["x1 + 0.1*sin(x1 + u) + 0.05*x2/(2 + tanh(x2 - u))", "0.9*x2 + 0.1*sigmoid(u)*sqrt(1 + exp(x1)) - 0.05"]


def _true_all(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    x1, x2 = x.T
    return np.column_stack([x1 + 0.1 * np.sin(x1 + u) + 0.05 * x2 / (2 + np.tanh(x2 - u)),
                            0.9 * x2 + 0.1 / (1 + np.exp(-u)) * np.sqrt(1 + np.exp(x1)) - 0.05])


@pytest.mark.parametrize("hidden,sat,form", CONTROLLERS)
def test_functions_of_the_input_read_the_controller_output(hidden, sat, form):
    """``u`` inside a function's argument enters the lift's pre-activation through the output layer (or the
    saturation neurons); every function of the plant steps like numpy's."""
    pe = parse_plant(ALL, ["x1", "x2"], ["u"])
    assert sorted(lift.function for lift in pe.lifts) == ["exp", "reciprocal", "sigmoid", "sin", "sqrt", "tanh"]
    ctrl = _controller(hidden)
    loop = plant_loop(pe, ctrl, sat, form)
    x = RNG.uniform(-3, 3, (300, 2))
    u = ctrl.forward(x)[:, 0]
    if sat is not None:
        u = np.clip(u, *sat)
    assert np.max(np.abs(loop.step(x) - _true_all(x, u))) < 1e-12


def test_builder_checks_plant_variables():
    pe = parse_plant(PATH, ["d", "t"], ["u"])
    with pytest.raises(InputError, match=r"expected a polynomial in 3 variables \[x, u\]"):
        feedforward_loop(pe.polys, _controller(False))


REN = {"A": [[0.5]], "B1": [[0.1, 0.0]], "B2": [[0.1, 0.0]], "C1": [[0.2], [0.0]], "D11": [[0.0, 0.0], [0.3, 0.0]],
       "D12": [[-1.0, -0.5], [0.0, -1.0]], "C2": [[0.0]], "D21": [[0.5, 0.5]], "D22": [[-0.5, -1.0]]}


def test_ren_loop_with_lifts_steps_like_the_true_plant():
    from nnsos.models.activations import ReLU, TanhApprox

    pe = parse_plant(["x1 + 0.1*sin(x2)", "0.9*x2 + 0.1*u/(2 + cos(x1))"], ["x1", "x2"], ["u"])
    mats = {k: np.array(v) for k, v in REN.items()}
    acts = [TanhApprox(), ReLU()]
    loop = ren_loop(pe.polys, mats, acts, ["x1", "x2"], lifts=pe.lifts, relations=pe.relations)
    assert loop.n == 3 and loop.n_w == 2 + len(pe.lifts) and loop.explicit
    xs = RNG.uniform(-2, 2, (200, 3))
    x, xphi = xs[:, :2], xs[:, 2:]
    w1 = acts[0].forward(xphi @ mats["C1"][0] + x @ mats["D12"][0])
    w2 = acts[1].forward(xphi @ mats["C1"][1] + 0.3 * w1 + x @ mats["D12"][1])
    w = np.column_stack([w1, w2])
    u = (xphi @ mats["C2"].T + w @ mats["D21"].T + x @ mats["D22"].T)[:, 0]
    truth = np.column_stack([x[:, 0] + 0.1 * np.sin(x[:, 1]), 0.9 * x[:, 1] + 0.1 * u / (2 + np.cos(x[:, 0])),
                             (xphi @ mats["A"].T + w @ mats["B1"].T + x @ mats["B2"].T)[:, 0]])
    assert np.max(np.abs(loop.step(xs) - truth)) < 1e-12
    implicit = dict(mats, D11=np.array([[0.0, 0.2], [0.3, 0.0]]))
    with pytest.raises(InputError, match="explicit REN"):
        ren_loop(pe.polys, implicit, acts, lifts=pe.lifts, relations=pe.relations)


SINCOS = ["0.5*x1 + 0.1*sin(x2) + 0.1*x2/(2 + cos(x1))", "0.5*x2 + 0.1*(cos(x2) - 1) + 0.1*u"]
SINCOS_CTRL = [([[0.2, -0.3]], "tanh"), ([[-1.0]], "identity")]


def _problem(tmp_path):
    """A problem file whose plant uses sin, cos (of the same state: a relation) and a quotient."""
    doc = {"name": "sincos", "states": ["x1", "x2"], "plant": {"dynamics": SINCOS},
           "controller": {"layers": [{"W": w, "b": [0.0], "activation": act} for w, act in SINCOS_CTRL]},
           "analysis": {"method": "global", "lyapunov_degree": 2}}
    path = tmp_path / "sincos.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_problem_file_with_sin(tmp_path):
    loop = load_problem(_problem(tmp_path)).loop
    assert loop.neuron_names[0] == "l1_1"
    assert [nm.split("_")[0] for nm in loop.neuron_names[1:]] == ["p1", "p2", "p3", "p4"]
    assert sorted(nm.split("_")[1] for nm in loop.neuron_names[1:]) == ["cos", "cos", "reciprocal", "sin"]
    assert len(loop.relations) == 1
    sets = build_loop_sets(loop)
    k = sets.h_tags.index("relation0")
    x = RNG.uniform(-2, 2, (100, 2))
    assert np.max(np.abs(sets.h[k](sets.lift(x)))) < 1e-12
    # the loop is the true closed loop
    u = FeedForward([Layer.build("h", SINCOS_CTRL[0][0], [0.0], "tanh"),
                     Layer.build("o", SINCOS_CTRL[1][0], [0.0], "identity")]).forward(x)[:, 0]
    x1, x2 = x.T
    truth = np.column_stack([0.5 * x1 + 0.1 * np.sin(x2) + 0.1 * x2 / (2 + np.cos(x1)),
                             0.5 * x2 + 0.1 * (np.cos(x2) - 1) + 0.1 * u])
    assert np.max(np.abs(loop.step(x) - truth)) < 1e-12


def test_verify_and_check_problem_file_with_sin(tmp_path):
    """The contracting sin/cos loop is certified GAS, and ``nnsos check`` re-proves the certificate."""
    cli = [sys.executable, "-m", "nnsos.cli"]
    res = subprocess.run(cli + ["verify", str(_problem(tmp_path)), "--out", str(tmp_path / "out")],
                         capture_output=True, text=True, timeout=600)
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert res.returncode == 0 and result["verdict"] == "GAS", res.stderr
    assert "relation0" in result["certificate"]["decrease"]["loop"]["h_tags"]
    res = subprocess.run(cli + ["check", str(tmp_path / "out" / "result.json"), "--samples", "2000"],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0 and "check confirmed" in res.stdout + res.stderr, res.stderr
