"""One walk of a construction tree in all three modes equals the three walks (the certificate check's inputs)."""
from __future__ import annotations

import numpy as np
import pytest

from nnsos.analysis.initial import initial_sigma_q
from nnsos.analysis.sequential_sdp import FixedMultipliers, GrowObjective, Previous, build_problem_a, build_problem_b
from nnsos.examples import get_example
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.poly.affine import AffinePoly
from nnsos.poly.channels import MODES, Channels, evaluate_modes
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.certificate import proven_point
from nnsos.sos.program import SOSProgram


def _agree(expr, x, gram) -> None:
    fused = evaluate_modes(expr, x, gram).columns()
    for mode, got in zip(MODES, fused):
        want = expr.evaluate(x, gram, mode)
        assert np.array_equal(got.exps, want.exps), mode
        scale = max(1.0, float(np.abs(want.coefs).max(initial=0.0)))
        assert np.allclose(got.coefs, want.coefs, rtol=0, atol=1e-13 * scale), mode
        if mode == "count":  # counts are integers, summed exactly
            assert np.array_equal(got.coefs, want.coefs)


def _programs():
    sets = build_loop_sets(get_example("sat_lqr").loop)
    sq, _ = initial_sigma_q(sets)
    a = build_problem_a(sets, 0.1, sq)
    rng = np.random.default_rng(0)
    xa = rng.normal(size=a.program.ndec)
    point = proven_point(a.program, xa)
    gram = lambda k: a.program.blocks[k].gram(point)  # noqa: E731
    fixed = FixedMultipliers(a.m_V.freeze(point, gram), a.m_Q.freeze(point, gram), tuple(c.value(point) for c in a.m_box))
    box = GrowObjective((np.array([-1.0, -1.0]), np.array([1.0, 1.0])), bound=3.0)  # a functional node
    b = build_problem_b(sets, 0.1, fixed, Previous(sq, 0.1), grow=box)
    return [(a.program, xa), (b.program, rng.normal(size=b.program.ndec))]


@pytest.mark.parametrize("which", [0, 1], ids=["problem A", "problem B (frozen multipliers, growth bound)"])
def test_one_walk_equals_three_on_algorithm_1_programs(which):
    prog, x = _programs()[which]
    gram = lambda k: prog.blocks[k].gram(x)  # noqa: E731
    ops = set()
    for con in prog.constraints:
        _agree(con.expr.expr, x, gram)
        stack = [con.expr.expr]
        while stack:
            e = stack.pop()
            ops.add(type(e).__name__)
            stack += list(getattr(e, "terms", ())) + [getattr(e, k) for k in ("term", "factor") if hasattr(e, k)]
    want = {"SumExpr", "ScaleExpr", "MulExpr", "ComposeExpr", "GramTimesExpr", "GramLeaf", "ConstExpr"}
    if which == 1:
        want |= {"ProductExpr", "FunctionalExpr", "FixedGramLeaf"}
    assert want <= ops, want - ops


def test_free_polynomials_and_scalars():
    prog = SOSProgram(2)
    z = Polynomial.variables(2)
    p = prog.free_poly(np.array([[0, 0], [1, 0], [0, 1]]), "p")
    t = prog.scalar("t", nonneg=True)
    expr = (p * (z[0] - z[1] * 2.0) + t * -3.0 + p).expr
    x = np.array([0.5, 0.0, -1.5, 2.0])  # a zero coefficient: no count, no magnitude
    _agree(expr, x, lambda k: np.zeros((0, 0)))


def test_cancellation_keeps_magnitudes_and_counts():
    # (x + 1) - (x + 1): value 0 everywhere, magnitudes 2 and counts 2 on both monomials
    prog = SOSProgram(1)
    p = AffinePoly.from_poly(Polynomial.variable(1, 0) + 1.0)
    expr = (p - p).expr
    value, mags, counts = evaluate_modes(expr, np.zeros(0), lambda k: np.zeros((0, 0))).columns()
    assert value.nterms == 0 and prog.nvars == 1
    assert np.array_equal(mags.coefs, [2.0, 2.0]) and np.array_equal(counts.coefs, [2.0, 2.0])


def test_channels_multiply_column_by_column():
    x = Polynomial.variable(2, 0)
    y = Polynomial.variable(2, 1)
    a, b = x + 2.0 * y, x - y
    value, mags, counts = (Channels.of(a) * Channels.of(b)).columns()
    assert value == a * b  # x^2 + x y - 2 y^2
    assert mags == a.abs_coefs() * b.abs_coefs()  # x^2 + 3 x y + 2 y^2: no cancellation in magnitudes
    assert counts.coefficient([1, 1]) == 2.0 and counts.coefficient([2, 0]) == 1.0  # products summed per monomial
