"""Property tests of :class:`nnsos.poly.polynomial.Polynomial` and of :mod:`nnsos.poly.basis`.

Arithmetic is checked against plain numeric evaluation at random points. Comparisons use a tolerance
scaled by the *absolute* evaluation ``|p|(|pt|)`` (all coefficients and coordinates replaced by their
magnitudes), which bounds the size of every intermediate sum and so the rounding error of both sides.
"""
from __future__ import annotations

import json
from math import comb

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nnsos.errors import PolynomialInvariantError
from nnsos.poly.basis import (contains_rows, gram_support, monomials, newton_prune, normalize_basis, products,
                              union)
from nnsos.poly.polynomial import Polynomial, grlex_order

SETTINGS = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
RTOL = 1e-9

coef_st = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False, allow_infinity=False, allow_subnormal=False)


@st.composite
def polys(draw, nvars: int | None = None, max_exp: int = 3, max_terms: int = 6) -> Polynomial:
    """A random sparse polynomial (possibly zero) built through :meth:`Polynomial.from_terms`."""
    n = draw(st.integers(1, 4)) if nvars is None else nvars
    m = draw(st.integers(0, max_terms))
    exps = draw(st.lists(st.lists(st.integers(0, max_exp), min_size=n, max_size=n), min_size=m, max_size=m))
    coefs = draw(st.lists(coef_st, min_size=m, max_size=m))
    return Polynomial.from_terms(np.array(exps, dtype=np.int64).reshape(m, n), coefs, nvars=n)


def points(n: int, k: int = 4) -> st.SearchStrategy[np.ndarray]:
    """``k`` random points in ``[-1.5, 1.5]^n``."""
    return st.lists(st.lists(st.floats(-1.5, 1.5), min_size=n, max_size=n), min_size=k, max_size=k).map(np.array)


def scale(*vals: np.ndarray) -> np.ndarray:
    """Tolerance scale: ``1 + sum |values|``."""
    return 1.0 + sum(np.abs(v) for v in vals)


def close(a: np.ndarray, b: np.ndarray, bound: np.ndarray, rtol: float = RTOL) -> None:
    """Assert ``|a - b| <= rtol * bound`` elementwise."""
    assert np.all(np.abs(np.asarray(a) - np.asarray(b)) <= rtol * bound), (a, b)


def naive_eval(p: Polynomial, pts: np.ndarray) -> np.ndarray:
    """Term-by-term evaluation with Python loops (independent of ``monomial_values``)."""
    out = np.zeros(pts.shape[0])
    for row, c in zip(p.exps, p.coefs):
        out += c * np.prod(pts ** row[None, :], axis=1)
    return out


# ---------------------------------------------------------------------------------------------- arithmetic
@SETTINGS
@given(st.data())
def test_evaluation_matches_naive(data) -> None:
    p = data.draw(polys())
    pts = data.draw(points(p.nvars))
    close(p(pts), naive_eval(p, pts), scale(p.abs_coefs()(np.abs(pts))))
    # single point evaluation returns a scalar
    assert np.ndim(p(pts[0])) == 0


@SETTINGS
@given(st.data())
def test_add_sub_neg(data) -> None:
    n = data.draw(st.integers(1, 4))
    p, q = data.draw(polys(n)), data.draw(polys(n))
    pts = data.draw(points(n))
    bound = scale(p.abs_coefs()(np.abs(pts)), q.abs_coefs()(np.abs(pts)))
    close((p + q)(pts), p(pts) + q(pts), bound)
    close((p - q)(pts), p(pts) - q(pts), bound)
    close((-p)(pts), -p(pts), bound)
    assert (p - p).is_zero()
    assert p + q == q + p


@SETTINGS
@given(st.data(), coef_st)
def test_scalar_operations(data, c: float) -> None:
    p = data.draw(polys())
    pts = data.draw(points(p.nvars))
    bound = scale(p.abs_coefs()(np.abs(pts)), abs(c) * p.abs_coefs()(np.abs(pts)), abs(c))
    close((p + c)(pts), p(pts) + c, bound)
    close((c + p)(pts), p(pts) + c, bound)
    close((c - p)(pts), c - p(pts), bound)
    close((p * c)(pts), p(pts) * c, bound)
    close((c * p)(pts), p(pts) * c, bound)
    if abs(c) > 1e-6:  # tiny divisors overflow to inf (see the report on unchecked overflow)
        close((p / c)(pts), p(pts) / c, bound / abs(c))
    if c == 0:
        assert (p * c).is_zero()


@SETTINGS
@given(st.data())
def test_product(data) -> None:
    n = data.draw(st.integers(1, 4))
    p, q = data.draw(polys(n)), data.draw(polys(n))
    pts = data.draw(points(n))
    pq = p * q
    bound = scale(p.abs_coefs()(np.abs(pts)) * q.abs_coefs()(np.abs(pts)))
    close(pq(pts), p(pts) * q(pts), bound)
    if not (p.is_zero() or q.is_zero()):
        assert pq.degree <= p.degree + q.degree


def test_from_gram_is_the_quadratic_form_of_the_basis() -> None:
    x, y = Polynomial.variables(2)
    basis = np.array([[0, 0], [1, 0], [0, 1]])
    q = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, -2.0], [0.0, -2.0, 4.0]])
    expected = 1 + 2 * x + x ** 2 - 4 * x * y + 4 * y ** 2
    assert (Polynomial.from_gram(basis, q) - expected).is_zero()
    # an asymmetric Q gives the form of its symmetric part
    assert (Polynomial.from_gram(basis[1:], np.array([[0.0, 3.0], [-1.0, 0.0]])) - 2 * x * y).is_zero()


@SETTINGS
@given(st.data(), st.integers(0, 4))
def test_power(data, k: int) -> None:
    p = data.draw(polys(max_exp=2, max_terms=4))
    pts = data.draw(points(p.nvars))
    bound = scale(p.abs_coefs()(np.abs(pts)) ** k)
    close((p ** k)(pts), p(pts) ** k, bound)
    if k == 0:
        assert p ** 0 == Polynomial.constant(p.nvars, 1.0)


@pytest.mark.parametrize("k", [-1, 1.5, 2.0])
def test_power_rejects_non_natural(k) -> None:
    with pytest.raises(PolynomialInvariantError):
        Polynomial.variable(2, 0) ** k


@SETTINGS
@given(st.data())
def test_compose(data) -> None:
    n = data.draw(st.integers(1, 3))
    m = data.draw(st.integers(1, 4))
    p = data.draw(polys(n, max_exp=2, max_terms=4))
    subs = [data.draw(polys(m, max_exp=2, max_terms=3)) for _ in range(n)]
    pts = data.draw(points(m))
    inner = np.column_stack([q(pts) for q in subs])
    abs_inner = np.column_stack([q.abs_coefs()(np.abs(pts)) for q in subs])
    result = p.compose(subs)
    assert result.nvars == m
    close(result(pts), p(inner), scale(p.abs_coefs()(abs_inner)))


def test_compose_errors() -> None:
    x, y = Polynomial.variables(2)
    with pytest.raises(PolynomialInvariantError):
        (x * y).compose([x])
    with pytest.raises(PolynomialInvariantError):
        Polynomial.zero(0).compose([])


@SETTINGS
@given(st.data())
def test_diff_exact_rule_and_finite_difference(data) -> None:
    p = data.draw(polys())
    i = data.draw(st.integers(0, p.nvars - 1))
    d = p.diff(i)
    # exact rule: c z^e -> c e_i z^(e - 1_i)
    expected: dict[tuple[int, ...], float] = {}
    for row, c in zip(p.exps, p.coefs):
        if row[i] > 0:
            r = row.copy()
            r[i] -= 1
            expected[tuple(r)] = expected.get(tuple(r), 0.0) + c * row[i]
    got = {tuple(r): c for r, c in zip(d.exps, d.coefs)}
    assert got.keys() == {k for k, v in expected.items() if v != 0}
    for k, v in got.items():
        assert v == pytest.approx(expected[k], rel=1e-15, abs=0)
    # central finite difference (step h, truncation O(h^2))
    pts = data.draw(points(p.nvars))
    h = 1e-5
    e = np.zeros(p.nvars)
    e[i] = h
    fd = (p(pts + e) - p(pts - e)) / (2 * h)
    close(d(pts), fd, scale(p.abs_coefs()(np.abs(pts) + 1)), rtol=1e-5)
    assert len(p.gradient()) == p.nvars


@SETTINGS
@given(st.data())
def test_leibniz_rule(data) -> None:
    n = data.draw(st.integers(1, 3))
    p, q = data.draw(polys(n)), data.draw(polys(n))
    i = data.draw(st.integers(0, n - 1))
    pts = data.draw(points(n))
    lhs = (p * q).diff(i)(pts)
    rhs = (p.diff(i) * q + p * q.diff(i))(pts)
    bound = scale(20 * p.abs_coefs()(np.abs(pts)) * q.abs_coefs()(np.abs(pts)))
    close(lhs, rhs, bound)


@SETTINGS
@given(st.data())
def test_embed(data) -> None:
    p = data.draw(polys())
    m = data.draw(st.integers(p.nvars, 5))
    index_map = data.draw(st.lists(st.integers(0, m - 1), min_size=p.nvars, max_size=p.nvars))
    pts = data.draw(points(m))
    e = p.embed(m, index_map)
    assert e.nvars == m
    close(e(pts), p(pts[:, index_map]), scale(p.abs_coefs()(np.abs(pts[:, index_map]))))
    # an injective map preserves the coefficients exactly
    if len(set(index_map)) == len(index_map):
        assert sorted(e.coefs.tolist()) == sorted(p.coefs.tolist())


def test_embed_wrong_map_length() -> None:
    with pytest.raises(PolynomialInvariantError):
        Polynomial.variable(2, 0).embed(3, [0])


# ---------------------------------------------------------------------------------------------- invariants
def _is_grlex_sorted(exps: np.ndarray) -> bool:
    keys = [(int(r.sum()), tuple(int(v) for v in r)) for r in exps]
    return keys == sorted(keys) and len(set(keys)) == len(keys)


@SETTINGS
@given(st.data())
def test_results_satisfy_invariants(data) -> None:
    n = data.draw(st.integers(1, 3))
    p, q = data.draw(polys(n)), data.draw(polys(n))
    for r in (p, q, p + q, p - q, p * q, p ** 2, p.diff(0), p.embed(n + 1, list(range(n))),
              p.compose([q] * n), p.truncate(0.5)):
        # re-running the checking constructor must accept every result
        Polynomial(r.exps.copy(), r.coefs.copy())
        assert _is_grlex_sorted(r.exps)
        assert np.all(r.coefs != 0)


def test_grlex_order_convention() -> None:
    exps = monomials(2, 2)
    assert exps.tolist() == [[0, 0], [0, 1], [1, 0], [0, 2], [1, 1], [2, 0]]
    perm = grlex_order(exps[::-1])
    assert np.array_equal(exps[::-1][perm], exps)


@pytest.mark.parametrize("exps, coefs, what", [
    ([[1, 0], [0, 1]], [1.0, 2.0], "unsorted"),
    ([[0, 1], [0, 1]], [1.0, 2.0], "repeated"),
    ([[0, 0], [0, 1]], [0.0, 2.0], "zero coefficient"),
    ([[0, -1]], [1.0], "negative exponent"),
    ([[0, 1]], [np.nan], "NaN"),
    ([[0, 1]], [np.inf], "infinite"),
    ([[0, 1]], [1.0, 2.0], "shape mismatch"),
    ([0, 1], [1.0, 2.0], "1-D exponents"),
])
def test_constructor_rejects(exps, coefs, what) -> None:
    with pytest.raises(PolynomialInvariantError):
        Polynomial(np.array(exps), np.array(coefs))


@pytest.mark.parametrize("exps, coefs", [
    ([[0, -1]], [1.0]),
    ([[0, 1]], [np.nan]),
    ([[0, 1]], [1.0, 2.0]),
])
def test_from_terms_rejects(exps, coefs) -> None:
    with pytest.raises(PolynomialInvariantError):
        Polynomial.from_terms(np.array(exps), coefs)


def test_from_terms_wrong_nvars() -> None:
    with pytest.raises(PolynomialInvariantError):
        Polynomial.from_terms([[1, 0]], [1.0], nvars=3)


@SETTINGS
@given(st.data())
def test_from_terms_normalises(data) -> None:
    p = data.draw(polys())
    assume_terms = p.nterms
    perm = data.draw(st.permutations(list(range(assume_terms))))
    # permuted terms, each split in two exact halves, plus explicit zero terms
    exps = np.vstack([p.exps[perm], p.exps[perm], np.zeros((2, p.nvars), dtype=np.int64) + 1])
    coefs = np.concatenate([p.coefs[perm] / 2, p.coefs[perm] / 2, [0.0, 0.0]])
    q = Polynomial.from_terms(exps, coefs, nvars=p.nvars)
    assert q == p
    assert hash(q) == hash(p)


def test_from_terms_empty_and_cancelling() -> None:
    z = Polynomial.from_terms(np.zeros((0, 3)), [], nvars=3)
    assert z.is_zero() and z.nvars == 3 and z.degree == -1
    c = Polynomial.from_terms([[1, 2], [1, 2]], [1.5, -1.5])
    assert c.is_zero() and c.nvars == 2


@SETTINGS
@given(st.data())
def test_dict_round_trip(data) -> None:
    p = data.draw(polys())
    names = [f"v{i}" for i in range(p.nvars)]
    d = p.to_dict(names)
    assert d["vars"] == names
    assert Polynomial.from_dict(d) == p
    assert Polynomial.from_dict(json.loads(json.dumps(d))) == p


def test_accessors() -> None:
    x, y = Polynomial.variables(2)
    p = 3 * x ** 2 * y - 0.5 * y + 2
    assert p.degree == 3 and p.min_degree == 0 and p.nterms == 3
    assert p.coefficient([2, 1]) == 3.0 and p.coefficient([1, 1]) == 0.0
    assert p.max_abs_coef() == 3.0
    assert p.variables_used().tolist() == [0, 1]
    assert (x * 1.0).variables_used().tolist() == [0]
    assert p.truncate(1.0) == 3 * x ** 2 * y + 2
    assert p.to_string(["x", "y"]) == "3*x^2*y - 0.5*y + 2"
    assert Polynomial.linear(np.array([1.0, -2.0]), 0.5) == x - 2 * y + 0.5
    with pytest.raises(PolynomialInvariantError):
        Polynomial.variable(2, 2)
    with pytest.raises(PolynomialInvariantError):
        x + Polynomial.variable(3, 0)
    with pytest.raises(PolynomialInvariantError):
        p(np.zeros(3))


# ---------------------------------------------------------------------------------------------- bases
@pytest.mark.parametrize("n", [1, 2, 3, 4, 6])
@pytest.mark.parametrize("d", [0, 1, 2, 3])
def test_monomial_counts(n: int, d: int) -> None:
    b = monomials(n, d)
    assert b.shape == (comb(n + d, d), n)
    assert _is_grlex_sorted(b)
    assert np.all(b.sum(axis=1) <= d)
    if d >= 1:
        # degrees min_degree..d: C(n+d, d) - C(n+min-1, min-1)
        assert monomials(n, d, min_degree=1).shape[0] == comb(n + d, d) - 1
        assert monomials(n, d, min_degree=d).shape[0] == comb(n + d - 1, d)


def test_monomials_variable_subset_and_errors() -> None:
    b = monomials(4, 2, variables=[1, 3])
    assert b.shape[0] == comb(2 + 2, 2)
    assert np.all(b[:, [0, 2]] == 0)
    with pytest.raises(PolynomialInvariantError):
        monomials(2, 1, min_degree=2)
    with pytest.raises(PolynomialInvariantError):
        monomials(2, 1, min_degree=-1)


@SETTINGS
@given(st.lists(st.lists(st.integers(0, 3), min_size=3, max_size=3), min_size=1, max_size=8))
def test_gram_support_is_pairwise_products(rows) -> None:
    basis = normalize_basis(np.array(rows))
    support = gram_support(basis)
    expected = {tuple(int(v) for v in a + b) for a in basis for b in basis}
    assert {tuple(r) for r in support.tolist()} == expected
    assert support.shape[0] == len(expected)
    assert _is_grlex_sorted(support)
    assert np.array_equal(products(basis, basis), support)


@pytest.mark.parametrize("n, d", [(1, 3), (2, 2), (3, 2)])
def test_gram_support_of_dense_basis(n: int, d: int) -> None:
    assert np.array_equal(gram_support(monomials(n, d)), monomials(n, 2 * d))


def test_union_and_normalize() -> None:
    a = np.array([[1, 0], [0, 0]])
    b = np.array([[0, 0], [0, 2]])
    assert union(a, b).tolist() == [[0, 0], [1, 0], [0, 2]]
    assert normalize_basis(np.zeros((0, 2), dtype=np.int64)).shape == (0, 2)


@SETTINGS
@given(st.lists(st.lists(st.integers(0, 3), min_size=2, max_size=2), min_size=0, max_size=6),
       st.lists(st.lists(st.integers(0, 3), min_size=2, max_size=2), min_size=0, max_size=6))
def test_contains_rows(hay, needles) -> None:
    h = np.array(hay, dtype=np.int64).reshape(-1, 2)
    nd = np.array(needles, dtype=np.int64).reshape(-1, 2)
    mask = contains_rows(h, nd)
    hs = {tuple(r) for r in h.tolist()}
    assert mask.tolist() == [tuple(r) in hs for r in nd.tolist()]


def test_newton_prune_motzkin_like() -> None:
    # x^4 y^2 + x^2 y^4 + 1: half Newton polytope is the triangle (0,0), (2,1), (1,2)
    support = np.array([[0, 0], [4, 2], [2, 4]])
    kept = newton_prune(monomials(2, 3), support)
    assert {tuple(r) for r in kept.tolist()} == {(0, 0), (1, 1), (2, 1), (1, 2)}
    # Motzkin itself (extra interior term x^2 y^2) has the same Newton polytope
    motzkin = np.array([[0, 0], [4, 2], [2, 4], [2, 2]])
    assert np.array_equal(newton_prune(monomials(2, 3), motzkin), kept)


def test_newton_prune_keeps_dense_and_handles_empty() -> None:
    # (1 + x^2 + y^2)^2 has Newton polytope = simplex of degree 4: nothing of degree <= 2 is pruned
    x, y = Polynomial.variables(2)
    p = (1 + x ** 2 + y ** 2) ** 2
    assert np.array_equal(newton_prune(monomials(2, 2), p.exps), monomials(2, 2))
    # a homogeneous quartic prunes every monomial that is not of degree 2
    q = x ** 4 + y ** 4
    kept = newton_prune(monomials(2, 2), q.exps)
    assert {tuple(r) for r in kept.tolist()} == {(2, 0), (1, 1), (0, 2)}
    assert newton_prune(monomials(2, 2), np.zeros((0, 2), dtype=np.int64)).shape[0] == 0


def _newton_reference(basis: np.ndarray, support: np.ndarray) -> np.ndarray:
    """One LP per row, no shortcuts: ``2 b`` a convex combination of the support points."""
    from scipy.optimize import linprog

    pts = support.astype(float)
    a_eq = np.vstack([pts.T, np.ones((1, pts.shape[0]))])
    keep = [linprog(np.zeros(pts.shape[0]), A_eq=a_eq, b_eq=np.r_[2.0 * b, 1.0], bounds=(0, None),
                    method="highs").status == 0 for b in basis]
    return basis[np.array(keep, dtype=bool)]


def test_newton_prune_shortcuts_agree_with_one_lp_per_row() -> None:
    # the fast path decides most rows by membership or a separating hyperplane; it must equal the plain LP test
    rng = np.random.default_rng(3)
    for _ in range(120):
        n = int(rng.integers(1, 5))
        support = normalize_basis(rng.integers(0, 5, size=(int(rng.integers(1, 12)), n)))
        basis = monomials(n, 3)
        assert np.array_equal(newton_prune(basis, support), _newton_reference(basis, support))


def test_unique_rows_matches_numpy_and_is_grlex() -> None:
    from nnsos.poly.polynomial import grlex_order, unique_rows

    rng = np.random.default_rng(5)
    for top in (1, 3, 40, 2 ** 40):  # packed words of 1, 2, 6 and 41 bits per exponent
        exps = rng.integers(0, top + 1, size=(300, 9))
        exps = np.vstack([exps, exps[:50]])  # repeated rows
        uniq, inverse = unique_rows(exps)
        assert np.array_equal(uniq[inverse], exps)
        assert uniq.shape[0] == np.unique(exps, axis=0).shape[0]
        assert np.array_equal(grlex_order(uniq), np.arange(uniq.shape[0]))


@pytest.mark.parametrize("nvars, top", [(1, 1), (7, 3), (14, 4), (62, 1), (100, 2), (5, 2 ** 20), (3, 2 ** 40)])
def test_grlex_order_and_unique_rows_match_a_tuple_sort(nvars, top):
    """The packed sort keys order rows exactly as (degree, row) tuples do, across word boundaries and row chunks."""
    from nnsos.poly.polynomial import SORT_CHUNK, grlex_order, unique_rows

    rng = np.random.default_rng(nvars)
    exps = rng.integers(0, top + 1, size=(SORT_CHUNK + 300, nvars))
    exps[::7] = exps[3]  # repeated rows
    order = grlex_order(exps)
    keys = [(int(r.sum()), tuple(int(v) for v in r)) for r in exps[order]]
    assert keys == sorted(keys)
    uniq, inverse = unique_rows(exps)
    assert np.array_equal(uniq[inverse], exps)
    assert len(uniq) == len({tuple(r) for r in exps.tolist()})
    # one packed key per row (few variables, small exponents) or several words: the same strict grlex order
    ukeys = [(int(r.sum()), tuple(int(v) for v in r)) for r in uniq]
    assert ukeys == sorted(set(ukeys))
