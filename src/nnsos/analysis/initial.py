"""Initial solution of Algorithm 1 (``alg:AlternatingLocalStability``, its ENSURE clause).

The Algorithm needs ``P > 0`` with ``P - A_lin^T P A_lin > 0`` and problem A feasible for ``(alpha_0, x^T P x)``.
The paper takes ``P - A_lin^T P A_lin = I``. Any other ``P`` meeting the clause is as valid, and its shape
matters: Algorithm 1 only grows the region, so it keeps the tilt of the first ellipse. :func:`iqc_start` takes
the ellipse of method ``iqc`` (``start: iqc``): on the 64 tanh neurons of ``pendulum_yin`` the linearisation's
ellipse admits no problem A at any level once the smooth functions' cuts have constant multipliers
(``cut_multipliers: constant``), while the ``iqc`` ellipse is feasible at 0.975 of its own level (measured).
:func:`inscribed_lyapunov_P` picks the largest such ellipse inside a polytope, for example the set a
controller was designed for.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as la
from scipy.optimize import minimize

from nnsos.analysis.iqc import check_quadratic_P, quadratic_form, quadratic_lyapunov_P, search_iqc
from nnsos.analysis.options import IQCOptions
from nnsos.analysis.progress import ProgressFn
from nnsos.errors import InputError
from nnsos.models.loop import NeuralLoop
from nnsos.models.semialgebraic import LoopSets, build_loop_sets
from nnsos.poly.polynomial import Polynomial


KINK_TOL = 1e-6  # one-sided slopes differing by more than this mark a kink
LOCAL_BOX = 1e-3  # the box of the loop "near 0": this fraction of the cuts' box (or of the unit box)


def kinks_at_equilibrium(loop: NeuralLoop) -> list[str]:
    """Names of the neurons whose activation has a kink at its equilibrium pre-activation (one-sided slopes differ:
    ReLU networks without biases), where the linearisation is undefined."""
    w0 = loop.neurons(np.zeros((1, loop.n)))[0]
    v0 = loop.D @ w0 + loop.b
    out = []
    for i, act in enumerate(loop.activations):
        h = 1e-7 * (1.0 + abs(float(v0[i])))
        f = act.forward(np.array([v0[i] - h, v0[i], v0[i] + h]))
        if abs((f[2] - f[1]) - (f[1] - f[0])) / h > KINK_TOL:
            out.append(loop.neuron_names[i])
    return out


def _near_zero(sets: LoopSets) -> LoopSets:
    """The loop sets with the cuts of a small box around 0, whose pinched sectors leave the smooth functions their
    slopes at the equilibrium (the sets themselves for an implicit network, which has no interval bounds)."""
    lo, hi = sets.valid_box if sets.valid_box is not None else (-np.ones(sets.n), np.ones(sets.n))
    try:
        return build_loop_sets(sets.loop, bounds_box=(LOCAL_BOX * lo, LOCAL_BOX * hi))
    except InputError:
        return sets


def initial_sigma_q(sets: LoopSets, p: np.ndarray | None = None, solver: str = "clarabel"
                    ) -> tuple[Polynomial | None, str]:
    """``x^T P x`` with ``P - A_lin^T P A_lin = I``, or the given ``P``; ``None`` with a reason when there is none.

    With kinks at the equilibrium the linearisation is undefined. When the successor map is affine in the lifts,
    ``P`` is then a common quadratic Lyapunov function of the loop near 0
    (:func:`~nnsos.analysis.iqc.quadratic_lyapunov_P` on the cuts of a small box: every local activation pattern
    of the kinks, the smooth functions' slopes at 0), and a given ``P`` must be one. Where none is found, or the
    successor map is not affine, the start is that of the linearisation with the kinks' averaged slopes when it is
    Schur: only a start (problem A at ``alpha_0`` decides, and the certificate is checked as always). A given ``P``
    that is not symmetric with ``P - A_lin^T P A_lin`` positive definite (the Algorithm's ENSURE clause), or in the
    kinked case not such a common Lyapunov function, is an :class:`~nnsos.errors.InputError`."""
    a = sets.loop.linearization()
    rho = float(max(abs(np.linalg.eigvals(a)))) if a.size else 0.0
    kinks, note = kinks_at_equilibrium(sets.loop), ""
    if kinks and max((q.degree for q in sets.xplus), default=1) <= 1:
        why = f"{len(kinks)} neurons with kinks at the equilibrium (linearisation undefined)"
        near = _near_zero(sets)
        if p is None:
            p, found = quadratic_lyapunov_P(near, solver)
            if p is not None:
                return quadratic_form(sets, p), f"{why}; {found}"
            if rho >= 1.0 - 1e-9:
                return None, f"{why}; {found}: no initial solution"
            note = f"{why}; {found}, so the start is the averaged linearisation's (problem A decides); "
        else:
            p = np.asarray(p, dtype=float)
            sym = 0.5 * (p + p.T) if p.ndim == 2 and p.shape[0] == p.shape[1] else p
            if p.shape != a.shape or not np.allclose(p, p.T) or not check_quadratic_P(near, sym, solver):
                raise InputError(f"initial_P: {why}, so it must be a symmetric {a.shape[0]}x{a.shape[0]} common "
                                 "quadratic Lyapunov function of the loop's quadratic constraints near 0; this one is "
                                 "not")
            return quadratic_form(sets, sym), f"{why}; the given P is a common quadratic Lyapunov function near 0"
    if rho >= 1.0 - 1e-9:  # (without kinks the loop near 0 is its linearisation: no quadratic V exists)
        return None, f"{note}the linearisation at the origin has spectral radius {rho:.10g} >= 1: no initial solution"
    if p is None:
        p = la.solve_discrete_lyapunov(a.T, np.eye(a.shape[0]))
    else:
        p = np.asarray(p, dtype=float)
        ok = p.shape == a.shape and np.allclose(p, p.T)
        margin = float(np.linalg.eigvalsh(0.5 * (p + p.T) - a.T @ p @ a).min()) if ok else float("nan")
        if not margin > 0:
            raise InputError(f"initial_P must be a symmetric {a.shape[0]}x{a.shape[0]} matrix with P - A_lin^T P A_lin "
                             f"positive definite (smallest eigenvalue {margin:.3g})")
    return quadratic_form(sets, 0.5 * (p + p.T)), f"{note}A_lin spectral radius {rho:.4g}"


def iqc_start(sets: LoopSets, solver: str = "clarabel", solver_options: dict | None = None,
              progress: ProgressFn | None = None, pairs: bool = False) -> tuple[np.ndarray | None, str]:
    """``P`` of the ``iqc`` ellipse ``{x^T P x <= 1}`` over the loop's box of cuts (method ``iqc`` with its
    default settings, and ``pairs``), or ``None`` and the reason. Only a start: problem A at ``alpha_0`` decides,
    and the ENSURE clause is checked on it as on a given ``initial_P``."""
    claim = search_iqc(sets, IQCOptions(pairs=pairs), solver, solver_options, progress)
    record = claim.extra.get("iqc")
    if record is None:
        return None, f"start 'iqc': no quadratic-constraint ellipse ({claim.failure or claim.solver_status})"
    return np.asarray(record["P"], dtype=float), f"start: the iqc ellipse (area {record['ellipse_area']:.4g})"


def inscribed_lyapunov_P(a_lin: np.ndarray, halfspaces: np.ndarray, margin: float = 1e-3) -> np.ndarray:
    """``P`` of the largest ellipse ``{x^T P x <= 1}`` inside ``{x : a_i^T x <= b_i}`` with ``P - A_lin^T P A_lin
    > 0``.

    With ``X = P^{-1}``: maximise ``log det X`` subject to ``a_i^T X a_i <= b_i^2`` (the ellipse is inside each
    half-space) and ``X - A_lin X A_lin^T >= margin tr(X) I`` (equivalent to the Lyapunov inequality for ``P``,
    by a Schur complement). The problem is concave; it is solved with SLSQP over a Cholesky factor of ``X``.

    Parameters
    ----------
    a_lin
        The closed loop's linearisation at the origin (Schur stable).
    halfspaces
        Rows ``[a_i, b_i]`` with ``b_i > 0`` (the origin strictly inside).
    margin
        Relative margin of the Lyapunov inequality.
    """
    a_lin = np.asarray(a_lin, dtype=float)
    h = np.asarray(halfspaces, dtype=float)
    n = a_lin.shape[0]
    if h.ndim != 2 or h.shape[1] != n + 1 or np.any(h[:, n] <= 0):
        raise InputError(f"halfspaces: expected rows [a_1..a_{n}, b] with b > 0 (origin inside), got shape {h.shape}")
    a, b = h[:, :n], h[:, n]
    rows, cols = np.tril_indices(n)

    def x_of(theta: np.ndarray) -> np.ndarray:
        low = np.zeros((n, n))
        low[rows, cols] = theta
        return low @ low.T

    def lyapunov(theta: np.ndarray) -> float:
        x = x_of(theta)
        return float(np.linalg.eigvalsh(x - a_lin @ x @ a_lin.T)[0] - margin * np.trace(x))

    start = np.eye(n)[rows, cols] * 0.5 * float(np.min(b / np.linalg.norm(a, axis=1)))
    cons = [{"type": "ineq", "fun": lambda t: b ** 2 - np.einsum("ij,jk,ik->i", a, x_of(t), a)},
            {"type": "ineq", "fun": lyapunov}]
    res = minimize(lambda t: -np.linalg.slogdet(x_of(t))[1], start, constraints=cons, method="SLSQP",
                   options={"maxiter": 500, "ftol": 1e-12})
    if not res.success or lyapunov(res.x) < -0.5 * margin * np.trace(x_of(res.x)):  # within SLSQP's tolerance
        raise RuntimeError(f"largest Lyapunov ellipse in the polytope: SLSQP failed ({res.message})")
    p = np.linalg.inv(x_of(res.x))
    return 0.5 * (p + p.T)
