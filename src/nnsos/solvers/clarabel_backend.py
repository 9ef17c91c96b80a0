"""Clarabel backend (default): interior point, native PSD triangle cones.

Clarabel solves ``min 1/2 x'Px + q'x s.t. Ax + s = b, s in K``. Our equality rows become a zero cone; the
variable cones become ``-x + s = 0`` with ``s`` in the non-negative cone and in ``PSDTriangleCone``s, which
use the same upper-triangle column-major order with sqrt(2) scaling as our ``svec``, so no permutation is
needed.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from nnsos.solvers.base import Backend, SolverOptions, SolverResult, Status, register
from nnsos.sos.conic import ConicData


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

        n, m = data.n, data.m
        n_cone = n - data.n_free
        lower = sp.hstack([sp.csr_matrix((n_cone, data.n_free)), -sp.identity(n_cone, format="csr")])
        a = sp.vstack([data.A, lower]).tocsc()
        b = np.concatenate([data.b, np.zeros(n_cone)])
        cones = [clarabel.ZeroConeT(m)] if m else []
        if data.n_nonneg:
            cones.append(clarabel.NonnegativeConeT(data.n_nonneg))
        cones.extend(clarabel.PSDTriangleConeT(s) for s in data.psd_sizes)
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
        solver = clarabel.DefaultSolver(sp.csc_matrix((n, n)), data.c, a, b, cones, settings)
        sol = solver.solve()
        elapsed = time.perf_counter() - t0
        raw = str(sol.status)
        status = self.map_status(raw)
        x = np.asarray(sol.x, dtype=float) if len(sol.x) == n else None
        if x is not None and not np.all(np.isfinite(x)):
            status, x = Status.NUMERICAL_ERROR, None
        obj = float(sol.obj_val) + data.c0 if status.has_solution else None
        return SolverResult(status, x if status.has_solution else None, self.NAME, raw, elapsed,
                            int(sol.iterations), obj)
