"""Exact-cancellation refinement (a projection, judged afterwards by the independent check).

Coefficient rows of an identity whose monomial lies outside the Gram support of its remainder block cannot
be absorbed by the remainder's PSD margin: they must cancel exactly among the other terms (e.g. a constant
multiplier on ``g_i`` in ``I_0`` against a constant multiplier on ``h_j``). An interior-point solver meets
them only to its tolerance (``1e-10``). :func:`refine_free` moves the decision variables *other than the
remainder blocks* (free multipliers first; multiplier scalars and multiplier Gram entries too when free
variables alone cannot do it) by the least-norm correction that solves those rows, in the spirit of the
rounding-and-projection step of Peyrl and Parrilo. Remainder Gram matrices are never changed, and nothing
is made PSD here: the certificate check afterwards judges the refined point on its own (multiplier blocks
must still be PSD, residuals must still be covered), and a refinement that does not help is discarded.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as la

from nnsos.poly.basis import contains_rows, gram_support
from nnsos.sos.program import SOSProgram, live_rows

REFINE_PASSES = 3
"""Least-squares passes per set of movable variables (a pass that does not lower the residual ends them)."""


def outside_rows(program: SOSProgram, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stacked rows ``(A, b)`` (meaning ``A x = b``) of all coefficients outside their remainder's support.

    The support is that of the remainder's *live* monomials at ``x`` (Gram rows not identically zero, e.g.
    after facial reduction), as the certificate check reads it; the refinement never changes remainders, so
    it stays the same.
    """
    mats, rhs = [], []
    for con in program.constraints:
        if con.kind == "nonneg":
            continue
        expr = con.solver_expr(program.gram_polys)
        mask = np.ones(expr.exps.shape[0], dtype=bool)
        if con.block is not None:  # kind "sos": rows inside the remainder's support are absorbed by it
            live = live_rows(con.block.gram(x))
            mask = ~contains_rows(gram_support(con.block.basis[live]), expr.exps)
        if mask.any():
            a = expr.A[mask].toarray()
            full = np.zeros((a.shape[0], program.ndec))
            full[:, : a.shape[1]] = a
            mats.append(full)
            rhs.append(-expr.b[mask])
    if not mats:
        return np.zeros((0, program.ndec)), np.zeros(0)
    return np.vstack(mats), np.concatenate(rhs)


def movable_columns(program: SOSProgram, free_only: bool) -> np.ndarray:
    """Decision variables the refinement may move: free ones, or everything but remainder blocks."""
    remainder = {b.offset for b in program.blocks if b.remainder}
    idx = [np.arange(v.start, v.start + v.length) for v in program.variables
           if v.kind == "free" or (not free_only and v.start not in remainder)]
    return np.concatenate(idx) if idx else np.zeros(0, dtype=int)


def refine_free(program: SOSProgram, x: np.ndarray) -> tuple[np.ndarray, dict]:
    """Least-norm correction of the free variables so that out-of-support rows hold to rounding level.

    Each row is scaled by its magnitude at ``x`` (``sum_j |a_ij x_j| + |b_i|``), the quantity the check's rounding
    bound is proportional to: a row whose terms are ``1e-3`` must then cancel to ``1e-19``, not merely to the
    ``1e-14`` that the large rows of the same least-squares problem allow. ``before``/``after`` in the returned
    info are these relative residuals.
    """
    a, b = outside_rows(program, x)
    if a.shape[0] == 0:
        return x, {"rows": 0, "before": 0.0, "after": 0.0}
    scale = np.abs(a) @ np.abs(x) + np.abs(b)
    scale[scale == 0] = 1.0
    a, b = a / scale[:, None], b / scale
    before = best_after = float(np.abs(a @ x - b).max(initial=0.0))
    best, moved = x, ""
    for free_only in (True, False):
        cols = movable_columns(program, free_only)
        # a residual already at rounding level is left alone: a least-norm correction would only spread
        # tiny non-zeros over coefficients that are exactly zero now
        if cols.size == 0 or best_after <= 1e-15:
            continue
        sub = a[:, cols]
        for _ in range(REFINE_PASSES):  # iterative refinement: each pass solves for the rounding left by the last
            delta, *_ = la.lstsq(sub, -(a @ best - b))
            x2 = best.copy()
            x2[cols] += delta
            after = float(np.abs(a @ x2 - b).max(initial=0.0))
            if not after < best_after:
                break
            best, best_after, moved = x2, after, "free" if free_only else "all multipliers"
    snapped = snap_zeros(program, a, best)
    after = float(np.abs(a @ snapped - b).max(initial=0.0))
    count = int(np.sum(snapped != best))
    if count and after <= best_after:
        best, best_after = snapped, after
    info: dict = {"rows": int(a.shape[0]), "before": before, "after": best_after}
    if moved:
        info["moved"] = moved
    if count and best is snapped:
        info["snapped"] = count
    return best, info


def snap_zeros(program: SOSProgram, a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x`` with the movable variables of the rows ``a`` that lie below the resolution of ``x`` (``eps max|x|``)
    set to exactly zero (kept by :func:`refine_free` only where no row gets worse).

    A row whose exact solution is zero (the linear part ``b`` of a ``V`` whose linearisation has no eigenvalue 1:
    ``(I - A^T) b = 0``) is met only by exact zeros; a least-squares correction leaves ``1e-30``-sized values
    whose row then has a residual of its own size, a real one that the check rightly rejects.
    """
    cols = movable_columns(program, free_only=False)
    cols = cols[np.any(a[:, cols] != 0, axis=0)]
    tiny = cols[np.abs(x[cols]) <= np.finfo(float).eps * np.abs(x).max(initial=0.0)]
    out = x.copy()
    out[tiny] = 0.0
    return out
