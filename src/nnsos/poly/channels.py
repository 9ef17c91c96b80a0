"""Several polynomials on one support, for evaluating a construction tree in all modes in one walk.

The certificate check evaluates each identity's tree (:class:`~nnsos.poly.affine.Expr`) three times: its value,
the magnitudes of all contributions per monomial (``"abs"``) and the number of products summed per monomial
(``"count"``). The three walks do the same monomial arithmetic on different numbers, so :func:`evaluate_modes`
does it once: a :class:`Channels` holds an exponent matrix and one coefficient column per mode, and every sum,
product and substitution merges the exponents once for all columns. Column ``j`` is exactly what
``expr.evaluate(x, gram, MODES[j])`` computes, the same products summed per monomial (tested in
``tests/test_channels.py``); only the order of the floating-point additions may differ, which the rounding
bound the modes serve already allows for.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from nnsos.poly.affine import (ComposeExpr, ConstExpr, Expr, FixedGramLeaf, FunctionalExpr, GramLeaf, GramProvider,
                               GramTimesExpr, LinearLeaf, MulExpr, ProductExpr, ScaleExpr, SumExpr)
from nnsos.poly.basis import values_on
from nnsos.poly.polynomial import Polynomial, monomial_images, pair_exponents, unique_rows

MODES = ("value", "abs", "count")
"""The columns of a :class:`Channels` from :func:`evaluate_modes`, in order."""


def _modes(values: np.ndarray) -> np.ndarray:
    """``values`` as the columns of :data:`MODES`: themselves, magnitudes, 1 per non-zero."""
    values = np.asarray(values, dtype=float)
    return np.stack([values, np.abs(values), (values != 0).astype(float)], axis=-1)


def gram_modes(basis: np.ndarray, q: np.ndarray) -> tuple[Polynomial, Polynomial, Polynomial]:
    """``nu^T Q nu`` in every mode of :data:`MODES`: with ``Q``, ``|Q|`` and ``Q != 0`` (a remainder's value,
    magnitudes and term counts, which an identity's check subtracts resp. adds)."""
    value, mag, count = (Polynomial.from_gram(basis, m) for m in np.moveaxis(_modes(q), -1, 0))
    return value, mag, count


class Channels:
    """Polynomials ``P_0 .. P_{k-1}`` in ``nvars`` variables on one exponent matrix: ``exps`` ``(m, n)`` with
    distinct grlex-sorted rows, ``coefs`` ``(m, k)``, no row zero in every column."""

    __slots__ = ("exps", "coefs")

    def __init__(self, exps: np.ndarray, coefs: np.ndarray) -> None:
        self.exps, self.coefs = exps, coefs

    @classmethod
    def from_terms(cls, exps: np.ndarray, coefs: np.ndarray) -> "Channels":
        """Sum the terms of equal exponent rows in every column, drop rows zero in all, sort grlex."""
        exps = np.asarray(exps, dtype=np.int64)
        if exps.shape[0] == 0:
            return cls(exps, coefs.reshape(0, coefs.shape[1]))
        uniq, inverse = unique_rows(exps)
        summed = np.stack([np.bincount(inverse, weights=coefs[:, j], minlength=uniq.shape[0])
                           for j in range(coefs.shape[1])], axis=1)
        keep = np.any(summed != 0.0, axis=1)
        return cls(uniq[keep], summed[keep])

    @classmethod
    def of(cls, poly: Polynomial) -> "Channels":
        """A fixed polynomial in every mode of :data:`MODES`."""
        return cls(poly.exps, _modes(poly.coefs))

    @staticmethod
    def sum_all(parts: Sequence["Channels"]) -> "Channels":
        """The sum of ``parts`` in one merge."""
        return Channels.from_terms(np.vstack([p.exps for p in parts]), np.vstack([p.coefs for p in parts]))

    def scale(self, factors: np.ndarray) -> "Channels":
        """Column ``j`` times ``factors[j]``."""
        coefs = self.coefs * factors[None, :]
        keep = np.any(coefs != 0.0, axis=1)
        return Channels(self.exps[keep], coefs[keep])

    def __mul__(self, other: "Channels") -> "Channels":
        n = self.exps.shape[1]
        exps = (self.exps[:, None, :] + other.exps[None, :, :]).reshape(-1, n)
        coefs = (self.coefs[:, None, :] * other.coefs[None, :, :]).reshape(-1, self.coefs.shape[1])
        return Channels.from_terms(exps, coefs)

    def compose(self, subs: Sequence["Channels"], nvars: int) -> "Channels":
        """Substitute ``z_i -> subs[i]`` (column by column; ``nvars`` variables after)."""
        k = self.coefs.shape[1]
        one = Channels(np.zeros((1, nvars), dtype=np.int64), np.ones((1, k)))
        images = monomial_images(self.exps, subs, nvars, one)
        pieces = [Channels(img.exps, img.coefs * c[None, :]) for img, c in zip(images, self.coefs)]
        if not pieces:
            return Channels(np.zeros((0, nvars), dtype=np.int64), np.zeros((0, k)))
        return Channels.sum_all(pieces)

    def column(self, j: int) -> Polynomial:
        """Polynomial ``P_j`` (zero coefficients dropped)."""
        keep = self.coefs[:, j] != 0.0
        return Polynomial(self.exps[keep], self.coefs[keep, j], check=False)

    def columns(self) -> list[Polynomial]:
        """Every polynomial, in column order."""
        return [self.column(j) for j in range(self.coefs.shape[1])]

    def on(self, exps: np.ndarray) -> np.ndarray:
        """The coefficient rows at the monomials ``exps`` (zeros where absent), shape ``(len(exps), k)``."""
        return values_on(self.exps, self.coefs, exps)


def _gram_times(node: GramTimesExpr, gram: GramProvider) -> Channels:
    """``sum_k (nu^T Q_k nu) P_k`` in every mode (the terms of :meth:`~nnsos.poly.batch.PolyBatch.gram_times`,
    every mode's product at once)."""
    polys = node.polys
    parts = [Channels.from_terms(exps, coefs)
             for exps, coefs in polys.gram_terms(node.basis, _modes(node.grams(gram)), _modes(polys.coefs))]
    if not parts:
        return Channels(np.zeros((0, polys.nvars), dtype=np.int64), np.zeros((0, len(MODES))))
    return Channels.sum_all(parts)


def evaluate_modes(expr: Expr, x: np.ndarray, gram: GramProvider) -> Channels:
    """``expr`` at decision values ``x`` in every mode of :data:`MODES` in one walk of the tree: column ``j`` is
    ``expr.evaluate(x, gram, MODES[j])``."""
    if isinstance(expr, ConstExpr):
        return Channels.of(expr.poly)
    if isinstance(expr, LinearLeaf):
        return Channels.from_terms(expr.basis, _modes(expr.scale * x[expr.index]))
    if isinstance(expr, (GramLeaf, FixedGramLeaf)):
        q = gram(expr.block) if isinstance(expr, GramLeaf) else expr.q
        return Channels.from_terms(pair_exponents(expr.basis), _modes(np.asarray(q).ravel()))
    if isinstance(expr, GramTimesExpr):
        return _gram_times(expr, gram)
    if isinstance(expr, SumExpr):
        return Channels.sum_all([evaluate_modes(t, x, gram) for t in expr.terms])
    if isinstance(expr, ScaleExpr):
        return evaluate_modes(expr.term, x, gram).scale(_modes(np.array(expr.factor)))
    if isinstance(expr, MulExpr):
        return evaluate_modes(expr.term, x, gram) * Channels.of(expr.poly)
    if isinstance(expr, ProductExpr):
        return evaluate_modes(expr.term, x, gram) * evaluate_modes(expr.factor, x, gram)
    if isinstance(expr, ComposeExpr):
        subs = [Channels.of(s) for s in expr.subs]
        return evaluate_modes(expr.term, x, gram).compose(subs, expr.subs[0].nvars)
    if isinstance(expr, FunctionalExpr):
        inner = evaluate_modes(expr.term, x, gram)
        total = (_modes(expr.weights) * inner.on(expr.exps)).sum(axis=0)
        return Channels.from_terms(np.zeros((1, inner.exps.shape[1]), dtype=np.int64), total[None, :])
    raise TypeError(f"evaluate_modes: unknown expression node {type(expr).__name__}")
