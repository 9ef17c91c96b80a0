"""Conic standard form shared by every backend, its PSD storage convention, and presolve.

:class:`ConicData` is the primal standard form::

    minimize    c @ x + c0
    subject to  A @ x == b
                x in K = R^n_free  x  R_+^n_nonneg  x  S^{s_1}  x ... x  S^{s_k}

Each PSD cone ``S^s`` is stored as ``svec(Q)``: the upper triangle in column-major order
(``(0,0), (0,1), (1,1), (0,2), ...``) with off-diagonal entries scaled by ``sqrt(2)``, so that
``<Q, Q'> = svec(Q) . svec(Q')`` (:func:`svec_indices`, :func:`svec`, :func:`smat`). Backends convert to
their own conventions and declare them. :func:`presolve` removes linearly dependent equality rows and
pins free variables that no constraint or objective can see, returning an invertible map.

This module is the boundary between SOS programs and solvers: ``nnsos.sos`` reduces a program to
:class:`ConicData`, and nothing here knows about polynomials.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp

SQRT2 = float(np.sqrt(2.0))


def svec_indices(s: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column of each ``svec`` entry of an ``s x s`` matrix (upper triangle, column-major)."""
    cols = np.concatenate([np.full(j + 1, j) for j in range(s)]) if s else np.zeros(0, int)
    rows = np.concatenate([np.arange(j + 1) for j in range(s)]) if s else np.zeros(0, int)
    return rows, cols


def svec(q: np.ndarray) -> np.ndarray:
    """``svec`` of a symmetric matrix (off-diagonal entries scaled by sqrt(2))."""
    rows, cols = svec_indices(q.shape[0])
    return np.where(rows == cols, 1.0, SQRT2) * q[rows, cols]


def smat(v: np.ndarray, s: int) -> np.ndarray:
    """Symmetric ``s x s`` matrix from its ``svec`` (inverse of :func:`svec`)."""
    rows, cols = svec_indices(s)
    q = np.zeros((s, s))
    vals = np.where(rows == cols, v, v / SQRT2)
    q[rows, cols] = vals
    q[cols, rows] = vals
    return q


@dataclass
class ConicData:
    """``min c@x + c0  s.t.  A@x = b,  x in R^f x R_+^l x S^{s_1} x ...`` (svec storage)."""

    c: np.ndarray
    c0: float
    A: sp.csr_matrix
    b: np.ndarray
    n_free: int
    n_nonneg: int
    psd_sizes: list[int]

    @property
    def n(self) -> int:
        """Number of scalar variables."""
        return int(self.c.shape[0])

    @property
    def m(self) -> int:
        """Number of equality rows."""
        return int(self.A.shape[0])

    def psd_slices(self) -> list[slice]:
        """Slices of ``x`` holding each PSD block's ``svec``."""
        out, start = [], self.n_free + self.n_nonneg
        for s in self.psd_sizes:
            k = s * (s + 1) // 2
            out.append(slice(start, start + k))
            start += k
        return out

    def summary(self) -> dict:
        """Sizes for reports."""
        return {"psd_blocks": list(self.psd_sizes), "n_eq": int(self.m), "n_vars": int(self.n)}


@dataclass
class PresolveMap:
    """Inverse data of :func:`presolve`: kept rows, kept free columns and the full variable count."""

    kept_rows: np.ndarray
    kept_cols: np.ndarray
    n_full: int
    dropped_rows: int
    pinned_free: int
    dependent_check_skipped: bool = False

    def to_full(self, x_reduced: np.ndarray) -> np.ndarray:
        """Pinned variables are zero."""
        x = np.zeros(self.n_full)
        x[self.kept_cols] = x_reduced
        return x


class PresolveInfeasible(Exception):
    """Raised when presolve proves the equality system inconsistent."""


def _independent_rows(a: np.ndarray, tol: float) -> np.ndarray:
    """Indices of a maximal set of linearly independent rows (QR with column pivoting of ``a.T``)."""
    if a.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    _, r, piv = la.qr(a.T, mode="economic", pivoting=True)
    diag = np.abs(np.diag(r))
    rank = int(np.sum(diag > tol * max(diag.max(initial=0.0), 1.0)))
    return np.sort(piv[:rank])


def presolve(data: ConicData, remove_dependent: bool = True, tol: float = 1e-10,
             dense_limit: int = 40_000_000) -> tuple[ConicData, PresolveMap]:
    """Drop empty and linearly dependent equality rows; pin free variables that nothing sees.

    Parameters
    ----------
    data
        Assembled conic data.
    remove_dependent
        Remove linearly dependent rows (needed by CVXOPT); skipped when ``m * n > dense_limit``.
    tol
        Relative rank tolerance of the pivoted QR.
    dense_limit
        Largest ``rows * columns`` for which the rank test densifies ``A``.

    Raises
    ------
    PresolveInfeasible
        When an empty row has a non-zero right-hand side or a dependent row is inconsistent.
    """
    a, b = data.A.tocsr(), data.b
    nnz_rows = np.diff(a.indptr) > 0
    if np.any(~nnz_rows & (np.abs(b) > tol)):
        raise PresolveInfeasible("an identity has a monomial no decision variable can match")
    rows = np.flatnonzero(nnz_rows)
    skipped = bool(remove_dependent and rows.size * data.n > dense_limit)
    if remove_dependent and rows.size and not skipped:
        dense = a[rows].toarray()
        keep = _independent_rows(dense, tol)
        sol, *_ = la.lstsq(dense[keep], b[rows][keep])
        if np.max(np.abs(dense @ sol - b[rows]), initial=0.0) > 1e-7 * max(1.0, np.abs(b).max(initial=0.0)):
            raise PresolveInfeasible("the coefficient-matching equations are inconsistent")
        rows = rows[keep]
    a = a[rows]
    used = np.zeros(data.n, dtype=bool)
    used[np.unique(a.indices)] = True
    used |= data.c != 0
    cols = np.arange(data.n)
    free_unused = (~used) & (cols < data.n_free)
    kept_cols = cols[~free_unused]
    n_free = data.n_free - int(free_unused.sum())
    reduced = ConicData(data.c[kept_cols], data.c0, a[:, kept_cols].tocsr(), b[rows], n_free,
                        data.n_nonneg, list(data.psd_sizes))
    return reduced, PresolveMap(rows, kept_cols, data.n, data.m - rows.size, int(free_unused.sum()), skipped)
