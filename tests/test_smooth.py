"""True smooth functions enclosed exactly at the equilibrium (nnsos.models.smooth, nnsos.models.smooth_bounds)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.special import expit

from nnsos.errors import InputError
from nnsos.models.activations import make_activation
from nnsos.models.bounds import interval_bounds
from nnsos.models.enclosures import SigmoidEnclosure, TanhEnclosure
from nnsos.models.loop import NeuralLoop
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.models.smooth import SECTOR_CUT, Reciprocal, SmoothActivation, Sqrt
from nnsos.poly.polynomial import Polynomial

N_POINTS = 100_000
TOL = 1e-12
RECIPROCAL = {"name": "reciprocal", "sign": 1, "min_abs": 4.0}
# (activation, lo, hi, v0): the domain of the cuts and the equilibrium pre-activation
CASES = [("sin", -2.5, 2.5, 0.0), ("sin", -1.0, 3.0, 0.5), ("cos", -2.0, 2.0, 0.0), ("cos", 0.5, 4.0, 1.0),
         ("tanh", -1.0, 1.0, 0.0), ("tanh", -3.0, 5.0, 0.4), ("sigmoid", -3.0, 4.0, 0.7), ("sigmoid", -10.0, 10.0, 0.0),
         ("softplus", -5.0, 5.0, 0.0), ("softplus", -2.0, 8.0, 1.3), ("arctan", -4.0, 4.0, 0.0),
         ("arctan", -1.0, 6.0, 2.0), ("exp", -1.0, 1.0, 0.0), ("exp", -3.0, 2.0, -0.5),
         ({"name": "sqrt", "min_arg": 0.5}, 1.0, 3.0, 2.0), ("sqrt", 0.0, 4.0, 1.0), (RECIPROCAL, 4.0, 6.0, 5.0),
         ({"name": "reciprocal", "sign": -1, "min_abs": 0.5}, -3.0, -0.5, -1.0)]
TRUE = {"sin": np.sin, "cos": np.cos, "tanh": np.tanh, "sigmoid": expit, "softplus": lambda v: np.logaddexp(0.0, v),
        "arctan": np.arctan, "exp": np.exp, "sqrt": np.sqrt, "reciprocal": lambda v: 1.0 / v}


def _ids(cases):
    return [f"{c[0] if isinstance(c[0], str) else c[0]['name']}[{c[1]},{c[2]}]@{c[3]}" for c in cases]


def _constraints(act, v0: float, lo: float, hi: float):
    """Graph and cuts in the variables (z0, z1) = (v - v0, y)."""
    z0, z1 = Polynomial.variables(2)
    g = act.graph(z0 + v0, z1, [])
    return g, act.cuts(z0 + v0, z1, lo, hi)


def _worst(polys, pts: np.ndarray) -> float:
    """The most negative constraint value, relative to the size of its terms."""
    return min(float(np.min(p(pts) + TOL * (1 + p.abs_coefs()(np.abs(pts))))) for p in polys)


@pytest.mark.parametrize("spec, lo, hi, v0", CASES, ids=_ids(CASES))
def test_true_function_satisfies_graph_and_cuts(spec, lo, hi, v0):
    act = make_activation(spec)
    g, cuts = _constraints(act, v0, lo, hi)
    d = np.concatenate([np.random.default_rng(7).uniform(lo - v0, hi - v0, N_POINTS), [lo - v0, hi - v0, 0.0]])
    v = v0 + d
    pts = np.column_stack([d, TRUE[act.name](v)])
    assert _worst(g.ineq + g.redundant + cuts, pts) >= 0
    assert all(np.abs(h(pts)).max() <= TOL * (1 + np.abs(pts).max() ** 2) for h in g.eq)
    assert len(cuts) == (1 if act.sector_cut is None else 4)
    # the global graph alone holds far outside the domain too (reciprocal, sqrt: on their branch)
    far = v0 + np.random.default_rng(8).uniform(-50.0, 50.0, N_POINTS)
    far = far[(far * act.sign >= act.min_abs) if isinstance(act, Reciprocal) else
              (far >= (act.min_arg or 0.0)) if isinstance(act, Sqrt) else far <= 30.0]
    assert _worst(g.ineq + g.redundant, np.column_stack([far - v0, TRUE[act.name](far)])) >= 0


@pytest.mark.parametrize("spec, lo, hi, v0", CASES, ids=_ids(CASES))
def test_only_the_equilibrium_output_is_admitted_at_v0(spec, lo, hi, v0):
    act = make_activation(spec)
    g, cuts = _constraints(act, v0, lo, hi)
    f0 = float(TRUE[act.name](np.array(v0)))
    for y in (f0 - 1e-6, f0 + 1e-6):
        pt = np.array([[0.0, y]])
        ineq = g.ineq + (cuts if act.name == "exp" else [])  # exp's global graph is not exact (its docstring)
        worst_ineq = min(float(p(pt)[0]) for p in ineq)
        worst_eq = max((abs(float(h(pt)[0])) for h in g.eq), default=0.0)
        assert worst_ineq < -1e-13 or worst_eq > 1e-7, (y, worst_ineq, worst_eq)
    if act.name == "exp":  # without the cuts the global graph admits any y >= 0 at v0
        assert min(float(p(np.array([[0.0, f0 + 1.0]]))[0]) for p in g.ineq) >= 0


def _chords_and_remainders(act, lo, hi, v0):
    """Sampled chord slopes and Taylor remainders (with their values f'(v0), f''(v0)/2 at d = 0) and outputs."""
    d = np.linspace(lo - v0, hi - v0, 400_001)
    d = d[np.abs(d) > 1e-3]  # nearer v0 the float cancellation exceeds the tolerance
    f, f0, f1 = TRUE[act.name], float(TRUE[act.name](np.array(v0))), float(act.derivative(np.array(v0)))
    q = (f(v0 + d) - f0) / d
    half_f2 = float(act.derivative(np.array(v0 + 1e-5)) - act.derivative(np.array(v0 - 1e-5))) / 4e-5
    return np.append(q, f1), np.append((q - f1) / d, half_f2), f(v0 + d)


@pytest.mark.parametrize("spec, lo, hi, v0", [c for c in CASES if make_activation(c[0]).sector_cut is not None],
                         ids=_ids([c for c in CASES if make_activation(c[0]).sector_cut is not None]))
def test_constants_enclose_and_are_tight(spec, lo, hi, v0):
    act = make_activation(spec)
    k = act.domain_constants(lo, hi, v0)
    q, r, y = _chords_and_remainders(act, lo, hi, v0)
    for (low, high), sampled in ((k.chord, q), (k.remainder, r), (k.output, y)):
        assert low <= sampled.min() + 1e-7 and high >= sampled.max() - 1e-7  # up to the float noise of sampling
        assert sampled.min() - low <= 1e-5 and high - sampled.max() <= 1e-5  # not loose
    assert SECTOR_CUT == act.sector_cut == 0


def test_named_constants():
    sin, tanh = make_activation("sin"), make_activation("tanh")
    m, big_l = sin.domain_constants(-2.5, 2.5, 0.0).chord
    assert m == pytest.approx(np.sin(2.5) / 2.5, abs=1e-3) and big_l == 1.0
    assert 1 - m == pytest.approx(0.7606, abs=1e-3)  # Yin et al.: theta - sin(theta) in [0, 0.7606] theta
    m, big_l = tanh.domain_constants(-1.0, 1.0, 0.0).chord
    assert m == pytest.approx(np.tanh(1.0), abs=1e-6) and m <= np.tanh(1.0) and big_l == 1.0
    point = tanh.domain_constants(0.0, 0.0, 0.0)  # a point domain: the derivative, the value
    assert 1.0 - 1e-15 <= point.chord[0] <= 1.0 == point.chord[1] and point.output[0] <= 0.0 <= point.output[1]
    assert make_activation("sigmoid").equilibrium_values(0.0) == (0.5, 0.25)
    assert make_activation("cos").equilibrium_values(0.0) == (1.0, 0.0)
    assert make_activation("exp").equilibrium_values(0.0) == (1.0, 1.0)


def test_cut_order_is_sector_taylor_range():
    act = make_activation("tanh")
    z0, z1 = Polynomial.variables(2)
    cuts = act.cuts(z0, z1, -2.0, 2.0)
    k = act.domain_constants(-2.0, 2.0, 0.0)
    m, big_l = k.chord
    assert cuts[SECTOR_CUT] == (z1 - z0 * m) * (z0 * big_l - z1)
    assert cuts[1] == z1 - z0 - z0 * z0 * k.remainder[0] and cuts[2] == z0 * z0 * k.remainder[1] - (z1 - z0)
    assert cuts[3] == (z1 - k.output[0]) * (k.output[1] - z1)
    assert make_activation("sqrt").sector_cut is None


@pytest.mark.parametrize("spec", ["sin", "cos", "tanh", "sigmoid", "softplus", "arctan", "exp",
                                  {"name": "sqrt", "min_arg": 0.25}, RECIPROCAL,
                                  {"name": "reciprocal", "sign": -1, "min_abs": 0.5}])
def test_output_range_encloses(spec):
    act = make_activation(spec)
    rng = np.random.default_rng(3)
    lo = rng.uniform(-20, 20, 2000)
    width = rng.exponential(2.0, lo.size)
    if isinstance(act, Sqrt):
        lo = np.abs(lo) + act.min_arg
    elif isinstance(act, Reciprocal):
        lo = np.abs(lo) + act.min_abs if act.sign > 0 else -(np.abs(lo) + act.min_abs) - width
    elif act.name == "exp":
        lo = lo / 4
    hi = lo + width
    out_lo, out_hi = act.output_range(lo, hi)
    t = np.concatenate([[[0.0], [1.0]], rng.uniform(size=(200, 1))])
    vals = TRUE[act.name](lo + t * (hi - lo))
    assert np.all(out_lo <= vals.min(axis=0)) and np.all(out_hi >= vals.max(axis=0))
    assert np.all(out_hi - out_lo <= vals.max(axis=0) - vals.min(axis=0) + 0.1 * width + 1e-12)  # not loose
    if act.name in ("sin", "cos"):
        assert np.all((out_lo >= -1) & (out_hi <= 1))
        peak = np.pi / 2 if act.name == "sin" else 0.0
        assert act.output_range(np.array([peak - 0.1]), np.array([peak + 0.1]))[1][0] == 1.0
        assert act.output_range(np.array([peak + 0.1]), np.array([peak + 0.2]))[1][0] < 1.0


def test_non_monotone_without_output_range_is_refused():
    with pytest.raises(InputError, match="monotone"):
        make_activation("tanh_approx").output_range(np.zeros(1), np.ones(1))


def test_loop_cuts_hold_on_the_box_and_vanish_at_the_equilibrium():
    """A 2-state loop with a tanh layer (bias 0.3: v0 != 0), a sigmoid neuron and a sin plant nonlinearity."""
    rng = np.random.default_rng(0)
    c = np.vstack([rng.normal(size=(3, 2)), np.zeros((2, 2))])
    c[4, 0] = 1.0  # sin(x1)
    d = np.zeros((5, 5))
    d[3, :3] = rng.normal(size=3)
    b = np.array([0.3, -0.2, 0.1, 0.7, 0.0])
    acts = [make_activation(a) for a in ("tanh", "tanh", "tanh", "sigmoid", "sin")]
    x1, x2, *w = Polynomial.variables(7)
    w0 = np.tanh(b[:3])
    u = 0.1 * (w[0] - w0[0]) - 0.05 * (w[1] - w0[1]) + 0.2 * (w[3] - float(expit(d[3, :3] @ w0 + 0.7)))
    loop = NeuralLoop(c, d, b, acts, [x1 + 0.1 * x2, 0.9 * x2 - 0.1 * w[4] + u], ["x1", "x2"])
    box = (np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    sets = build_loop_sets(loop, bounds_box=box)
    cuts = [(g, t) for g, t in zip(sets.g, sets.g_tags) if ":cut" in t]
    assert len(cuts) == 5 * 4
    z = sets.lift(rng.uniform(box[0], box[1], size=(50_000, 2)))
    assert min(float(g(z).min()) for g, _ in cuts) >= -1e-9
    i0 = set(sets.I0())
    for j, (g, t) in enumerate(zip(sets.g, sets.g_tags)):
        if ":cut" in t and not t.endswith(":cut3"):
            assert j in i0 and g.coefficient([0] * sets.nz) == 0.0  # exact at the equilibrium
    lo, hi = interval_bounds(loop, *box)  # sin has an output_range: bounds work on non-monotone functions
    assert np.all(lo <= hi)


def test_delta_enclosures_are_not_exact_at_the_equilibrium():
    """The old constant-Delta enclosures (kept as *_delta) admit outputs within sqrt(Delta) at v0."""
    for act in (TanhEnclosure(), SigmoidEnclosure()):
        assert act.name.endswith("_delta") and make_activation(act.name).params() == act.params()
        z0, z1, delta = Polynomial.variables(3)
        g = act.graph(z0, z1, [delta])
        f0 = float(act.forward(np.zeros(1))[0])
        y = f0 + 0.5 * act.sup_error
        pt = np.array([[0.0, y, y - float(act.approx(np.zeros(1))[0])]])
        assert all(float(p(pt)[0]) >= 0 for p in g.ineq) and all(abs(float(h(pt)[0])) <= 1e-12 for h in g.eq)


@pytest.mark.parametrize("spec", [{"name": "sqrt", "min_arg": 0.0}, {"name": "sqrt", "min_arg": "x"},
                                  {"name": "reciprocal", "sign": 2}, {"name": "reciprocal", "min_abs": -1.0},
                                  {"name": "tanh", "c_tanh": 1.0}])
def test_invalid_parameters(spec):
    with pytest.raises(InputError, match=spec["name"]):
        make_activation(spec)


def test_slope_ranges_and_types():
    assert make_activation("sin").slope_range == (-1.0, 1.0)
    assert make_activation("sigmoid").slope_range == (0.0, 0.25)
    assert make_activation("exp").slope_range is None
    assert make_activation({"name": "sqrt", "min_arg": 0.25}).slope_range == (0.0, pytest.approx(1.0))
    lo, hi = make_activation(RECIPROCAL).slope_range
    assert lo <= -1 / 16 <= lo + 1e-15 and hi == 0.0
    assert all(isinstance(make_activation(n), SmoothActivation) for n in ("tanh", "sigmoid", "softplus", "arctan"))
