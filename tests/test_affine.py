"""Tests of :class:`nnsos.poly.affine.AffinePoly`: the sparse-matrix path against the expression tree.

``AffinePoly.value(x)`` (what the solver sees) and ``expr.evaluate(x, gram)`` (what the certificate check
rebuilds with plain polynomial arithmetic) are two independent computations of the same polynomial; they
must agree for every way of building an affine polynomial.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nnsos.errors import InputError, PolynomialInvariantError
from nnsos.poly.affine import AffinePoly
from nnsos.poly.basis import monomials
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.program import SOSProgram

SETTINGS = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])

coef_st = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False, allow_subnormal=False)


@st.composite
def fixed_polys(draw, n: int, max_exp: int = 2, max_terms: int = 3) -> Polynomial:
    """A small random fixed polynomial in ``n`` variables."""
    m = draw(st.integers(0, max_terms))
    exps = draw(st.lists(st.lists(st.integers(0, max_exp), min_size=n, max_size=n), min_size=m, max_size=m))
    coefs = draw(st.lists(coef_st, min_size=m, max_size=m))
    return Polynomial.from_terms(np.array(exps, dtype=np.int64).reshape(m, n), coefs, nvars=n)


def gram_provider(prog: SOSProgram, x: np.ndarray):
    """Gram matrices of ``prog``'s blocks at decision vector ``x`` (as the certificate check builds them)."""
    return lambda k: prog.blocks[k].gram(x)


def assert_paths_agree(prog: SOSProgram, expr: AffinePoly, x: np.ndarray) -> None:
    """Matrix path and tree path give the same polynomial, up to rounding of the larger of the two sums."""
    matrix = expr.value(x)
    tree = expr.expr.evaluate(x, gram_provider(prog, x))
    absval = expr.expr.evaluate(x, gram_provider(prog, x), mode="abs")
    diff = matrix - tree
    tol = 1e-12 * (1.0 + absval.max_abs_coef())
    assert diff.max_abs_coef() <= tol, (matrix, tree)
    # structural invariants of the matrix form
    assert expr.A.shape == (expr.exps.shape[0], expr.ndec)
    keys = [(int(r.sum()), tuple(r.tolist())) for r in expr.exps]
    assert keys == sorted(keys) and len(set(keys)) == len(keys)


def make_leaves(n: int) -> tuple[SOSProgram, list[AffinePoly]]:
    """A program with one leaf of every kind: free polynomial, Gram form, scalar, non-negative polynomial."""
    prog = SOSProgram(n)
    free = prog.free_poly(monomials(n, 2), "p")
    gram, _ = prog.sos_poly(monomials(n, 1), "sigma")
    t = prog.scalar("t")
    c = prog.free_poly(monomials(n, 1, min_degree=1), "c", nonneg=True)
    return prog, [free, gram, t, c]


OPS = ("add", "sub", "rsub", "mul_poly", "mul_scalar", "neg", "compose", "add_poly", "add_float")


@SETTINGS
@given(st.data())
def test_value_matches_tree(data) -> None:
    n = data.draw(st.integers(1, 3))
    prog, leaves = make_leaves(n)
    expr = data.draw(st.sampled_from(leaves))
    for _ in range(data.draw(st.integers(1, 5))):
        op = data.draw(st.sampled_from(OPS))
        if op == "add":
            expr = expr + data.draw(st.sampled_from(leaves))
        elif op == "sub":
            expr = expr - data.draw(st.sampled_from(leaves))
        elif op == "rsub":
            expr = data.draw(fixed_polys(n)) - expr
        elif op == "mul_poly":
            expr = expr * data.draw(fixed_polys(n))
        elif op == "mul_scalar":
            expr = data.draw(coef_st.filter(lambda v: v != 0)) * expr
        elif op == "neg":
            expr = -expr
        elif op == "compose":
            expr = expr.compose([data.draw(fixed_polys(n, max_exp=1)) for _ in range(n)])
        elif op == "add_poly":
            expr = expr + data.draw(fixed_polys(n))
        else:
            expr = expr + data.draw(coef_st)
    x = np.array(data.draw(st.lists(coef_st, min_size=prog.ndec, max_size=prog.ndec)))
    assert_paths_agree(prog, expr, x)


@SETTINGS
@given(st.data())
def test_compose_into_larger_space(data) -> None:
    """Substituting polynomials in ``m`` variables moves the affine polynomial into that space."""
    prog, leaves = make_leaves(2)
    m = data.draw(st.integers(1, 4))
    subs = [data.draw(fixed_polys(m)) for _ in range(2)]
    expr = (leaves[0] + leaves[1]).compose(subs)
    assert expr.nvars == m
    x = np.array(data.draw(st.lists(coef_st, min_size=prog.ndec, max_size=prog.ndec)))
    pts = np.array(data.draw(st.lists(st.lists(st.floats(-1, 1), min_size=m, max_size=m), min_size=3, max_size=3)))
    inner = np.column_stack([s(pts) for s in subs])
    before = (leaves[0] + leaves[1]).value(x)
    assert np.allclose(expr.value(x)(pts), before(inner), atol=1e-10)
    tree = expr.expr.evaluate(x, gram_provider(prog, x))
    assert (expr.value(x) - tree).max_abs_coef() <= 1e-10


def test_gram_leaf_matches_matrix() -> None:
    prog = SOSProgram(2)
    sigma, blk = prog.sos_poly(monomials(2, 1), "sigma")
    rng = np.random.default_rng(0)
    x = rng.normal(size=prog.ndec)
    q = gram_provider(prog, x)(blk.id)
    pts = rng.normal(size=(5, 2))
    nu = np.column_stack([np.ones(5), pts[:, 1], pts[:, 0]])  # grlex: 1, z1, z0
    assert np.allclose(sigma.value(x)(pts), np.einsum("ki,ij,kj->k", nu, q, nu))
    assert_paths_agree(prog, sigma, x)


def test_structural_zeros_dropped() -> None:
    prog, (free, gram, t, c) = make_leaves(2)
    assert (free - free).exps.shape[0] == 0
    assert (free - free).A.shape == (0, free.ndec)
    d = (free + gram) - gram
    assert d.exps.shape[0] == free.exps.shape[0]
    assert np.array_equal(np.diff(d.A.indptr) > 0, np.ones(d.exps.shape[0], dtype=bool))
    assert (free * Polynomial.zero(2)).exps.shape[0] == 0
    # a constant cancelled by its negative leaves nothing behind
    k = AffinePoly.from_poly(Polynomial.constant(2, 3.0), prog.ndec)
    assert (k - 3.0).exps.shape[0] == 0


def test_scalar_zero_product_drops_rows() -> None:
    """``expr * 0`` is the zero polynomial: it must not keep rows with explicit zeros (invariant)."""
    prog, (free, *_rest) = make_leaves(2)
    z = free * 0.0
    assert z.exps.shape[0] == 0


def test_compose_collapsing_monomials() -> None:
    prog, (free, *_rest) = make_leaves(2)
    x0, x1 = Polynomial.variables(2)
    expr = free.compose([x0, x0])  # z1 -> z0: monomials merge
    x = np.arange(1.0, prog.ndec + 1)
    assert expr.nvars == 2 and np.all(expr.exps[:, 1] == 0)
    assert_paths_agree(prog, expr, x)
    zero_sub = free.compose([x0, Polynomial.zero(2)])
    assert np.all(zero_sub.exps[:, 1] == 0)
    assert_paths_agree(prog, zero_sub, x)


def test_decision_indices_and_padding() -> None:
    prog = SOSProgram(1)
    a = prog.free_poly(monomials(1, 1), "a")
    b = prog.free_poly(monomials(1, 1), "b")
    assert a.ndec == 2 and b.ndec == 4
    s = a + b
    assert s.ndec == 4
    assert s.decision_indices().tolist() == [0, 1, 2, 3]
    assert a.decision_indices().tolist() == [0, 1]
    assert_paths_agree(prog, s, np.array([1.0, 2.0, 3.0, 4.0]))


def test_mismatched_variable_counts() -> None:
    p2 = SOSProgram(2)
    f2 = p2.free_poly(monomials(2, 1))
    p3 = SOSProgram(3)
    f3 = p3.free_poly(monomials(3, 1))
    with pytest.raises(PolynomialInvariantError):
        f2 + f3
    with pytest.raises(PolynomialInvariantError):
        f2 + Polynomial.variable(3, 0)
    with pytest.raises(PolynomialInvariantError):
        f2 * Polynomial.variable(3, 0)
    with pytest.raises(PolynomialInvariantError):
        f2 * f2
    with pytest.raises(PolynomialInvariantError):
        f2.compose([Polynomial.variable(2, 0)])
    with pytest.raises(InputError):
        p2.add_sos(f3, monomials(3, 1))
    with pytest.raises(InputError):
        p2.add_zero(f3)


def test_inconsistent_constructor() -> None:
    import scipy.sparse as sp

    with pytest.raises(PolynomialInvariantError):
        AffinePoly(np.zeros((2, 1), dtype=np.int64), sp.csr_matrix((3, 1)), np.zeros(2), None)


def test_long_sums_stay_flat_and_picklable() -> None:
    # Algorithm 1's workers return programs whose identities sum hundreds of multiplier terms
    import pickle

    from nnsos.poly.affine import SumExpr

    prog = SOSProgram(2)
    x, y = Polynomial.variables(2)
    total = prog.scalar("t0") * x
    for k in range(1, 1500):
        total = total + prog.scalar(f"t{k}") * (x * float(k) + y)
    assert isinstance(total.expr, SumExpr) and len(total.expr.terms) == 1500
    assert all(not isinstance(t, SumExpr) for t in total.expr.terms)
    back = pickle.loads(pickle.dumps(total))
    xs = np.arange(prog.ndec, dtype=float)
    assert back.value(xs) == total.value(xs)
