"""Activation graphs (exactness, enclosures of true functions) evaluated through Polynomial arithmetic."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nnsos.errors import InputError
from nnsos.models.activations import (ACTIVATIONS, Identity, LeakyReLU, ReLU, Saturation, SoftplusApprox,
                                      TanhApprox, make_activation)
from nnsos.models.enclosures import (C_ARCTAN, C_TANH, ArctanApprox, ArctanEnclosure, SigmoidApprox,
                                     SigmoidEnclosure, SoftplusEnclosure, TanhEnclosure)
from nnsos.models.error_bounds import minimax_c
from nnsos.models.networks import activation_spec, slope_range
from nnsos.models.smooth import Arctan, Cos, Sigmoid, Sin, Softplus, Tanh
from nnsos.poly.polynomial import Polynomial

EXACT = [ReLU(), LeakyReLU(0.1), Saturation(-0.5, 2.0), SoftplusApprox(), TanhApprox(1.171), TanhApprox(0.3),
         SigmoidApprox(), ArctanApprox()]
ENCLOSURES = [TanhEnclosure(), SigmoidEnclosure(), ArctanEnclosure(), SoftplusEnclosure(),
              TanhEnclosure(c_tanh=0.8, domain_bound=5.0), SoftplusEnclosure(c_sp=0.38, domain_bound=30.0)]
SMOOTH = [Sin(), Cos(), Tanh(), Sigmoid(), Softplus(), Arctan()]  # true functions, exact at v0 (tests/test_smooth.py)
ALL = [Identity()] + EXACT + ENCLOSURES + SMOOTH
TOL = 1e-9
SETTINGS = settings(max_examples=60, deadline=None)


def _ids(acts):
    return [f"{a.name}{a.params()}" for a in acts]


def _bound(act) -> float:
    return getattr(act, "domain_bound", None) or 1e3


def _graph(act, affine: bool):
    """Graph polynomials in (z0, z1, y, aux...) with v = z0 (or v = 0.5 z0 - 2 z1 + 0.3 when ``affine``)."""
    nv = 3 + act.n_aux
    z = Polynomial.variables(nv)
    v = (0.5 * z[0] - 2.0 * z[1] + 0.3) if affine else z[0]
    return act.graph(v, z[2], z[3:])


def _violations(polys, pts, kind: str) -> np.ndarray:
    """Per point, the worst constraint value relative to the sum of |terms| (negative = inequality violated)."""
    if not polys:
        return np.zeros(pts.shape[0])
    vals = np.stack([p(pts) / (p.abs_coefs()(np.abs(pts)) + 1e-300) for p in polys])
    return vals.min(axis=0) if kind == "ineq" else np.abs(vals).max(axis=0)


def _points(act, v: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Points (z0 = v, z1 = 0, y, aux(v))."""
    return np.column_stack([v, np.zeros_like(v), y, act.aux_values(v)])


@pytest.mark.parametrize("act", ALL, ids=_ids(ALL))
@SETTINGS
@given(data=st.data())
def test_forward_satisfies_graph(act, data):
    bound = _bound(act)
    vs = np.array(data.draw(st.lists(st.floats(-bound, bound), min_size=1, max_size=40)))
    g = _graph(act, affine=False)
    pts = _points(act, vs, act.forward(vs))
    assert np.all(_violations(g.ineq + g.redundant, pts, "ineq") >= -TOL)
    assert np.all(_violations(g.eq, pts, "eq") <= TOL)


@pytest.mark.parametrize("act", ALL, ids=_ids(ALL))
@SETTINGS
@given(z=st.lists(st.tuples(st.floats(-100, 100), st.floats(-100, 100)), min_size=1, max_size=20))
def test_graph_with_affine_preactivation(act, z):
    z = np.array(z)
    v = 0.5 * z[:, 0] - 2.0 * z[:, 1] + 0.3
    keep = np.abs(v) <= _bound(act)
    z, v = z[keep], v[keep]
    g = _graph(act, affine=True)
    pts = np.column_stack([z, act.forward(v), act.aux_values(v)])
    assert np.all(_violations(g.ineq + g.redundant, pts, "ineq") >= -TOL)
    assert np.all(_violations(g.eq, pts, "eq") <= TOL)


@pytest.mark.parametrize("act", EXACT, ids=_ids(EXACT))
@SETTINGS
@given(v=st.floats(-100, 100), up=st.booleans(), size=st.floats(1e-3, 1.0))
def test_exact_graph_rejects_other_outputs(act, v, up, size):
    y = float(act.forward(np.array([v]))[0])
    y_bad = y + (1 if up else -1) * size * (1 + abs(y))
    g = _graph(act, affine=False)
    pt = np.array([[v, 0.0, y_bad]])
    # at a kink (e.g. v = hi for saturation) the violation is only quadratic in the perturbation
    violated = _violations(g.ineq, pt, "ineq")[0] < -1e-8 or _violations(g.eq, pt, "eq")[0] > 1e-8
    assert violated, (v, y, y_bad)


@pytest.mark.parametrize("act", ENCLOSURES, ids=_ids(ENCLOSURES))
def test_enclosure_contains_true_function_and_is_tight(act):
    bound = act.domain_bound
    grid = np.linspace(-50, 50, 200_001) if bound is None else np.linspace(-bound, bound, 200_001)
    rng = np.random.default_rng(0)
    far = np.concatenate([rng.uniform(-1e3, 1e3, 2000), [1e3, -1e3, 1e6, -1e6]]) if bound is None else grid[:0]
    v = np.concatenate([grid, far])
    delta = act.aux_values(v)[:, 0]
    assert np.all(np.abs(act.approx(v) + delta - act.forward(v)) <= 1e-12 * (1 + np.abs(v)))
    assert np.all(delta ** 2 <= act.Delta)
    assert np.isclose(act.Delta, act.sup_error ** 2)
    # the bound is rigorous but not loose: within 1e-5 relative of the sampled maximum
    assert act.sup_error <= np.abs(delta).max() * (1 + 1e-5) + 1e-11
    g = _graph(act, affine=False)
    pts = _points(act, v, act.forward(v))
    assert np.all(_violations(g.ineq + g.redundant, pts, "ineq") >= -TOL)
    assert np.all(_violations(g.eq, pts, "eq") <= TOL)


@pytest.mark.parametrize("act", ENCLOSURES, ids=_ids(ENCLOSURES))
def test_enclosure_rejects_outputs_beyond_delta(act):
    v = np.linspace(-4, 4, 41)
    y = act.approx(v) + 1.01 * act.sup_error
    g = _graph(act, affine=False)
    pts = np.column_stack([v, np.zeros_like(v), y, y - act.approx(v)])  # the only delta with y - delta = approx
    assert np.all(_violations(g.ineq, pts, "ineq") < 0)


def test_domain_bound_adds_constraint_and_shrinks_delta():
    wide, narrow = SoftplusEnclosure(), SoftplusEnclosure(domain_bound=1.0)
    assert narrow.Delta < wide.Delta
    g = _graph(narrow, affine=False)
    assert np.all(_violations(g.ineq, np.array([[1.5, 0.0, 1.7, 0.0]]), "ineq") < 0)


def test_default_constants_are_minimax():
    assert abs(minimax_c(ArctanEnclosure) - C_ARCTAN) < 1e-3
    assert abs(minimax_c(TanhEnclosure, bracket=(0.5, 2.0)) - C_TANH) < 1e-3
    assert TanhEnclosure().sup_error == pytest.approx(0.04441, abs=1e-4)
    assert SigmoidEnclosure().sup_error == pytest.approx(TanhEnclosure().sup_error / 2, rel=1e-6)


@pytest.mark.parametrize("act", ALL, ids=_ids(ALL))
def test_registry_round_trip_and_derivative(act):
    assert act.name in ACTIVATIONS
    again = make_activation(activation_spec(act))
    assert type(again) is type(act) and again.params() == act.params()
    v = np.linspace(-6, 6, 1201) + 1e-3  # avoid the kinks of the piecewise-linear ones
    h = 1e-6
    fd = (act.forward(v + h) - act.forward(v - h)) / (2 * h)
    np.testing.assert_allclose(act.derivative(v), fd, atol=1e-6)
    lo, hi = slope_range(act)
    assert np.all(act.derivative(v) >= lo - 1e-12) and np.all(act.derivative(v) <= hi + 1e-12)


def test_registered_names():
    for name in ("tanh", "softplus", "sigmoid", "arctan", "sigmoid_approx", "arctan_approx", "tanh_delta",
                 "softplus_delta", "sigmoid_delta", "arctan_delta"):
        assert make_activation(name).name == name
    for name, cls in (("tanh", Tanh), ("sigmoid", Sigmoid), ("softplus", Softplus), ("arctan", Arctan),
                      ("tanh_delta", TanhEnclosure), ("sigmoid_delta", SigmoidEnclosure),
                      ("softplus_delta", SoftplusEnclosure), ("arctan_delta", ArctanEnclosure)):
        assert type(make_activation(name)) is cls
    assert make_activation({"name": "tanh_delta", "c_tanh": 0.9}).c_tanh == 0.9
    with pytest.raises(InputError, match="invalid parameters"):
        make_activation({"name": "tanh", "c_tanh": 0.9})  # the true tanh has no constant to tune


@pytest.mark.parametrize("spec", [{"name": "sigmoid_approx", "c_tanh": -1.0},
                                  {"name": "arctan_delta", "c_arctan": 0.0},
                                  {"name": "tanh_delta", "domain_bound": 0.0},
                                  {"name": "softplus_delta", "domain_bound": np.inf}])
def test_invalid_parameters(spec):
    with pytest.raises(InputError, match=spec["name"]):
        make_activation(spec)


@pytest.mark.parametrize("sat_lo, sat_hi, v0, lo, hi", [(-1.0, 1.0, 0.0, -3.0, 2.0), (-2.0, 2.0, 0.0, -1.0, 1.0),
                                                       (-1.0, 3.0, 0.5, -4.0, 7.0), (-0.1, 0.3, 0.0, -0.1, 10.0)])
def test_saturation_sector_cut_holds_on_the_interval_and_is_pinched(sat_lo, sat_hi, v0, lo, hi):
    """The cut ``(s - k d)(d - s) >= 0`` holds for the true saturation on ``[lo, hi]`` (dense points, both ends, the
    saturation's corners) and is tight: at the interval end where the chord slope from ``v0`` is smallest, a
    slightly smaller output violates it."""
    act = Saturation(sat_lo, sat_hi)
    zv = Polynomial.variables(2)
    (cut,) = act.cuts(zv[0] + v0, zv[1] + v0, lo, hi)
    v = np.concatenate([np.linspace(lo, hi, 20001), [lo, hi, sat_lo, sat_hi, v0]]) - v0
    vals = cut(np.column_stack([v, act.forward(v + v0) - v0]))
    assert np.all(vals >= -1e-12)  # the expanded product cancels to 0 on the linear part, up to rounding
    slopes = [(act.forward(np.array(e)) - v0) / (e - v0) for e in (lo, hi) if e != v0]
    end = (lo, hi)[int(np.argmin(slopes))]
    k = min(min(slopes), 0.99)
    y_low = v0 + k * (end - v0) - 1e-6 * np.sign(end - v0)
    assert cut(np.array([end - v0, y_low - v0])) < 0


def test_saturation_cut_needs_an_equilibrium_in_the_linear_part():
    zv = Polynomial.variables(2)
    assert Saturation(-1.0, 1.0).cuts(zv[0] + 1.0, zv[1] + 1.0, -2.0, 2.0) == []  # at the corner
    assert Saturation(-1.0, 1.0).cuts(zv[0] + 0.2, zv[1], -2.0, 2.0) == []  # y0 != v0: not this graph's point
