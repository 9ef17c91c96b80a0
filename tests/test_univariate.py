"""``univariate``: a one-variable product of plant functions lifted whole, its proven cuts, and the parser's option."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from nnsos.errors import InputError
from nnsos.io.expressions import parse_plant
from nnsos.models.univariate import Univariate
from nnsos.poly.polynomial import Polynomial

QUOTIENT = "-0.05*cos(v)/(5 - sin(v))"


def _true(v: np.ndarray) -> np.ndarray:
    return -0.05 * np.cos(v) / (5 - np.sin(v))


@pytest.mark.parametrize("lo,hi", [(-1.0, 1.0), (-3.0, 3.0), (-0.2, 2.5)])
def test_cuts_hold_on_the_domain_and_pin_the_equilibrium(lo, hi):
    act = Univariate(QUOTIENT)
    v, y = Polynomial.variables(2)
    f0 = float(_true(np.zeros(1))[0])
    cuts = act.cuts(v, y, lo, hi)  # v0 = 0 (constant term of v)
    pts = np.random.default_rng(0).uniform(lo, hi, 100_000)
    vals = np.column_stack([pts, _true(pts)])
    assert min(float(np.min(c(vals))) for c in cuts) >= -1e-12
    for dy in (1e-6, -1e-6):  # at v0 only f(v0)
        assert min(float(c(np.array([[0.0, f0 + dy]]))[0]) for c in cuts) < 0
    assert act.graph(v, y, []).ineq == []  # nothing is known about it on all of R


def test_constants_are_tight_and_the_function_is_exact():
    act = Univariate(QUOTIENT)
    k = act.domain_constants(-1.0, 1.0, 0.0)
    grid = np.linspace(-1, 1, 200_001)
    nz = grid[grid != 0]
    chord = (_true(nz) - _true(np.zeros(1))) / nz
    assert k.chord[0] <= chord.min() and chord.max() <= k.chord[1]
    assert k.chord[1] - k.chord[0] <= 1.01 * (chord.max() - chord.min()) + 1e-6
    x = np.linspace(-4, 4, 9)
    assert np.max(np.abs(act.forward(x) - _true(x))) < 1e-15
    assert pickle.loads(pickle.dumps(act)).forward(x).tolist() == act.forward(x).tolist()


def test_expressions_are_whitelisted():
    for bad in ("__import__('os')", "v.real", "log(v)", "v**v", "lambda: 1"):
        with pytest.raises(InputError, match="univariate.expr"):
            Univariate(bad)
    with pytest.raises(InputError, match="not finite|no finite"):
        Univariate("1/v").cuts(*Polynomial.variables(2), -1.0, 1.0)


def test_parser_lifts_products_whole_only_when_asked():
    path = ["d + 0.05*2*sin(t)", "t + 0.05*(2*u - cos(t)/(5 - sin(t)))"]
    factors = parse_plant(path, ["d", "t"], ["u"])
    assert sorted(lf.function for lf in factors.lifts) == ["cos", "reciprocal", "sin"]
    whole = parse_plant(path, ["d", "t"], ["u"], lift_products=True)
    assert [lf.function for lf in whole.lifts] == ["sin", "univariate"]
    assert max(p.degree for p in whole.polys) == 1  # the successor map is affine in the lifts
    g = Univariate(whole.lifts[1].params["expr"])
    t = np.linspace(-3, 3, 13)
    assert np.max(np.abs(g.forward(t) - _true(t))) < 1e-15
    with pytest.raises(InputError, match="bounded away from zero"):  # denominators proven before lifting whole
        parse_plant(["x + sin(x)/(1 - x)"], ["x"], ["u"], lift_products=True)
