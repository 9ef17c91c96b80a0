"""Monomial bases: dense by degree range, sparse selections, Gram supports and Newton-polytope pruning.

A basis is an ``int64`` exponent matrix of shape ``(s, n)`` with distinct rows in grlex order (the same
invariant as :class:`~nnsos.poly.polynomial.Polynomial`, without coefficients).
"""
from __future__ import annotations

from itertools import combinations_with_replacement
from math import comb
from typing import Sequence

import numpy as np
from scipy.optimize import linprog

from nnsos.errors import PolynomialInvariantError, ProgramTooLarge
from nnsos.poly.polynomial import unique_rows


def normalize_basis(exps: np.ndarray) -> np.ndarray:
    """Remove repeated rows and sort in grlex order."""
    exps = np.asarray(exps, dtype=np.int64)
    if exps.shape[0] == 0:
        return exps
    return unique_rows(exps)[0]


MAX_MONOMIALS = 1_000_000  # rows of one dense basis; far above any Gram basis a solver could handle


def monomial_count(nvars: int, max_degree: int, min_degree: int = 0) -> int:
    """Number of monomials in ``nvars`` variables with ``min_degree <= degree <= max_degree`` (no list built)."""
    if max_degree < min_degree:
        return 0
    below = comb(nvars + min_degree - 1, min_degree - 1) if min_degree > 0 else 0
    return comb(nvars + max_degree, max_degree) - below


def monomials(nvars: int, max_degree: int, min_degree: int = 0, variables: Sequence[int] | None = None) -> np.ndarray:
    """All monomials with ``min_degree <= degree <= max_degree`` in the given variables (default: all).

    Parameters
    ----------
    nvars
        Size of the ambient variable space (length of each exponent row).
    max_degree, min_degree
        Degree range, inclusive.
    variables
        Indices of the variables that may occur; the others get exponent 0.
    """
    if min_degree < 0 or max_degree < min_degree:
        raise PolynomialInvariantError(f"invalid degree range [{min_degree}, {max_degree}]")
    variables = list(range(nvars)) if variables is None else [int(v) for v in variables]
    count = monomial_count(len(variables), max_degree, min_degree)
    if count > MAX_MONOMIALS:
        raise ProgramTooLarge(f"monomial basis of degree {min_degree}..{max_degree} in {len(variables)} variables: "
                              f"{count:,} monomials, more than {MAX_MONOMIALS:,}; lower the degrees",
                              {"monomials": count, "max_monomials": MAX_MONOMIALS})
    rows = []
    for d in range(min_degree, max_degree + 1):
        for combo in combinations_with_replacement(variables, d):
            row = np.zeros(nvars, dtype=np.int64)
            for v in combo:
                row[v] += 1
            rows.append(row)
    if not rows:
        return np.zeros((0, nvars), dtype=np.int64)
    return normalize_basis(np.array(rows))


def union(*bases: np.ndarray) -> np.ndarray:
    """Union of bases (same variable space)."""
    return normalize_basis(np.vstack(bases))


def products(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """All products ``left_i * right_j`` as a basis (the Minkowski sum of the exponent sets)."""
    n = left.shape[1]
    return normalize_basis((left[:, None, :] + right[None, :, :]).reshape(-1, n))


def gram_support(basis: np.ndarray) -> np.ndarray:
    """Monomials ``nu_i * nu_j`` reachable by a Gram form ``nu^T Q nu`` on ``basis``."""
    return products(basis, basis)


def row_positions(haystack: np.ndarray, needles: np.ndarray) -> np.ndarray:
    """For each row of ``needles``, its index in ``haystack`` (whose rows are distinct), ``-1`` where absent."""
    if needles.shape[0] == 0 or haystack.shape[0] == 0:
        return np.full(needles.shape[0], -1, dtype=np.int64)
    inverse = unique_rows(np.vstack([haystack, np.asarray(needles, dtype=np.int64)]))[1]
    where = np.full(int(inverse.max()) + 1, -1, dtype=np.int64)
    where[inverse[: haystack.shape[0]]] = np.arange(haystack.shape[0])
    return where[inverse[haystack.shape[0]:]]


def values_on(haystack: np.ndarray, values: np.ndarray, needles: np.ndarray) -> np.ndarray:
    """``values[i]`` of the row ``i`` of ``haystack`` (distinct rows) equal to each row of ``needles``, zeros where
    none is: the coefficients of a polynomial (``values`` one per term, or one row of columns) on other
    monomials."""
    idx = row_positions(haystack, needles)
    out = np.zeros((idx.size,) + values.shape[1:])
    out[idx >= 0] = values[idx[idx >= 0]]
    return out


def contains_rows(haystack: np.ndarray, needles: np.ndarray) -> np.ndarray:
    """Boolean mask: which rows of ``needles`` occur in ``haystack``."""
    if needles.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    if haystack.shape[0] == 0:
        return np.zeros(needles.shape[0], dtype=bool)
    both = np.vstack([haystack, needles])
    inverse = unique_rows(both)[1]
    return np.isin(inverse[haystack.shape[0]:], inverse[:haystack.shape[0]])


_PRUNE_CACHE: dict[bytes, np.ndarray] = {}
_PRUNE_CACHE_SIZE = 256


def newton_prune(basis: np.ndarray, support: np.ndarray) -> np.ndarray:
    """Keep the rows ``b`` of ``basis`` with ``2 b`` in the convex hull of ``support`` (Reznick's theorem).

    A polynomial with exponent set ``support`` can only be SOS on monomials in half its Newton polytope;
    the others must have zero Gram rows and are removed. Membership is decided by one small LP per row;
    results are memoised on the exponent data (a sequence of SDPs repeats the same structure).
    """
    if basis.shape[0] == 0 or support.shape[0] == 0:
        return basis[:0]
    key = b"%d|" % basis.shape[1] + np.ascontiguousarray(basis).tobytes() + b"|" + np.ascontiguousarray(support).tobytes()
    if key not in _PRUNE_CACHE:
        if len(_PRUNE_CACHE) >= _PRUNE_CACHE_SIZE:
            _PRUNE_CACHE.pop(next(iter(_PRUNE_CACHE)))
        _PRUNE_CACHE[key] = _newton_prune(basis, support)
    return _PRUNE_CACHE[key].copy()


def _newton_prune(basis: np.ndarray, support: np.ndarray) -> np.ndarray:
    """Exact half-Newton-polytope test, cheapest evidence first.

    ``2 b`` in ``support`` keeps ``b``; a separating hyperplane from a few directions (the degree, its negative,
    ``2 b`` itself and ``2 b`` minus the support's centroid) drops it; only rows that neither decides cost an LP.
    """
    twice = 2 * basis
    keep = contains_rows(support, twice)
    pts = support.astype(float)
    centroid = pts.mean(axis=0)
    undecided = np.flatnonzero(~keep)
    out = np.zeros(basis.shape[0], dtype=bool)
    for chunk in np.array_split(undecided, max(1, undecided.size // 512)):
        if chunk.size == 0:
            continue
        t = twice[chunk].astype(float)
        for dirs in (np.ones_like(t), -np.ones_like(t), t, t - centroid):
            out[chunk] |= np.einsum("kn,kn->k", dirs, t) > (pts @ dirs.T).max(axis=0) + 1e-9
    m = pts.shape[0]
    a_eq = np.vstack([pts.T, np.ones((1, m))])
    for i in undecided[~out[undecided]]:
        res = linprog(np.zeros(m), A_eq=a_eq, b_eq=np.concatenate([twice[i], [1.0]]), bounds=(0, None), method="highs")
        keep[i] = res.status == 0
    return basis[keep]
