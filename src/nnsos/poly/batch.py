"""Many fixed polynomials in one set of arrays, for work vectorised over them (multiplier families).

A :class:`PolyBatch` holds polynomials ``P_0 .. P_{k-1}`` in ``nvars`` variables as one exponent matrix (small
unsigned integers: exponents of multiplier polynomials are small, and the matrix is the bulk of the memory),
one coefficient vector and the offsets of each polynomial's terms. Each polynomial's rows keep the
:class:`~nnsos.poly.polynomial.Polynomial` invariants. The operations are the ones an SOS family of thousands
of scalar multipliers needs without a Python loop per multiplier:

* :meth:`PolyBatch.gram_times` -- ``sum_k (nu^T Q_k nu) P_k`` for Gram matrices ``Q_k`` on one basis ``nu``;
* :meth:`PolyBatch.products` -- ``prod_{i in F_k} G_i`` of the members of another batch, per factor list;
* :meth:`PolyBatch.agree` -- per polynomial, whether two batches agree coefficient-wise to a rounding bound.

Work is done in chunks of at most :data:`CHUNK_ENTRIES` exponent entries, so temporaries stay bounded.
"""
from __future__ import annotations

from typing import Iterator, Sequence

import numpy as np
import scipy.sparse as sp

from nnsos.errors import PolynomialInvariantError
from nnsos.poly.polynomial import Polynomial, combine_terms, monomial_values, pair_exponents, unique_rows

CHUNK_ENTRIES = 1 << 21
"""Exponent entries (rows times variables) materialised at once in :meth:`PolyBatch.gram_times`."""


def _small(exps: np.ndarray) -> np.ndarray:
    """``exps`` in the narrowest unsigned dtype that holds them."""
    top = int(exps.max()) if exps.size else 0
    return exps.astype(np.uint8 if top < 256 else np.uint16 if top < 65536 else np.int64, copy=False)


def _offsets(sizes: np.ndarray) -> np.ndarray:
    """Row offsets of polynomials with ``sizes`` terms each (``0``, then the running sums)."""
    return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)


def _chunks(rows: np.ndarray, nvars: int) -> list[np.ndarray]:
    """Consecutive groups of indices whose ``rows`` (temporary rows of ``nvars`` exponents each) start within one
    budget of :data:`CHUNK_ENTRIES` entries: the unit of work that keeps temporaries bounded."""
    chunk_of = (np.cumsum(rows) - rows) // max(1, CHUNK_ENTRIES // max(1, nvars))
    return np.split(np.arange(rows.size), np.flatnonzero(np.diff(chunk_of)) + 1)


class PolyBatch:
    """Polynomials ``P_0 .. P_{k-1}`` stored as concatenated arrays (see the module docstring).

    Parameters
    ----------
    nvars
        Number of variables.
    exps, coefs
        Terms of all polynomials, those of ``P_k`` in rows ``offsets[k]:offsets[k + 1]`` (each block with the
        :class:`Polynomial` invariants: distinct grlex-sorted rows, non-zero coefficients).
    offsets
        ``k + 1`` non-decreasing row offsets starting at 0.
    """

    __slots__ = ("nvars", "exps", "coefs", "offsets")

    def __init__(self, nvars: int, exps: np.ndarray, coefs: np.ndarray, offsets: np.ndarray) -> None:
        offsets = np.asarray(offsets, dtype=np.int64)
        if offsets.ndim != 1 or offsets.size < 1 or offsets[0] != 0 or np.any(np.diff(offsets) < 0) or (
                offsets[-1] != exps.shape[0] or exps.shape != (coefs.shape[0], nvars)):
            raise PolynomialInvariantError(f"inconsistent polynomial batch: {exps.shape} exponents, "
                                           f"{coefs.shape} coefficients, offsets ending at {offsets[-1:]}")
        self.nvars, self.exps, self.coefs, self.offsets = int(nvars), _small(exps), np.asarray(coefs, float), offsets

    @classmethod
    def of(cls, polys: Sequence[Polynomial], nvars: int) -> "PolyBatch":
        """The batch of ``polys`` (all in ``nvars`` variables)."""
        if any(p.nvars != nvars for p in polys):
            raise PolynomialInvariantError(f"a polynomial batch in {nvars} variables got others")
        sizes = np.array([p.nterms for p in polys], dtype=np.int64)
        top = max((int(p.exps.max()) for p in polys if p.exps.size), default=0)
        dtype = _small(np.array([top])).dtype  # each piece narrowed before stacking: no int64 copy of them all
        exps = np.vstack([p.exps.astype(dtype) for p in polys]) if polys else np.zeros((0, nvars), dtype=dtype)
        coefs = np.concatenate([p.coefs for p in polys]) if polys else np.zeros(0)
        return cls(nvars, exps, coefs, _offsets(sizes))

    @classmethod
    def from_terms(cls, nvars: int, exps: np.ndarray, coefs: np.ndarray, owner: np.ndarray, count: int,
                   table: np.ndarray | None = None) -> "PolyBatch":
        """``count`` polynomials from arbitrary terms tagged by their polynomial (repeats summed, zeros dropped,
        rows sorted), vectorised. With ``table``, ``exps`` are row indices into that monomial table (``M x
        nvars``, any order, repeats allowed), so that only the table is sorted row-wise."""
        owner = np.asarray(owner, dtype=np.int64)
        if table is None:
            mono, mono_of = unique_rows(np.asarray(exps, dtype=np.int64).reshape(-1, nvars))
        else:
            mono, inverse = unique_rows(np.asarray(table, dtype=np.int64).reshape(-1, nvars))
            mono_of = inverse[np.asarray(exps, dtype=np.int64)]
        e, c, o = _combine_owned(mono, mono_of, np.asarray(coefs, float), owner)
        return cls(nvars, e, c, _offsets(np.bincount(o, minlength=count)))

    def indexed(self) -> tuple[np.ndarray, np.ndarray]:
        """``(table, index)``: the distinct monomials (grlex) and, per term, its row in the table (a compact
        form for storage: multiplier polynomials share few monomials)."""
        table, index = unique_rows(self.exps.astype(np.int64))
        return _small(table), index

    def __len__(self) -> int:
        return int(self.offsets.size - 1)

    @property
    def sizes(self) -> np.ndarray:
        """Number of terms of each polynomial."""
        return np.diff(self.offsets)

    @property
    def owner(self) -> np.ndarray:
        """For each term, the index of its polynomial."""
        return np.repeat(np.arange(len(self)), self.sizes)

    def __getitem__(self, k: int) -> Polynomial:
        lo, hi = int(self.offsets[k]), int(self.offsets[k + 1])
        return Polynomial(self.exps[lo:hi].astype(np.int64), self.coefs[lo:hi].copy(), check=False)

    def take(self, index: Sequence[int] | np.ndarray) -> "PolyBatch":
        """The batch of the polynomials ``index`` (in that order)."""
        idx = np.asarray(index, dtype=np.int64)
        rows = self._rows(idx)
        return PolyBatch(self.nvars, self.exps[rows], self.coefs[rows], _offsets(self.sizes[idx]))

    def _rows(self, idx: np.ndarray) -> np.ndarray:
        """The term rows of the polynomials ``idx`` (repeats allowed), in that order."""
        sizes = self.sizes[idx]
        return np.arange(int(sizes.sum())) + np.repeat(self.offsets[idx] - (np.cumsum(sizes) - sizes), sizes)

    def concat(self, other: "PolyBatch") -> "PolyBatch":
        """This batch followed by ``other``."""
        if other.nvars != self.nvars:
            raise PolynomialInvariantError("concat: batches in different numbers of variables")
        dtype = np.promote_types(self.exps.dtype, other.exps.dtype)
        return PolyBatch(self.nvars, np.vstack([self.exps.astype(dtype), other.exps.astype(dtype)]),
                         np.concatenate([self.coefs, other.coefs]),
                         np.concatenate([self.offsets, self.offsets[-1] + other.offsets[1:]]))

    def with_coefs(self, coefs: np.ndarray) -> "PolyBatch":
        """The same monomials with other coefficients (magnitudes or ones, for rounding bounds); zeros are allowed
        here, as such a batch is only read by :meth:`gram_times`."""
        out = object.__new__(PolyBatch)
        out.nvars, out.exps, out.coefs, out.offsets = self.nvars, self.exps, np.asarray(coefs, float), self.offsets
        return out

    def gram_times(self, basis: np.ndarray, q: np.ndarray) -> Polynomial:
        """``sum_k (nu^T Q_k nu) P_k`` for ``nu`` the monomials ``basis`` (``s x nvars``) and ``q`` of shape
        ``(k, s, s)``: every product ``Q_k[a, b] c_t`` once, summed per monomial in one merge."""
        parts_e, parts_c = [], []
        for exps, coefs in self.gram_terms(basis, q, self.coefs):
            ue, uc = combine_terms(exps, coefs)
            parts_e.append(ue)
            parts_c.append(uc)
        if not parts_e:
            return Polynomial.zero(self.nvars)
        return Polynomial.from_terms(np.vstack(parts_e), np.concatenate(parts_c), nvars=self.nvars)

    def gram_terms(self, basis: np.ndarray, q: np.ndarray, coefs: np.ndarray) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """The terms of ``sum_k (nu^T Q_k nu) P_k`` in chunks of at most :data:`CHUNK_ENTRIES` exponent entries:
        exponents and the products ``Q_k[a, b] c_t``, for ``q`` of shape ``(k, s, s, ...)`` and term coefficients
        ``coefs`` of shape ``(terms, ...)`` (trailing axes, e.g. evaluation modes, are kept: ``(rows, ...)``)."""
        basis = np.asarray(basis, dtype=np.int64)
        s = basis.shape[0]
        if q.shape != (len(self), s, s) + coefs.shape[1:]:
            raise PolynomialInvariantError(f"gram_times: expected Gram matrices of shape "
                                           f"{(len(self), s, s) + coefs.shape[1:]}, got {q.shape}")
        pair = pair_exponents(basis)
        qflat = q.reshape((len(self), s * s) + q.shape[3:])
        owner, rest = self.owner, coefs.shape[1:]
        step = max(1, CHUNK_ENTRIES // max(1, s * s * self.nvars))
        for lo in range(0, self.exps.shape[0], step):
            e = self.exps[lo: lo + step].astype(np.int64)
            c = coefs[lo: lo + step]
            yield ((e[:, None, :] + pair[None, :, :]).reshape(-1, self.nvars),
                   (c.reshape((c.shape[0], 1) + rest) * qflat[owner[lo: lo + step]]).reshape((-1,) + rest))

    def values(self, points: np.ndarray) -> np.ndarray:
        """``V[j, k] = P_k(points[j])`` of shape ``(N, k)``: each distinct monomial evaluated once, then one
        sparse product (no evaluation per polynomial)."""
        return self._evaluate(self.indexed(), self.coefs, np.asarray(points, dtype=float))

    def values_and_magnitudes(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`values` at ``points``, and the same with every coefficient replaced by its magnitude at
        ``|points|`` (per evaluation, the sum of the magnitudes of its terms: the scale of its rounding error);
        the monomial table is built once for both."""
        points = np.asarray(points, dtype=float)
        table = self.indexed()
        return self._evaluate(table, self.coefs, points), self._evaluate(table, np.abs(self.coefs), np.abs(points))

    def _evaluate(self, indexed: tuple[np.ndarray, np.ndarray], coefs: np.ndarray, points: np.ndarray) -> np.ndarray:
        """``sum_t coefs[t] m_t(points)`` per polynomial, for the monomial table and term index ``indexed``."""
        table, index = indexed
        weights = sp.csr_matrix((coefs, (index, self.owner)), shape=(table.shape[0], len(self))).T.tocsr()
        out = np.empty((points.shape[0], len(self)))
        step = max(1, CHUNK_ENTRIES // max(1, table.shape[0]))  # points at a time: the monomial matrix stays small
        for lo in range(0, points.shape[0], step):
            mono = monomial_values(table.astype(np.int64), points[lo: lo + step])
            out[lo: lo + step] = np.asarray(weights.dot(mono.T)).T
        return out

    def products(self, factors: Sequence[Sequence[int]]) -> "PolyBatch":
        """``prod_{i in factors[k]} P_i`` for each ``k``, vectorised over the factor lists of each length.

        Raises
        ------
        PolynomialInvariantError
            A factor index is out of range or a factor list is empty.
        """
        lists = [tuple(int(i) for i in f) for f in factors]
        if any(not f or min(f) < 0 or max(f) >= len(self) for f in lists):
            raise PolynomialInvariantError(f"factor lists must name 1 or more of {len(self)} polynomials")
        parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for length in sorted({len(f) for f in lists}):
            which = np.array([k for k, f in enumerate(lists) if len(f) == length], dtype=np.int64)
            idx = np.array([lists[k] for k in which], dtype=np.int64).reshape(-1, length)
            raw = np.prod(self.sizes[idx], axis=1)  # terms before merging, per list
            parts += [self._multiply(idx[chunk], which[chunk]) for chunk in _chunks(raw, self.nvars)]
        if not parts:
            return PolyBatch(self.nvars, np.zeros((0, self.nvars), dtype=np.int64), np.zeros(0), np.zeros(1))
        e = np.vstack([p[0] for p in parts])
        c, o = np.concatenate([p[1] for p in parts]), np.concatenate([p[2] for p in parts])
        order = np.argsort(o, kind="stable")  # each list's terms are in one part, merged and grlex-sorted there
        return PolyBatch(self.nvars, e[order], c[order], _offsets(np.bincount(o, minlength=len(lists))))

    def _multiply(self, idx: np.ndarray, owners: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The merged terms of ``prod_c P_{idx[r, c]}`` for each row ``r``, tagged ``owners[r]`` (exponents narrow)."""
        owner = np.arange(idx.shape[0])
        exps = np.zeros((idx.shape[0], self.nvars), dtype=np.int64)
        coefs = np.ones(idx.shape[0])
        for col in range(idx.shape[1]):  # multiply in one factor at a time, for all rows at once
            factor = idx[owner, col]
            rep, term = np.repeat(np.arange(owner.size), self.sizes[factor]), self._rows(factor)
            exps, coefs, owner = exps[rep] + self.exps[term], coefs[rep] * self.coefs[term], owner[rep]
        e, c, o = _combine_owned(*unique_rows(exps), coefs, owner)
        return _small(e), c, owners[o]

    def agree(self, other: "PolyBatch", rel: float, absolute: float) -> np.ndarray:
        """Per polynomial, whether ``|P_e - O_e| <= rel (|P_e| + |O_e|) + absolute max(|P|, |O|)`` on every
        monomial ``e`` (the rule of :func:`nnsos.check.binding.difference`, vectorised over the batch; batches of
        the same monomials compare term by term, others are merged in chunks of polynomials)."""
        if len(other) != len(self) or other.nvars != self.nvars:
            raise PolynomialInvariantError("agree: batches of different lengths or variable counts")
        scale = np.zeros(len(self))
        np.maximum.at(scale, self.owner, np.abs(self.coefs))
        np.maximum.at(scale, other.owner, np.abs(other.coefs))
        if np.array_equal(self.offsets, other.offsets) and np.array_equal(self.exps, other.exps):
            bad = np.abs(self.coefs - other.coefs) > rel * (np.abs(self.coefs) + np.abs(other.coefs)) + (
                absolute * scale[self.owner])
            return np.bincount(self.owner[bad], minlength=len(self)) == 0
        ok = np.ones(len(self), dtype=bool)
        for chunk in _chunks(np.maximum(self.sizes, other.sizes), self.nvars):
            lo, hi = int(chunk[0]), int(chunk[-1]) + 1
            mine, theirs = slice(self.offsets[lo], self.offsets[hi]), slice(other.offsets[lo], other.offsets[hi])
            owner = np.concatenate([self.owner[mine], other.owner[theirs]])
            signed = np.concatenate([self.coefs[mine], -other.coefs[theirs]])
            mono, mono_of = unique_rows(np.vstack([self.exps[mine], other.exps[theirs]]).astype(np.int64))
            _, row_owner, inverse = _owned_rows(mono, mono_of, owner)
            diff = np.bincount(inverse, weights=signed, minlength=row_owner.size)
            mags = np.bincount(inverse, weights=np.abs(signed), minlength=row_owner.size)
            bad = np.abs(diff) > rel * mags + absolute * scale[row_owner]
            ok[lo:hi] = np.bincount(row_owner[bad] - lo, minlength=hi - lo) == 0
        return ok


def _owned_rows(mono: np.ndarray, mono_of: np.ndarray, owner: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct ``(owner, monomial)`` pairs for terms given as rows ``mono_of`` of the grlex-sorted table ``mono``,
    ordered by owner, then grlex: their exponents, owners, and the inverse map of the terms (one 1-d sort of
    packed keys, not a row-wise ``np.unique``)."""
    m = max(1, mono.shape[0])
    keys, inverse = np.unique(owner.astype(np.int64) * m + mono_of, return_inverse=True)
    return _small(mono)[keys % m], keys // m, inverse.ravel()  # narrow before the rows are copied out


def _combine_owned(mono: np.ndarray, mono_of: np.ndarray, coefs: np.ndarray,
                   owner: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Terms (rows ``mono_of`` of the grlex table ``mono``) summed per (owner, monomial), zeros dropped; rows
    ordered by owner, then grlex within."""
    if mono_of.size == 0:
        return mono[:0], coefs[:0], owner[:0]
    rows, row_owner, inverse = _owned_rows(mono, mono_of, owner)
    summed = np.bincount(inverse, weights=coefs, minlength=rows.shape[0])
    keep = summed != 0.0
    return rows[keep], summed[keep], row_owner[keep]
