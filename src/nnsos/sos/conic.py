"""Conic standard form of an SOS program, presolve, and SDPA export.

:class:`ConicData` is the primal standard form shared by every backend::

    minimize    c @ x + c0
    subject to  A @ x == b
                x in K = R^n_free  x  R_+^n_nonneg  x  S^{s_1}  x ... x  S^{s_k}

Each PSD cone ``S^s`` is stored as ``svec`` (upper triangle, column-major, off-diagonal scaled by sqrt(2);
see :mod:`nnsos.sos.program`). Backends convert to their own conventions and declare them.

:func:`assemble` is the reduction *program -> conic data*; it returns a :class:`ConicMap` whose
:meth:`~ConicMap.to_program` inverts it. :func:`presolve` removes linearly dependent equality rows and
pins free variables that no constraint or objective can see, returning a second invertible map.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp

from nnsos.sos.program import SOSProgram, svec_indices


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
        return self.c.shape[0]

    @property
    def m(self) -> int:
        """Number of equality rows."""
        return self.A.shape[0]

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
class ConicMap:
    """Inverse data of :func:`assemble`: ``x_program[perm] = x_conic``."""

    perm: np.ndarray
    ndec: int

    def to_program(self, x_conic: np.ndarray) -> np.ndarray:
        """Map a conic solution back to the program's decision vector."""
        x = np.zeros(self.ndec)
        x[self.perm] = x_conic
        return x


def assemble(program: SOSProgram) -> tuple[ConicData, ConicMap]:
    """Reduce an :class:`SOSProgram` to :class:`ConicData` (one sparse stack, no per-coefficient loop)."""
    a, b, _ = program.equality_rows()
    c, c0 = program.objective_vector()
    groups: dict[str, list[np.ndarray]] = {"free": [], "nonneg": [], "psd": []}
    psd_sizes = []
    for var in program.variables:
        groups[var.kind].append(np.arange(var.start, var.start + var.length))
    for block in program.blocks:
        psd_sizes.append(block.size)
    perm = np.concatenate([np.concatenate(g) if g else np.zeros(0, int) for g in groups.values()]).astype(np.int64)
    n_free = int(sum(g.size for g in groups["free"]))
    n_nonneg = int(sum(g.size for g in groups["nonneg"]))
    data = ConicData(c[perm], c0, a[:, perm].tocsr(), b, n_free, n_nonneg, psd_sizes)
    return data, ConicMap(perm, program.ndec)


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


def _sdpa_positions(data: ConicData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For every variable: SDPA block number, 1-based row and column in the block, and entry scaling."""
    blk, row, col, scale = [], [], [], []
    number = 1
    for count in (data.n_free, data.n_nonneg):
        if count:
            blk.append(np.full(count, number))
            row.append(np.arange(1, count + 1))
            col.append(np.arange(1, count + 1))
            scale.append(np.ones(count))
            number += 1
    for s in data.psd_sizes:
        r, c = svec_indices(s)
        blk.append(np.full(r.size, number))
        row.append(r + 1)
        col.append(c + 1)
        scale.append(np.where(r == c, 1.0, 1.0 / np.sqrt(2.0)))
        number += 1
    cat = lambda parts, dt: np.concatenate(parts).astype(dt) if parts else np.zeros(0, dt)  # noqa: E731
    return cat(blk, int), cat(row, int), cat(col, int), cat(scale, float)


def write_sdpa(data: ConicData, path: str) -> None:
    """Export in SDPA sparse format, for debugging with other SDP tools.

    Our ``min c@x s.t. A@x = b, x in K`` is SDPA's *dual* problem ``max F_0 . Y s.t. F_i . Y = c_i,
    Y >= 0`` with ``Y`` the block-diagonal matrix of ``x``, SDPA's ``c`` our ``b``, ``F_i`` row ``i`` of
    ``A`` arranged in the block structure of ``K`` (off-diagonal svec entries scaled by ``1/sqrt(2)``), and
    ``F_0 = -C``. A free variable is split as the difference of two diagonal LP entries.
    """
    blocks = []
    if data.n_free:
        blocks.append(-2 * data.n_free)
    if data.n_nonneg:
        blocks.append(-data.n_nonneg)
    blocks.extend(data.psd_sizes)
    blk, row, col, scale = _sdpa_positions(data)
    lines = [f"* nnsos export: {data.m} rows, {data.n} variables, objective constant {data.c0:.17g}", str(data.m),
             str(len(blocks)), " ".join(str(s) for s in blocks), " ".join(f"{v:.17g}" for v in data.b)]
    a = data.A.tocoo()
    free = np.arange(data.n) < data.n_free
    entries = [(np.zeros(np.count_nonzero(data.c), dtype=int), np.flatnonzero(data.c), -data.c[data.c != 0])]
    entries.append((a.row + 1, a.col, a.data))
    for mat_idx, cols, vals in entries:
        for k, j, val in zip(mat_idx, cols, vals):
            lines.append(f"{k} {blk[j]} {row[j]} {col[j]} {val * scale[j]:.17g}")
            if free[j]:
                lines.append(f"{k} {blk[j]} {row[j] + data.n_free} {col[j] + data.n_free} {-val:.17g}")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
