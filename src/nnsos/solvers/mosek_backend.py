"""MOSEK backend (Optimizer API, ``mosek.Task``): interior point with native PSD matrix variables.

Our ``min c@x + c0 s.t. A@x = b`` maps to MOSEK as follows. Free and non-negative scalars become MOSEK
scalar variables (bounds ``fr`` and ``lo 0``). Each PSD block of side ``k`` becomes a matrix variable
``barX_j`` (``appendbarvars``). MOSEK enters a matrix coefficient ``barA_ij`` by its *lower* triangle and
takes the full inner product ``<barA_ij, barX_j> = sum_{p,q} (barA_ij)_{pq} (barX_j)_{pq}``, so a lower
entry ``w`` at ``(p, q)``, ``p > q``, contributes ``2 w X_pq``. Our ``svec`` entry for the off-diagonal pair
``(q, p)`` is ``v = sqrt(2) X_pq``, hence a coefficient ``a`` on ``v`` becomes ``w = a / sqrt(2)`` (diagonal
entries are unscaled). The same holds for the objective's ``barC``. On the way back, ``getbarxj`` returns
the lower triangle column-major, whose off-diagonal entries are multiplied by sqrt(2) and permuted into our
upper-triangle column-major ``svec``.

Availability requires both ``import mosek`` and a licence file or server found where MOSEK looks for it
(``MOSEKLM_LICENSE_FILE`` or ``~/mosek/mosek.lic``); an expired licence is only detected at solve time and
then becomes ``SOLVER_ERROR``. The time limit is MOSEK's ``dparam.optimizer_max_time``.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from nnsos.solvers.base import Backend, SolverOptions, SolverResult, Status, register
from nnsos.solvers.standard_form import SQRT2, ConicData, svec_indices


def licence_found() -> bool:
    """Whether a MOSEK licence file (or licence server entry ``port@host``) is configured."""
    env = os.environ.get("MOSEKLM_LICENSE_FILE", "")
    for part in filter(None, env.split(os.pathsep)):
        p = Path(part).expanduser()
        if "@" in part or p.is_file() or (p.is_dir() and (p / "mosek.lic").is_file()):
            return True
    return (Path.home() / "mosek" / "mosek.lic").is_file()


def lower_to_svec(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions and scales turning MOSEK's packed lower triangle into our ``svec``.

    Returns
    -------
    pos, scale
        ``svec[pos] = barx * scale`` for ``barx`` the lower triangle column-major of a ``k x k`` matrix.
    """
    cols = np.concatenate([np.full(k - c, c) for c in range(k)]) if k else np.zeros(0, int)
    rows = np.concatenate([np.arange(c, k) for c in range(k)]) if k else np.zeros(0, int)
    pos = rows * (rows + 1) // 2 + cols  # lower (r, c) is upper (c, r) in our svec
    return pos.astype(np.int64), np.where(rows == cols, 1.0, SQRT2)


def _psd_coordinates(data: ConicData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For every PSD column of ``x``: block index, lower-triangle row and column, and coefficient scale."""
    blk, low_r, low_c, scale = [], [], [], []
    for j, k in enumerate(data.psd_sizes):
        r, c = svec_indices(k)  # upper (r, c) with r <= c; MOSEK wants the lower entry (c, r)
        blk.append(np.full(r.size, j))
        low_r.append(c)
        low_c.append(r)
        scale.append(np.where(r == c, 1.0, 1.0 / SQRT2))
    if not blk:
        z = np.zeros(0, dtype=np.int64)
        return z, z, z, np.zeros(0)
    return (np.concatenate(blk), np.concatenate(low_r), np.concatenate(low_c), np.concatenate(scale))


@register
class MosekBackend(Backend):
    """MOSEK through its Optimizer API (see the module docstring for the PSD conventions)."""

    NAME = "mosek"
    REQUIRED_MODULES = ("mosek",)
    PSD_TRIANGLE = "lower, column-major (sparse symmetric triplets)"
    SQRT2_SCALING = False
    NEEDS_INDEPENDENT_ROWS = False
    STATUS_MAP = {
        "optimal": Status.OPTIMAL,
        "integer_optimal": Status.OPTIMAL,
        "prim_and_dual_feas": Status.INACCURATE,
        "prim_feas": Status.INACCURATE,
        "dual_feas": Status.NUMERICAL_ERROR,
        "prim_infeas_cer": Status.INFEASIBLE,
        "dual_infeas_cer": Status.UNBOUNDED,
        "prim_illposed_cer": Status.NUMERICAL_ERROR,
        "dual_illposed_cer": Status.NUMERICAL_ERROR,
        "unknown/trm_max_time": Status.TIME_LIMIT,
        "unknown/trm_max_iterations": Status.ITERATION_LIMIT,
        "unknown/trm_stall": Status.NUMERICAL_ERROR,
        "unknown/trm_numerical_problem": Status.NUMERICAL_ERROR,
        "unknown/ok": Status.NUMERICAL_ERROR,
    }

    @classmethod
    def available(cls) -> bool:
        """True only when ``mosek`` imports *and* a licence is configured."""
        return super().available() and licence_found()

    def build_task(self, data: ConicData, options: SolverOptions):
        """A ``mosek.Task`` holding ``data`` and ``options`` (needs no licence; the caller closes it)."""
        import mosek

        i32 = np.int32
        n_scal = data.n_free + data.n_nonneg
        task = mosek.Task()
        if options.verbose:
            task.set_Stream(mosek.streamtype.log, lambda msg: print(msg, end=""))
        task.appendvars(n_scal)
        if n_scal:
            keys = [mosek.boundkey.fr] * data.n_free + [mosek.boundkey.lo] * data.n_nonneg
            low = np.concatenate([np.full(data.n_free, -np.inf), np.zeros(data.n_nonneg)])
            task.putvarboundslice(0, n_scal, keys, low, np.full(n_scal, np.inf))
        if data.psd_sizes:
            task.appendbarvars([int(k) for k in data.psd_sizes])
        task.appendcons(data.m)
        if data.m:
            b = np.asarray(data.b, dtype=float)
            task.putconboundslice(0, data.m, [mosek.boundkey.fx] * data.m, b, b)
        blk, low_r, low_c, scale = _psd_coordinates(data)
        coo = sp.coo_matrix(data.A)
        scal = coo.col < n_scal
        if np.any(scal):
            task.putaijlist(coo.row[scal].astype(i32), coo.col[scal].astype(i32), coo.data[scal].astype(float))
        psd = ~scal
        if np.any(psd):
            p = coo.col[psd] - n_scal
            task.putbarablocktriplet(coo.row[psd].astype(i32), blk[p].astype(i32), low_r[p].astype(i32),
                                     low_c[p].astype(i32), (coo.data[psd] * scale[p]).astype(float))
        c = np.asarray(data.c, dtype=float)
        if n_scal:
            task.putclist(np.arange(n_scal, dtype=i32), c[:n_scal])
        nz = np.flatnonzero(c[n_scal:])
        if nz.size:
            task.putbarcblocktriplet(blk[nz].astype(i32), low_r[nz].astype(i32), low_c[nz].astype(i32),
                                     (c[n_scal:][nz] * scale[nz]).astype(float))
        task.putcfix(float(data.c0))
        task.putobjsense(mosek.objsense.minimize)
        task.putintparam(mosek.iparam.num_threads, int(options.threads))
        task.putintparam(mosek.iparam.intpnt_max_iterations, int(options.max_iter))
        for par in (mosek.dparam.intpnt_co_tol_rel_gap, mosek.dparam.intpnt_co_tol_pfeas,
                    mosek.dparam.intpnt_co_tol_dfeas):
            task.putdouparam(par, float(options.tol))
        if options.time_limit is not None:
            task.putdouparam(mosek.dparam.optimizer_max_time, float(options.time_limit))
        for name, value in options.extra.items():  # e.g. {"MSK_IPAR_INTPNT_SCALING": "MSK_SCALING_NONE"}
            task.putparam(str(name), str(value))
        return task

    def _solve(self, data: ConicData, options: SolverOptions) -> SolverResult:
        import mosek

        t0 = time.perf_counter()
        try:
            with self.build_task(data, options) as task:
                trm = task.optimize()
                elapsed = time.perf_counter() - t0
                return self._read(task, data, trm, elapsed)
        except mosek.Error as exc:
            return SolverResult(Status.SOLVER_ERROR, None, self.NAME, str(getattr(exc, "errno", "mosek.Error")),
                                time.perf_counter() - t0, message=str(exc))

    def _read(self, task, data: ConicData, trm, elapsed: float) -> SolverResult:
        """Status, primal point in our order and diagnostics from a solved task."""
        import mosek

        itr = mosek.soltype.itr
        trm_name = str(trm).split(".")[-1]
        if not task.solutiondef(itr):
            return SolverResult(self.map_status(f"unknown/{trm_name}"), None, self.NAME, f"undefined/{trm_name}",
                                elapsed)
        solsta = str(task.getsolsta(itr)).split(".")[-1]
        raw = f"unknown/{trm_name}" if solsta == "unknown" else solsta
        status = self.map_status(raw)
        iters = int(task.getintinf(mosek.iinfitem.intpnt_iter))
        if not status.has_solution:
            return SolverResult(status, None, self.NAME, raw, elapsed, iters)
        n_scal = data.n_free + data.n_nonneg
        x = np.zeros(data.n)
        x[:n_scal] = np.asarray(task.getxx(itr), dtype=float)[:n_scal]
        for j, (sl, k) in enumerate(zip(data.psd_slices(), data.psd_sizes)):
            pos, scale = lower_to_svec(k)
            seg = np.zeros(sl.stop - sl.start)
            seg[pos] = np.asarray(task.getbarxj(itr, j), dtype=float) * scale
            x[sl] = seg
        if not np.all(np.isfinite(x)):
            return SolverResult(Status.NUMERICAL_ERROR, None, self.NAME, raw, elapsed, iters)
        return SolverResult(status, x, self.NAME, raw, elapsed, iters, float(task.getprimalobj(itr)),
                            f"termination {trm_name}")
