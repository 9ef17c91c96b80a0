"""SCS backend: first-order (ADMM) conic solver, lower-triangle PSD cones.

SCS solves ``min c'x s.t. Ax + s = b, s in K`` with ``K`` a product of a zero cone (``z``), a non-negative
cone (``l``) and PSD cones (``s``), in that order. Our equality rows become the zero cone; the variable cones
become ``-x + s = 0`` rows. SCS stores a PSD cone of side ``k`` as the *lower* triangle in column-major
order (``(0,0), (1,0), ..., (k-1,0), (1,1), (2,1), ...``) with off-diagonal entries scaled by sqrt(2). The
sqrt(2) scaling equals ours, so only a permutation is needed: lower-triangle entry ``(r, c)`` with
``r >= c`` is our upper-triangle entry ``(c, r)``, at ``svec`` position ``r (r + 1) / 2 + c``.

SCS is a first-order method: it needs many more iterations than an interior-point solver and reaches
lower accuracy, so the iteration cap is raised to at least :data:`MIN_ITERS` and the tolerance is floored
at :data:`DEFAULT_EPS` (both overridable through ``SolverOptions.extra``, e.g. ``{"max_iters": 10**6,
"eps_abs": 1e-9}``). An inaccurate answer at the iteration or time limit (SCS's "solved (inaccurate -
reached ...)") is reported as :attr:`~nnsos.solvers.base.Status.INACCURATE` *with* its point, so that the
independent certificate check decides whether it proves anything; the message says which limit was hit.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from nnsos.solvers.base import Backend, SolverOptions, SolverResult, Status, register
from nnsos.solvers.standard_form import ConicData

MIN_ITERS = 100_000
"""Lower bound on SCS's ``max_iters`` (first-order methods need many iterations)."""

DEFAULT_EPS = 1e-7
"""Tightest tolerance asked of SCS by default (tighter ``tol`` values are floored to this)."""

# SCS's integer status values (scs/include/glbopts.h) -> a canonical name used in STATUS_MAP
_STATUS_NAMES = {
    1: "solved",
    2: "solved_inaccurate",
    -1: "unbounded",
    -6: "unbounded_inaccurate",
    -2: "infeasible",
    -7: "infeasible_inaccurate",
    -3: "indeterminate",
    -4: "failed",
    -5: "interrupted",
    0: "unfinished",
}


def scs_psd_permutation(s: int) -> np.ndarray:
    """Index array ``p`` with ``scs_vec = our_svec[p]`` for a PSD block of side ``s``.

    Parameters
    ----------
    s
        Side length of the block.

    Returns
    -------
    numpy.ndarray
        ``p[k]`` is the position in our upper-triangle column-major ``svec`` of the ``k``-th entry of SCS's
        lower-triangle column-major vector.
    """
    if s == 0:
        return np.zeros(0, dtype=np.int64)
    cols = np.concatenate([np.full(s - c, c) for c in range(s)])
    rows = np.concatenate([np.arange(c, s) for c in range(s)])
    # lower (r, c) == upper (c, r), whose svec position is r (r + 1) / 2 + c
    return (rows * (rows + 1) // 2 + cols).astype(np.int64)


def cone_rows(data: ConicData) -> np.ndarray:
    """Column of ``x`` behind each cone row of SCS (non-negative entries, then PSD blocks permuted)."""
    parts = [np.arange(data.n_free, data.n_free + data.n_nonneg, dtype=np.int64)]
    for sl, s in zip(data.psd_slices(), data.psd_sizes):
        parts.append(sl.start + scs_psd_permutation(s))
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


@register
class SCSBackend(Backend):
    """SCS 3.x through its Python API (``scs.SCS(data, cone, **settings).solve()``)."""

    NAME = "scs"
    REQUIRED_MODULES = ("scs",)
    PSD_TRIANGLE = "lower, column-major"
    SQRT2_SCALING = True
    NEEDS_INDEPENDENT_ROWS = False
    STATUS_MAP = {
        "solved": Status.OPTIMAL,
        "solved_inaccurate": Status.INACCURATE,
        "infeasible": Status.INFEASIBLE,
        "infeasible_inaccurate": Status.INFEASIBLE,
        "unbounded": Status.UNBOUNDED,
        "unbounded_inaccurate": Status.UNBOUNDED,
        "indeterminate": Status.NUMERICAL_ERROR,
        "failed": Status.SOLVER_ERROR,
        "interrupted": Status.SOLVER_ERROR,
        "unfinished": Status.SOLVER_ERROR,
    }

    @staticmethod
    def settings(options: SolverOptions) -> dict:
        """SCS settings for ``options`` (``extra`` entries override the derived ones)."""
        eps = max(float(options.tol), DEFAULT_EPS)
        out = {
            "verbose": bool(options.verbose),
            "eps_abs": eps,
            "eps_rel": eps,
            "max_iters": int(max(options.max_iter, MIN_ITERS)),
        }
        if options.time_limit is not None:
            out["time_limit_secs"] = float(options.time_limit)
        out.update(options.extra)
        return out

    def _solve(self, data: ConicData, options: SolverOptions) -> SolverResult:
        import scs

        n, m = data.n, data.m
        cols = cone_rows(data)
        n_cone = cols.size
        lower = sp.csr_matrix((-np.ones(n_cone), (np.arange(n_cone), cols)), shape=(n_cone, n))
        a = sp.vstack([data.A, lower]).tocsc()
        a.sort_indices()
        b = np.concatenate([data.b, np.zeros(n_cone)])
        cone: dict = {}
        if m:
            cone["z"] = int(m)
        if data.n_nonneg:
            cone["l"] = int(data.n_nonneg)
        if data.psd_sizes:
            cone["s"] = [int(s) for s in data.psd_sizes]
        if not cone:  # only free variables and no rows (SCS needs m > 0): nothing constrains x
            unbounded = bool(np.any(data.c != 0))
            return SolverResult(Status.UNBOUNDED if unbounded else Status.OPTIMAL,
                                None if unbounded else np.zeros(n), self.NAME, "no constraints", 0.0,
                                objective=None if unbounded else data.c0)
        t0 = time.perf_counter()
        solver = scs.SCS({"A": a, "b": b, "c": np.asarray(data.c, dtype=float)}, cone, **self.settings(options))
        sol = solver.solve()
        elapsed = time.perf_counter() - t0
        info = sol["info"]
        raw = str(info.get("status", ""))
        name = _STATUS_NAMES.get(int(info.get("status_val", 0)), "unfinished")
        status = self.map_status(name)
        x = np.asarray(sol["x"], dtype=float) if sol.get("x") is not None else None
        if status.has_solution and (x is None or x.shape != (n,) or not np.all(np.isfinite(x))):
            status, x = Status.NUMERICAL_ERROR, None
        message = raw if name == "solved_inaccurate" else ""
        if not status.has_solution:
            x = None
        obj = float(info["pobj"]) + data.c0 if status.has_solution else None
        return SolverResult(status, x, self.NAME, raw, elapsed, int(info.get("iter", 0)), obj, message)
