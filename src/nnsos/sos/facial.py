"""Partial facial reduction with the diagonal cone (Permenter and Parrilo), by linear programming.

Many SOS programs of this project are not strictly feasible: the identity forces some Gram diagonal
entries (and non-negative scalars) to zero, e.g. a monomial ``x^2 dlambda`` whose square nothing else can
produce. Interior-point solvers then struggle (numerical errors), and the returned multipliers carry tiny
negative eigenvalues in those directions.

One reduction step finds ``y`` with ``z = A^T y`` *diagonal-non-negative* on the cone (zero on free
variables and off-diagonal Gram entries, ``>= 0`` on Gram diagonals and non-negative scalars) and
``b^T y = 0``. For every feasible ``x``, ``z . x = y^T b = 0``, so each entry with ``z > 0`` is zero:
its scalar is fixed to 0, and its Gram row and column are removed. Steps repeat until none is found.
This only ever shrinks the feasible set to the face that contains it; the certificate check judges the
final answer as always, so a wrong detection can cost feasibility but never soundness.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from nnsos.solvers.standard_form import ConicData, svec_indices


@dataclass
class FacialMap:
    """Inverse data: the kept columns of the original conic vector and the removed entry counts."""

    kept: np.ndarray
    n_full: int
    removed_scalars: int = 0
    removed_monomials: int = 0
    rounds: int = 0

    def to_full(self, x: np.ndarray) -> np.ndarray:
        """Removed entries are zero."""
        out = np.zeros(self.n_full)
        out[self.kept] = x
        return out


def _layout(data: ConicData) -> tuple[np.ndarray, np.ndarray, list[tuple[int, np.ndarray, np.ndarray]]]:
    """Column classes: diag-like (>= 0 on the diagonal cone), zero-required, and per-block svec positions."""
    n = data.n
    sign = np.zeros(n, dtype=int)  # 1: z >= 0 allowed, 0: z must be 0
    sign[data.n_free: data.n_free + data.n_nonneg] = 1
    blocks = []
    start = data.n_free + data.n_nonneg
    for s in data.psd_sizes:
        r, c = svec_indices(s)
        sign[start + np.flatnonzero(r == c)] = 1
        blocks.append((start, r, c))
        start += r.size
    return sign, np.flatnonzero(sign == 1), blocks


def _find_face(data: ConicData, tol: float) -> np.ndarray:
    """Indices of columns (Gram diagonals or scalars) proven zero by one LP, possibly empty."""
    if data.m == 0:
        return np.zeros(0, dtype=int)
    sign, diag_cols, _ = _layout(data)
    at = data.A.T.tocsr()
    zero_cols = np.flatnonzero(sign == 0)
    a_eq = sp.vstack([at[zero_cols], sp.csr_matrix(data.b[None, :])]).tocsc()
    a_ub = sp.vstack([at[diag_cols], -at[diag_cols]]).tocsc()
    b_ub = np.concatenate([np.ones(diag_cols.size), np.zeros(diag_cols.size)])
    cost = -np.asarray(at[diag_cols].sum(axis=0)).ravel()
    res = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=np.zeros(a_eq.shape[0]), bounds=(None, None),
                  method="highs")
    if res.status != 0 or -res.fun <= tol:
        return np.zeros(0, dtype=int)
    z = at[diag_cols] @ res.x
    return diag_cols[z > tol]


def facial_reduce(data: ConicData, max_rounds: int = 5, tol: float = 1e-7) -> tuple[ConicData, FacialMap]:
    """Repeated diagonal facial reduction; returns the reduced data and the map back."""
    kept = np.arange(data.n)
    fmap = FacialMap(kept, data.n)
    for _ in range(max_rounds):
        zero = _find_face(data, tol)
        if zero.size == 0:
            break
        data, keep_local, n_scal, n_mono = _remove(data, zero)
        kept = kept[keep_local]
        fmap.removed_scalars += n_scal
        fmap.removed_monomials += n_mono
        fmap.rounds += 1
    fmap.kept = kept
    return data, fmap


def _remove(data: ConicData, zero: np.ndarray) -> tuple[ConicData, np.ndarray, int, int]:
    """Drop zero scalars and the Gram rows/columns of zero diagonals; returns the kept column indices and the
    numbers of removed scalar variables (non-negative scalars and Gram entries) and of removed monomials."""
    zero_set = set(int(z) for z in zero)
    _, _, blocks = _layout(data)
    keep = [np.arange(data.n_free)]
    nn = np.arange(data.n_free, data.n_free + data.n_nonneg)
    nn_keep = nn[[int(c) not in zero_set for c in nn]] if nn.size else nn
    keep.append(nn_keep)
    sizes, n_mono = [], 0
    for (start, r, c), s in zip(blocks, data.psd_sizes):
        diag_pos = start + np.flatnonzero(r == c)
        alive = np.array([int(p) not in zero_set for p in diag_pos], dtype=bool)
        idx = np.flatnonzero(alive)
        n_mono += s - idx.size
        if idx.size == 0:
            continue
        old = {(int(i), int(j)): start + k for k, (i, j) in enumerate(zip(r, c))}
        rr, cc = svec_indices(idx.size)
        keep.append(np.array([old[(int(idx[i]), int(idx[j]))] for i, j in zip(rr, cc)], dtype=int))
        sizes.append(int(idx.size))
    cols = np.concatenate(keep).astype(int)
    reduced = ConicData(data.c[cols], data.c0, data.A[:, cols].tocsr(), data.b, data.n_free, int(nn_keep.size), sizes)
    return reduced, cols, int(data.n - cols.size), n_mono
