"""Polynomials whose coefficients are affine in decision variables.

An :class:`AffinePoly` is ``sum_k (A[k, :] @ x + b[k]) z^{exps[k]}`` for a decision vector ``x``. Invariants:
``exps`` rows distinct and grlex-sorted; no row with an all-zero ``A`` row and ``b == 0`` (structural zeros
are dropped, so coefficient matching never emits empty rows).

Every :class:`AffinePoly` also carries an expression tree (:class:`Expr`) recording how it was built. The
sparse matrices serve the solver; the tree serves the independent certificate check, which rebuilds each
identity with plain :class:`~nnsos.poly.polynomial.Polynomial` arithmetic from the returned numbers, and
also computes, for each monomial, the sum of the absolute values of all contributions (for a rigorous
floating-point error bound).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import scipy.sparse as sp

from nnsos.errors import PolynomialInvariantError
from nnsos.poly.batch import PolyBatch
from nnsos.poly.polynomial import Polynomial, monomial_images, unique_rows

GramProvider = Callable[[int], np.ndarray]


# ---------------------------------------------------------------------------------------------- expressions
def _num(values: np.ndarray, mode: str) -> np.ndarray:
    """Numbers as used in each evaluation mode: themselves, magnitudes, or 1 per non-zero (term counting)."""
    if mode == "abs":
        return np.abs(values)
    if mode == "count":
        return (values != 0).astype(float)
    return values


def _poly(p: Polynomial, mode: str) -> Polynomial:
    return p if mode == "value" else Polynomial(p.exps, _num(p.coefs, mode), check=False)


class Expr:
    """Node of the construction tree of an :class:`AffinePoly`; ``evaluate`` rebuilds it numerically.

    ``mode`` is ``"value"`` (the polynomial), ``"abs"`` (every number replaced by its magnitude: per
    monomial, the sum of the magnitudes of all contributions) or ``"count"`` (every non-zero number replaced
    by 1: per monomial, the number of products summed). The last two bound the rounding error.
    """

    def evaluate(self, x: np.ndarray, gram: GramProvider, mode: str = "value") -> Polynomial:
        """Value at decision vector ``x`` in the given mode."""
        raise NotImplementedError


@dataclass(frozen=True)
class ConstExpr(Expr):
    """A fixed polynomial."""

    poly: Polynomial

    def evaluate(self, x, gram, mode="value"):
        return _poly(self.poly, mode)


@dataclass(frozen=True)
class LinearLeaf(Expr):
    """``sum_k scale[k] * x[index[k]] * z^{basis[k]}`` (free polynomials, scalars)."""

    basis: np.ndarray
    index: np.ndarray
    scale: np.ndarray

    def evaluate(self, x, gram, mode="value"):
        c = _num(self.scale * x[self.index], mode)
        return Polynomial.from_terms(self.basis, c, nvars=self.basis.shape[1])


@dataclass(frozen=True)
class GramLeaf(Expr):
    """``nu^T Q nu`` for Gram block ``block`` on monomial basis ``basis`` (rebuilt from the matrix ``Q``)."""

    basis: np.ndarray
    block: int

    def evaluate(self, x, gram, mode="value"):
        return Polynomial.from_gram(self.basis, _num(gram(self.block), mode))


@dataclass(frozen=True, eq=False)
class FixedGramLeaf(Expr):
    """``nu^T Q nu`` for a fixed matrix ``Q`` (a multiplier frozen at an earlier program's proven point); the
    checks prove ``Q`` PSD again, so the polynomial is proven SOS wherever it is used."""

    basis: np.ndarray
    q: np.ndarray
    name: str

    def evaluate(self, x, gram, mode="value"):
        return Polynomial.from_gram(self.basis, _num(self.q, mode))


@dataclass(frozen=True, eq=False)
class GramTimesExpr(Expr):
    """``sum_k (nu^T Q_k nu) P_k``: SOS multipliers on one basis ``nu`` times fixed polynomials ``P_k``, the
    family of thousands of multipliers as one node (evaluated by :meth:`PolyBatch.gram_times`, no loop per
    multiplier). ``Q_k`` is Gram block ``blocks[k]``, or ``fixed[k]`` once frozen (names ``names[k]``);
    ``factors[k]``, when given, names the loop inequalities whose product ``P_k`` is claimed to be, a hint the
    binding checks exactly (:mod:`nnsos.check.binding`)."""

    basis: np.ndarray
    polys: PolyBatch
    blocks: tuple[int, ...]
    factors: tuple[tuple[int, ...], ...] | None = None
    fixed: np.ndarray | None = None
    names: tuple[str, ...] = ()

    def grams(self, gram: GramProvider) -> np.ndarray:
        """The ``(k, s, s)`` stack of Gram matrices."""
        if self.fixed is not None:
            return self.fixed
        s = self.basis.shape[0]
        return np.stack([gram(b) for b in self.blocks]) if self.blocks else np.zeros((0, s, s))

    def evaluate(self, x, gram, mode="value"):
        polys = self.polys if mode == "value" else self.polys.with_coefs(_num(self.polys.coefs, mode))
        return polys.gram_times(self.basis, _num(self.grams(gram), mode))


@dataclass(frozen=True)
class SumExpr(Expr):
    """Sum of terms."""

    terms: tuple[Expr, ...]

    def evaluate(self, x, gram, mode="value"):
        values = [t.evaluate(x, gram, mode) for t in self.terms]
        return Polynomial.sum_all(values, values[0].nvars) if values else None


@dataclass(frozen=True)
class ScaleExpr(Expr):
    """``factor * term`` for a scalar ``factor``."""

    term: Expr
    factor: float

    def evaluate(self, x, gram, mode="value"):
        return self.term.evaluate(x, gram, mode) * float(_num(np.array([self.factor]), mode)[0])


@dataclass(frozen=True)
class MulExpr(Expr):
    """``term * poly`` for a fixed polynomial ``poly``."""

    term: Expr
    poly: Polynomial

    def evaluate(self, x, gram, mode="value"):
        return self.term.evaluate(x, gram, mode) * _poly(self.poly, mode)


@dataclass(frozen=True)
class ProductExpr(Expr):
    """``term * factor`` for a fixed expression ``factor`` (one without decision variables, see
    :meth:`AffinePoly.freeze`), kept as a tree so that the checks see how the factor is built."""

    term: Expr
    factor: Expr

    def evaluate(self, x, gram, mode="value"):
        return self.term.evaluate(x, gram, mode) * self.factor.evaluate(x, gram, mode)


@dataclass(frozen=True)
class ComposeExpr(Expr):
    """``term(subs)``: substitution of fixed polynomials for the variables."""

    term: Expr
    subs: tuple[Polynomial, ...]

    def evaluate(self, x, gram, mode="value"):
        return self.term.evaluate(x, gram, mode).compose([_poly(s, mode) for s in self.subs])


@dataclass(frozen=True)
class FunctionalExpr(Expr):
    """``sum_k weights[k] * coefficient of z^{exps[k]} in term`` as a constant polynomial (e.g. an integral)."""

    term: Expr
    exps: np.ndarray
    weights: np.ndarray

    def evaluate(self, x, gram, mode="value"):
        p = self.term.evaluate(x, gram, mode)
        coefs = np.array([p.coefficient(e) for e in self.exps])
        return Polynomial.constant(p.nvars, float(_num(self.weights, mode) @ coefs))


def _frozen(expr: Expr, x: np.ndarray, gram: GramProvider, names: dict[int, str]) -> Expr:
    """``expr`` with its decision leaves replaced by their values at ``x`` (see :meth:`AffinePoly.freeze`)."""
    if isinstance(expr, GramLeaf):
        return FixedGramLeaf(expr.basis, np.array(gram(expr.block), dtype=float), names.get(expr.block, str(expr.block)))
    if isinstance(expr, LinearLeaf):
        return ConstExpr(expr.evaluate(x, gram))
    if isinstance(expr, GramTimesExpr) and expr.fixed is None:
        return dataclasses.replace(expr, fixed=np.array(expr.grams(gram), dtype=float),
                                   names=tuple(names.get(b, str(b)) for b in expr.blocks))
    if isinstance(expr, SumExpr):
        return SumExpr(tuple(_frozen(t, x, gram, names) for t in expr.terms))
    if isinstance(expr, (ScaleExpr, MulExpr, ComposeExpr, FunctionalExpr, ProductExpr)):
        return dataclasses.replace(expr, term=_frozen(expr.term, x, gram, names))
    return expr


# ---------------------------------------------------------------------------------------------- affine poly
def _combine(exps: np.ndarray, a: sp.csr_matrix, b: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix, np.ndarray]:
    """Sum rows with equal exponents, drop structural zeros, sort grlex (vectorised, no per-row loop)."""
    m, n = exps.shape
    if m == 0:
        return exps, a, b
    uniq, inverse = unique_rows(exps)
    k = uniq.shape[0]
    a = a if isinstance(a, sp.csr_matrix) else sp.csr_matrix(a)
    rows = np.repeat(inverse, np.diff(a.indptr))  # each entry moves to its monomial's row; duplicates are summed
    a2 = sp.csr_matrix((a.data, (rows, a.indices)), shape=(k, a.shape[1]))
    a2.eliminate_zeros()
    b2 = np.bincount(inverse, weights=b, minlength=k)
    keep = (np.diff(a2.indptr) > 0) | (b2 != 0)
    if keep.all():
        return uniq, a2, b2
    return uniq[keep], a2[keep], b2[keep]


class AffinePoly:
    """Polynomial in ``nvars`` variables with coefficients affine in ``ndec`` decision variables.

    Build instances through :class:`~nnsos.sos.program.SOSProgram` (decision variables) or
    :meth:`from_poly` (constants); combine them with ``+``, ``-``, ``*`` (by a fixed polynomial or scalar)
    and :meth:`compose`.
    """

    __slots__ = ("exps", "A", "b", "expr")

    def __init__(self, exps: np.ndarray, a: sp.csr_matrix, b: np.ndarray, expr: Expr) -> None:
        if a.shape[0] != exps.shape[0] or b.shape != (exps.shape[0],):
            raise PolynomialInvariantError(f"inconsistent affine polynomial: {exps.shape[0]} monomials, "
                                           f"A of shape {a.shape}, b of shape {b.shape}")
        self.exps, self.A, self.b, self.expr = exps, a.tocsr(), b, expr

    # ----------------------------------------------------------------- constructors
    @classmethod
    def from_poly(cls, poly: Polynomial, ndec: int = 0) -> "AffinePoly":
        """A fixed polynomial (no decision variables)."""
        return cls(poly.exps.copy(), sp.csr_matrix((poly.nterms, ndec)), poly.coefs.copy(), ConstExpr(poly))

    @classmethod
    def from_leaf(cls, basis: np.ndarray, index: np.ndarray, scale: np.ndarray, ndec: int, expr: Expr) -> "AffinePoly":
        """``sum_k scale[k] x[index[k]] z^{basis[k]}`` with possibly repeated monomials (summed)."""
        k = basis.shape[0]
        a = sp.csr_matrix((scale, (np.arange(k), index)), shape=(k, ndec))
        e, a, b = _combine(np.asarray(basis, dtype=np.int64), a, np.zeros(k))
        return cls(e, a, b, expr)

    # ----------------------------------------------------------------- properties
    @property
    def nvars(self) -> int:
        """Number of polynomial variables."""
        return self.exps.shape[1]

    @property
    def ndec(self) -> int:
        """Number of decision-variable columns."""
        return self.A.shape[1]

    @property
    def is_fixed(self) -> bool:
        """No decision variable occurs (a fixed polynomial with its construction tree)."""
        return self.A.nnz == 0

    def fixed_value(self) -> Polynomial:
        """The polynomial of a fixed affine polynomial (:attr:`is_fixed`)."""
        if not self.is_fixed:
            raise PolynomialInvariantError("fixed_value of an affine polynomial with decision variables")
        return Polynomial.from_terms(self.exps, self.b, nvars=self.nvars)

    def freeze(self, x: np.ndarray, gram: GramProvider, names: dict[int, str] | None = None) -> "AffinePoly":
        """This polynomial at decision values ``x``, as a fixed affine polynomial whose tree keeps the structure:
        Gram leaves become :class:`FixedGramLeaf` (their matrices from ``gram``), linear leaves constants.

        Parameters
        ----------
        x
            Decision values (e.g. the point an identity check proved).
        gram
            Block id -> Gram matrix at ``x`` (the matrices that check proved PSD).
        names
            Block id -> name, recorded in the fixed leaves.
        """
        if self.is_fixed:
            return self
        value = self.value(x)
        return AffinePoly(value.exps.copy(), sp.csr_matrix((value.nterms, self.ndec)), value.coefs.copy(),
                          _frozen(self.expr, x, gram, names or {}))

    def decision_indices(self) -> np.ndarray:
        """Decision variables that occur."""
        return np.unique(self.A.indices)

    # ----------------------------------------------------------------- arithmetic
    def _with_cols(self, ndec: int) -> sp.csr_matrix:
        if self.A.shape[1] == ndec:
            return self.A
        a = self.A.copy()
        a.resize((a.shape[0], ndec))
        return a

    def __add__(self, other: "AffinePoly | Polynomial | float") -> "AffinePoly":
        return AffinePoly.sum([self, self._coerce(other)])

    @staticmethod
    def sum(terms: "list[AffinePoly]") -> "AffinePoly":
        """The sum of several affine polynomials in one coefficient merge, as one flat expression node (a long
        sum stays one level deep, so its expression tree can be pickled and walked without deep recursion)."""
        if not terms:
            raise PolynomialInvariantError("AffinePoly.sum needs at least one term")
        nvars = terms[0].nvars
        if any(t.nvars != nvars for t in terms):
            raise PolynomialInvariantError(f"cannot add affine polynomials in {sorted({t.nvars for t in terms})} variables")
        ndec = max(t.ndec for t in terms)
        e, a, b = _combine(np.vstack([t.exps for t in terms]), sp.vstack([t._with_cols(ndec) for t in terms]).tocsr(),
                           np.concatenate([t.b for t in terms]))
        children = tuple(c for t in terms for c in (t.expr.terms if isinstance(t.expr, SumExpr) else (t.expr,)))
        return AffinePoly(e, a, b, SumExpr(children))

    __radd__ = __add__

    def _coerce(self, other: "AffinePoly | Polynomial | float") -> "AffinePoly":
        if isinstance(other, AffinePoly):
            return other
        if isinstance(other, Polynomial):
            return AffinePoly.from_poly(other, self.ndec)
        return AffinePoly.from_poly(Polynomial.constant(self.nvars, float(other)), self.ndec)

    def __neg__(self) -> "AffinePoly":
        return self * -1.0

    def __sub__(self, other: "AffinePoly | Polynomial | float") -> "AffinePoly":
        return self + (-self._coerce(other))

    def __rsub__(self, other: "Polynomial | float") -> "AffinePoly":
        return (-self) + other

    def __mul__(self, other: "AffinePoly | Polynomial | float") -> "AffinePoly":
        if isinstance(other, AffinePoly):
            if other.is_fixed:
                product = self * other.fixed_value()
                return AffinePoly(product.exps, product.A, product.b, ProductExpr(self.expr, other.expr))
            if self.is_fixed:
                return other * self
            raise PolynomialInvariantError("the product of two affine polynomials is not affine in the decision variables")
        if not isinstance(other, Polynomial):
            f = float(other)
            a, b = (self.A * f).tocsr(), self.b * f
            a.eliminate_zeros()
            keep = (np.diff(a.indptr) > 0) | (b != 0)
            if not keep.all():  # a zero factor or underflow: keep the no-structural-zero invariant
                return AffinePoly(self.exps[keep], a[keep], b[keep], ScaleExpr(self.expr, f))
            return AffinePoly(self.exps, a, b, ScaleExpr(self.expr, f))
        if other.nvars != self.nvars:
            raise PolynomialInvariantError(f"cannot multiply polynomials in {self.nvars} and {other.nvars} variables")
        k, m = other.nterms, self.exps.shape[0]
        exps = (other.exps[:, None, :] + self.exps[None, :, :]).reshape(k * m, self.nvars)
        a = sp.kron(sp.csr_matrix(other.coefs[:, None]), self.A).tocsr()
        b = np.kron(other.coefs, self.b)
        e, a, b = _combine(exps, a, b)
        return AffinePoly(e, a, b, MulExpr(self.expr, other))

    __rmul__ = __mul__

    def compose(self, subs: Sequence[Polynomial]) -> "AffinePoly":
        """Substitute fixed polynomials (in a common variable space) for the variables."""
        if len(subs) != self.nvars:
            raise PolynomialInvariantError(f"compose needs {self.nvars} substitutions, got {len(subs)}")
        m = subs[0].nvars
        images = monomial_images(self.exps, subs, m)
        rows = np.concatenate([np.full(img.nterms, i) for i, img in enumerate(images)]) if images else np.zeros(0, int)
        exps = np.vstack([img.exps for img in images]) if images else np.zeros((0, m), dtype=np.int64)
        coefs = np.concatenate([img.coefs for img in images]) if images else np.zeros(0)
        uniq, inverse = unique_rows(exps)
        mat = sp.csr_matrix((coefs, (inverse, rows)), shape=(uniq.shape[0], self.exps.shape[0]))
        e, a, b = _combine(uniq, (mat @ self.A).tocsr(), mat @ self.b)
        return AffinePoly(e, a, b, ComposeExpr(self.expr, tuple(subs)))

    def functional(self, exps: np.ndarray, weights: np.ndarray) -> "AffinePoly":
        """The scalar ``sum_k weights[k] * [coefficient of z^{exps[k]}]`` (monomials absent here count 0)."""
        w_row = np.zeros(self.exps.shape[0])
        index = {row.tobytes(): i for i, row in enumerate(self.exps)}
        for e, w in zip(np.asarray(exps, dtype=np.int64), weights):
            i = index.get(e.tobytes())
            if i is not None:
                w_row[i] += w
        a = sp.csr_matrix(w_row[None, :] @ self.A)
        const = np.zeros((1, self.nvars), dtype=np.int64)
        return AffinePoly(const, a, np.array([float(w_row @ self.b)]),
                          FunctionalExpr(self.expr, np.asarray(exps, dtype=np.int64), np.asarray(weights, dtype=float)))

    # ----------------------------------------------------------------- evaluation
    def value(self, x: np.ndarray) -> Polynomial:
        """The polynomial for decision values ``x`` (matrix path, used by the solver side)."""
        if self.is_fixed:  # no decision variable: any decision vector (of any program) gives the same value
            return self.fixed_value()
        x = np.asarray(x, dtype=float)
        coefs = self.A @ x[: self.ndec] + self.b
        return Polynomial.from_terms(self.exps, coefs, nvars=self.nvars)
