"""Clarabel backend (default): interior point, native PSD triangle cones.

Clarabel solves ``min 1/2 x'Px + q'x s.t. Ax + s = b, s in K``. Our equality rows become a zero cone; the
variable cones become ``-x + s = 0`` with ``s`` in the non-negative cone and in ``PSDTriangleCone``s, which
use the same upper-triangle column-major order with sqrt(2) scaling as our ``svec``, so no permutation is
needed.

Term sparsity: a Gram entry pinned to zero by its own equality row (a monomial ``nu_i nu_j`` that no other
term of the identity produces) is removed as a variable, so its cone row is structurally empty. Clarabel's
chordal decomposition (on by default) then sees the sparsity pattern of the Gram matrices and splits each
into clique blocks (Agler's theorem: a PSD matrix with a chordal zero pattern is a sum of PSD clique blocks),
which keeps the removed entries exactly zero. ``SolverOptions.term_sparsity = False`` keeps every entry.

Cones that fit: scalar blocks are already the non-negative cone (:mod:`nnsos.solvers.standard_form`); a 2x2
block ``[[a, b], [b, c]]`` (svec ``(a, sqrt2 b, c)``) is PSD iff ``(a + c, a - c, 2 b)`` lies in the second-order
cone ``a + c >= ||(a - c, 2 b)||``, so with ``SolverOptions.second_order`` its cone rows are that linear image
(:data:`PSD2_TO_SOC`) and Clarabel solves it as a second-order cone. The variables, and so the returned point
and every check of it, are the same.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from nnsos.solvers.base import Backend, SolverOptions, SolverResult, Status, register
from nnsos.solvers.standard_form import ConicData, svec_indices


PSD2_TO_SOC = np.array([[1.0, 0.0, 1.0], [1.0, 0.0, -1.0], [0.0, np.sqrt(2.0), 0.0]])
"""svec ``(a, sqrt2 b, c)`` of a 2x2 block -> ``(a + c, a - c, 2 b)``: PSD iff in the second-order cone."""


def variable_cones(data: ConicData, psd2_as_soc: bool) -> tuple[sp.csr_matrix, list[tuple[str, int]]]:
    """The cone rows ``T x`` of the non-free variables (``-T x + s = 0``, ``s`` in the cones) and the cones in row
    order as ``(kind, dimension)``, ``kind`` one of ``"nonneg"``, ``"psd"`` (triangle dimension: the block size),
    ``"soc"``: the identity, except that each 2x2 PSD block becomes :data:`PSD2_TO_SOC` of its svec when
    ``psd2_as_soc`` (built vectorised over the blocks)."""
    n, start = data.n, data.n_free
    n_cone = n - start
    sizes = np.asarray(data.psd_sizes, dtype=np.int64)
    offsets = np.array([sl.start for sl in data.psd_slices()], dtype=np.int64)
    pair = offsets[sizes == 2] if psd2_as_soc else np.zeros(0, dtype=np.int64)
    diag = np.ones(n_cone, dtype=bool)
    for k in range(3):
        diag[pair - start + k] = False
    cols = np.flatnonzero(diag) + start
    t_rows, t_cols = np.nonzero(PSD2_TO_SOC)
    rows = np.concatenate([cols - start, (pair[:, None] - start + t_rows[None, :]).ravel()])
    all_cols = np.concatenate([cols, (pair[:, None] + t_cols[None, :]).ravel()])
    vals = np.concatenate([np.ones(cols.size), np.tile(PSD2_TO_SOC[t_rows, t_cols], pair.size)])
    t = sp.csr_matrix((vals, (rows, all_cols)), shape=(n_cone, n))
    cones = [("nonneg", data.n_nonneg)] if data.n_nonneg else []
    cones += [("soc", 3) if (psd2_as_soc and s == 2) else ("psd", int(s)) for s in sizes]
    return t, cones


def pinned_psd_entries(data: ConicData) -> tuple[np.ndarray, np.ndarray]:
    """Equality rows ``x_k = 0`` on an off-diagonal PSD entry ``k``: ``(rows, distinct columns)``."""
    a = data.A.tocsr()
    count = np.diff(a.indptr)
    single = np.flatnonzero((count == 1) & (data.b == 0))
    cols = a.indices[a.indptr[single]]
    offdiag = np.zeros(data.n, dtype=bool)
    for blk, size in zip(data.psd_slices(), data.psd_sizes):
        rows, cols_in_block = svec_indices(size)
        offdiag[blk] = rows != cols_in_block
    hit = offdiag[cols]
    return single[hit], np.unique(cols[hit])


@register
class ClarabelBackend(Backend):
    """Clarabel through its own Python API."""

    NAME = "clarabel"
    REQUIRED_MODULES = ("clarabel",)
    PSD_TRIANGLE = "upper, column-major"
    SQRT2_SCALING = True
    NEEDS_INDEPENDENT_ROWS = False
    STATUS_MAP = {
        "Solved": Status.OPTIMAL,
        "AlmostSolved": Status.INACCURATE,
        "PrimalInfeasible": Status.INFEASIBLE,
        "AlmostPrimalInfeasible": Status.INFEASIBLE,
        "DualInfeasible": Status.UNBOUNDED,
        "AlmostDualInfeasible": Status.UNBOUNDED,
        "MaxIterations": Status.ITERATION_LIMIT,
        "MaxTime": Status.TIME_LIMIT,
        "NumericalError": Status.NUMERICAL_ERROR,
        "InsufficientProgress": Status.NUMERICAL_ERROR,
    }

    def _solve(self, data: ConicData, options: SolverOptions) -> SolverResult:
        import clarabel

        n = data.n
        n_cone = n - data.n_free
        rows, cols = pinned_psd_entries(data) if options.term_sparsity else (np.zeros(0, int), np.zeros(0, int))
        kept_rows = np.setdiff1d(np.arange(data.m), rows)
        kept_cols = np.setdiff1d(np.arange(n), cols)
        m = kept_rows.size
        lower, kinds = variable_cones(data, options.second_order)
        a = sp.vstack([data.A[kept_rows], -lower]).tocsc()[:, kept_cols]
        b = np.concatenate([data.b[kept_rows], np.zeros(n_cone)])
        make = {"nonneg": clarabel.NonnegativeConeT, "psd": clarabel.PSDTriangleConeT,
                "soc": clarabel.SecondOrderConeT}
        cones = ([clarabel.ZeroConeT(m)] if m else []) + [make[kind](dim) for kind, dim in kinds]
        settings = clarabel.DefaultSettings()
        settings.verbose = options.verbose
        settings.max_iter = options.max_iter
        settings.tol_gap_abs = settings.tol_gap_rel = options.tol
        settings.tol_feas = options.tol
        settings.max_threads = options.threads
        if options.time_limit is not None:
            settings.time_limit = float(options.time_limit)
        for key, value in options.extra.items():
            setattr(settings, key, value)
        t0 = time.perf_counter()
        solver = clarabel.DefaultSolver(sp.csc_matrix((kept_cols.size,) * 2), data.c[kept_cols], a, b, cones,
                                        settings)
        sol = solver.solve()
        elapsed = time.perf_counter() - t0
        raw = str(sol.status)
        status = self.map_status(raw)
        x = None
        if len(sol.x) == kept_cols.size:
            x = np.zeros(n)
            x[kept_cols] = np.asarray(sol.x, dtype=float)
        if x is not None and not np.all(np.isfinite(x)):
            status, x = Status.NUMERICAL_ERROR, None
        obj = float(sol.obj_val) + data.c0 if status.has_solution else None
        return SolverResult(status, x if status.has_solution else None, self.NAME, raw, elapsed,
                            int(sol.iterations), obj)
