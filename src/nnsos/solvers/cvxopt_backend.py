"""CVXOPT backend: primal-dual interior point (``cvxopt.solvers.conelp``), full symmetric PSD cones.

CVXOPT solves ``min c'x s.t. G x + s = h, A x = b, s in K`` with ``K`` a product of a non-negative cone
(``dims['l']``), second-order cones (``dims['q']``, unused here) and PSD cones (``dims['s']``). Our
equality rows go into ``A x = b`` unchanged; CVXOPT requires ``rank(A) = p``, so this backend declares
``NEEDS_INDEPENDENT_ROWS`` and :func:`~nnsos.solvers.standard_form.presolve` removes dependent rows first. The
variable cones become ``G x + s = 0`` with ``G = -I`` on the non-negative entries and, for each PSD
block, ``G`` mapping our ``svec`` to ``-vec(Q)``: CVXOPT stores a PSD cone of side ``k`` as *all* ``k*k``
entries of the symmetric matrix in column-major order, without any scaling, so an off-diagonal ``svec``
entry ``v = sqrt(2) Q_ij`` contributes ``-v / sqrt(2)`` at both ``(i, j)`` and ``(j, i)``. Free variables
have no cone row; CVXOPT also requires ``rank([G; A]) = n``, so a free variable that occurs only in the
objective (presolve pins those that occur nowhere) is answered ``UNBOUNDED`` without calling CVXOPT.

Limitations
-----------
CVXOPT has **no time limit**: ``SolverOptions.time_limit`` is ignored (the result's message says so) and
only the iteration cap ``max_iter`` bounds the run. Solver options are passed through the ``options``
keyword of ``conelp`` (a copy of ``cvxopt.solvers.options`` updated with ours), so the global
``cvxopt.solvers.options`` is never modified. CVXOPT's status ``'unknown'`` (early stop at the iteration
cap or on numerical trouble) becomes ``INACCURATE`` with the last iterate when its primal and dual
residuals are below :data:`UNKNOWN_RESIDUAL_TOL` (or ``1000 * tol`` if larger), else
``ITERATION_LIMIT`` (cap reached) or ``NUMERICAL_ERROR``.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from nnsos.solvers.base import Backend, SolverOptions, SolverResult, Status, register
from nnsos.solvers.standard_form import SQRT2, ConicData, svec_indices

UNKNOWN_RESIDUAL_TOL = 1e-6
"""Residual bound under which CVXOPT's ``'unknown'`` last iterate is still reported as ``INACCURATE``."""


def cone_matrix(data: ConicData) -> sp.coo_matrix:
    """The matrix ``G`` of ``G x + s = 0``: ``-I`` on non-negative entries, ``-vec(smat(svec))`` per block.

    Parameters
    ----------
    data
        Conic data in our ``svec`` storage.

    Returns
    -------
    scipy.sparse.coo_matrix
        Shape ``(n_nonneg + sum(k*k), n)``.
    """
    rows, cols, vals = [], [], []
    nn = data.n_nonneg
    rows.append(np.arange(nn))
    cols.append(np.arange(data.n_free, data.n_free + nn))
    vals.append(-np.ones(nn))
    base = nn
    for sl, k in zip(data.psd_slices(), data.psd_sizes):
        r, c = svec_indices(k)
        pos = np.arange(sl.start, sl.stop)
        diag = r == c
        scale = np.where(diag, -1.0, -1.0 / SQRT2)
        # entry (r, c) of a k x k column-major matrix sits at r + c k; off-diagonals also at (c, r)
        rows += [base + r + c * k, base + (c + r * k)[~diag]]
        cols += [pos, pos[~diag]]
        vals += [scale, scale[~diag]]
        base += k * k
    m = base
    return sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m, data.n))


def _to_cvxopt(mat: sp.spmatrix):
    import cvxopt

    coo = sp.coo_matrix(mat)
    return cvxopt.spmatrix(coo.data.astype(float).tolist(), coo.row.astype(int).tolist(),
                           coo.col.astype(int).tolist(), coo.shape)


@register
class CVXOPTBackend(Backend):
    """CVXOPT's ``conelp`` (see the module docstring for conventions and the missing time limit)."""

    NAME = "cvxopt"
    REQUIRED_MODULES = ("cvxopt",)
    PSD_TRIANGLE = "full symmetric, column-major (lower triangle read)"
    SQRT2_SCALING = False
    NEEDS_INDEPENDENT_ROWS = True
    STATUS_MAP = {
        "optimal": Status.OPTIMAL,
        "primal infeasible": Status.INFEASIBLE,
        "dual infeasible": Status.UNBOUNDED,
        "unknown": Status.NUMERICAL_ERROR,  # refined from the residuals in _solve
    }

    @staticmethod
    def solver_options(options: SolverOptions) -> tuple[dict, str | None]:
        """``conelp`` options from ``options`` (``extra`` overrides them) and the KKT solver name, if any."""
        import cvxopt.solvers

        opts = dict(cvxopt.solvers.options)
        opts.update({
            "abstol": float(options.tol),
            "reltol": float(options.tol),
            "feastol": float(options.tol),
            "maxiters": int(options.max_iter),
            "show_progress": bool(options.verbose),
        })
        extra = dict(options.extra)
        kkt = extra.pop("kktsolver", None)
        opts.update(extra)
        return opts, kkt

    def _solve(self, data: ConicData, options: SolverOptions) -> SolverResult:
        import cvxopt
        import cvxopt.solvers

        n = data.n
        loose = self._objective_only_free(data)
        if loose.size:  # CVXOPT would fail its rank test; the objective is unbounded along these columns
            return SolverResult(Status.UNBOUNDED, None, self.NAME, "dual infeasible", 0.0,
                                message=f"free variables {loose[:5].tolist()} occur only in the objective")
        g = cone_matrix(data)
        dims = {"l": int(data.n_nonneg), "q": [], "s": [int(k) for k in data.psd_sizes]}
        c = cvxopt.matrix(np.asarray(data.c, dtype=float).tolist(), (n, 1), "d")
        h = cvxopt.matrix(0.0, (g.shape[0], 1))
        a = _to_cvxopt(data.A)
        b = cvxopt.matrix(np.asarray(data.b, dtype=float).tolist(), (data.m, 1), "d")
        opts, kkt = self.solver_options(options)
        note = "CVXOPT has no time limit; time_limit ignored" if options.time_limit is not None else ""
        t0 = time.perf_counter()
        try:
            sol = cvxopt.solvers.conelp(c, _to_cvxopt(g), h, dims, a, b, kktsolver=kkt, options=opts)
        except ArithmeticError:  # singular KKT system (rank([G; A]) < n): retry with the LDL factorisation
            sol = None
        if kkt is None and (sol is None or str(sol["status"]) != "optimal"):
            # dependent free columns (e.g. equality multipliers h_j h_k - h_k h_j) defeat the default solver
            sol = cvxopt.solvers.conelp(c, _to_cvxopt(g), h, dims, a, b, kktsolver="ldl", options=opts)
        elapsed = time.perf_counter() - t0
        raw = str(sol["status"])
        status = self.map_status(raw)
        iters = int(sol.get("iterations") or 0)
        if raw == "unknown":
            status = self._refine_unknown(sol, options, iters, opts["maxiters"])
        x = None
        if status.has_solution and sol.get("x") is not None:
            x = np.array(sol["x"], dtype=float).ravel()
            if x.shape != (n,) or not np.all(np.isfinite(x)):
                status, x = Status.NUMERICAL_ERROR, None
        elif status.has_solution:
            status = Status.NUMERICAL_ERROR
        obj = float(data.c @ x) + data.c0 if x is not None else None
        message = "; ".join(s for s in (note, self._residual_text(sol)) if s)
        return SolverResult(status, x, self.NAME, raw, elapsed, iters, obj, message)

    @staticmethod
    def _objective_only_free(data: ConicData) -> np.ndarray:
        """Free columns with a cost but no constraint entry (presolve pins those without a cost)."""
        counts = np.diff(sp.csc_matrix(data.A).indptr)[: data.n_free]
        return np.flatnonzero((counts == 0) & (np.asarray(data.c[: data.n_free]) != 0))

    @staticmethod
    def _refine_unknown(sol: dict, options: SolverOptions, iters: int, maxiters: int) -> Status:
        """Status for CVXOPT's ``'unknown'``: inaccurate when the residuals are small, else a failure."""
        pres, dres = sol.get("primal infeasibility"), sol.get("dual infeasibility")
        bound = max(UNKNOWN_RESIDUAL_TOL, 1e3 * float(options.tol))
        if pres is not None and dres is not None and np.isfinite(pres) and np.isfinite(dres) \
                and pres <= bound and dres <= bound:
            return Status.INACCURATE
        return Status.ITERATION_LIMIT if iters >= maxiters else Status.NUMERICAL_ERROR

    @staticmethod
    def _residual_text(sol: dict) -> str:
        pres, dres = sol.get("primal infeasibility"), sol.get("dual infeasibility")
        if pres is None or dres is None:
            return ""
        return f"primal residual {pres:.2e}, dual residual {dres:.2e}"
