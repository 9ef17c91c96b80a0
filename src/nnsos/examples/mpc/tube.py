"""Tube-based robust MPC of the paper's section "MPC Imitation".

Plant (``eq:LocallyStableLinearSystemOpenLoopDefinition``): ``x+ = A x + B sat(u)`` with
``A = [[1, 0.1], [0, 1.05]]``, ``B = [0, 0.1]^T`` and saturation at ``+-1``. The network error enters as
``x+ = A x + B (u_MPC + w)`` with ``|w| <= 0.1`` (``eq:LocallyLinearStableSystemNeuralNetMPCApproximation``).

The controller is ``u_MPC(x) = K_tube (x - z_1) + v_1`` with ``(z, v)`` the solution of
``eq:LocallyLinearStableSystemTubeBasedMPCOptimizationProblem``:

* ``K_tube``, ``P`` -- the LQR gain and the discrete algebraic Riccati solution for ``Q = 5 I``, ``R = 1``
  (``u = K x`` convention, so ``K = -(R + B'PB)^{-1} B'PA``);
* ``E`` -- an outer approximation of the minimal robust positive invariant set
  ``sum_i (A + B K)^i B W`` (Rakovic et al. 2005): the zonotope ``F_s`` with generators
  ``(A + B K)^i B w_max``, ``i < s``, scaled by ``1 / (1 - alpha)`` where ``(A + B K)^s F_s`` is contained in
  ``alpha F_s``. (Rakovic's test ``A^s W in alpha W`` needs a full-dimensional ``W``; ``B W`` is a segment,
  so the equivalent test on ``F_s`` is used: ``F_inf = F_s + A^s F_s + A^2s F_s + ... in F_s / (1 - alpha)``.)
  Its exact H-representation follows from the generators (every edge of a 2-D zonotope is a generator);
* the tightened input set ``U - K E = {|v| <= v_max}`` (eq:LocallyLinearStableSystemTubeBasedMPCTightenedInputConstraints);
* ``X_f`` -- the maximal positive invariant set of ``x+ = (A + B K) x`` under ``|K x| <= v_max``
  (Gilbert and Tan's algorithm, redundancy by LP with HiGHS);
* the condensed QP in ``y = [z_1, v_1 .. v_N]``, solved with daqp.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.optimize import linprog

from nnsos.errors import InputError

A_PLANT = np.array([[1.0, 0.1], [0.0, 1.05]])
B_PLANT = np.array([[0.0], [0.1]])
_INF = 1e30  # daqp's "no bound"


def _daqp():
    try:
        import daqp
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise InputError("the MPC example needs the daqp QP solver: pip install daqp==0.11.0") from exc
    return daqp


def _lp_max(c: np.ndarray, a_ub: np.ndarray, b_ub: np.ndarray, bounds=None) -> tuple[float, bool]:
    """``max c'x s.t. a_ub x <= b_ub`` with HiGHS; returns ``(value, bounded)``."""
    res = linprog(-c, A_ub=a_ub, b_ub=b_ub, bounds=bounds if bounds is not None else (None, None), method="highs")
    if res.status == 3:  # unbounded
        return np.inf, False
    if res.status != 0:
        raise RuntimeError(f"LP failed: {res.message}")
    return -float(res.fun), True


def lqr(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Discrete LQR: ``P`` from the Riccati equation and ``K = -(R + B'PB)^{-1} B'PA`` (``u = K x``)."""
    p = solve_discrete_are(a, b, q, r)
    k = -np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    return k, p


def zonotope_hrep(gens: np.ndarray, tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """H-representation ``{e : H e <= h}`` of the 2-D zonotope ``{G theta : |theta|_inf <= 1}``.

    Each edge of a 2-D zonotope is parallel to a generator, so the normals ``+-perp(g_i)`` (parallel
    generators merged) give every facet; the offsets are the support function ``h(n) = sum_j |n' g_j|``.
    """
    normals: list[np.ndarray] = []
    for g in gens.T:
        nrm = np.linalg.norm(g)
        if nrm <= tol:
            continue
        n = np.array([-g[1], g[0]]) / nrm
        if not any(abs(abs(n @ m) - 1.0) < 1e-10 for m in normals):
            normals.append(n)
    half = np.array(normals)
    h = np.abs(half @ gens).sum(axis=1)
    return np.vstack([half, -half]), np.concatenate([h, h])


def mpi_set(ak: np.ndarray, h0: np.ndarray, b0: np.ndarray, max_iter: int = 200, tol: float = 1e-9
            ) -> tuple[np.ndarray, np.ndarray]:
    """Maximal positive invariant set of ``x+ = A_K x`` under ``h0 x <= b0`` (Gilbert and Tan 1991).

    Adds ``h0 A_K^k x <= b0`` until every new row is redundant (LP), then removes redundant rows.
    """
    hs, bs = [h0], [b0]
    power = np.eye(ak.shape[0])
    for _ in range(max_iter):
        power = power @ ak
        cur_h, cur_b = np.vstack(hs), np.concatenate(bs)
        new = h0 @ power
        if all(_lp_max(row, cur_h, cur_b)[0] <= bi + tol for row, bi in zip(new, b0)):
            break
        hs.append(new)
        bs.append(b0)
    else:
        raise RuntimeError("maximal positive invariant set: no convergence")
    hmat, bvec = np.vstack(hs), np.concatenate(bs)
    keep = np.ones(len(bvec), dtype=bool)
    for i in range(len(bvec)):
        keep[i] = False
        val, bounded = _lp_max(hmat[i], hmat[keep], bvec[keep])
        keep[i] = (not bounded) or val > bvec[i] + tol
    return hmat[keep], bvec[keep]


def mrpi_zonotope(ak: np.ndarray, bw: np.ndarray, s: int, method: str = "outer") -> tuple[np.ndarray, float]:
    """Zonotope approximating the minimal robust positive invariant set ``F_inf = sum_i A_K^i B W`` (Rakovic 2005).

    ``F_s`` has the generators ``A_K^i B w_max``, ``i < s``; ``alpha`` is the least value with
    ``A_K^s F_s`` contained in ``alpha F_s`` (support functions on the facet normals of ``F_s``), so
    ``F_inf = F_s + A_K^s F_inf`` lies in ``F_s / (1 - alpha)``.

    Parameters
    ----------
    method
        ``"outer"`` (default): ``F_s + A_K^s F_s / (1 - alpha)`` (``2 s`` generators), an outer approximation
        that is tight (``A_K^s`` shrinks the ``alpha`` slack) and robust positive invariant to ~1e-8;
        ``"scaled"``: ``F_s / (1 - alpha)`` (``s`` generators), Rakovic's scaling, looser here because
        ``B W`` is a segment and ``F_s`` is thin; ``"sum"``: ``F_s`` itself, an *inner* approximation
        (what the prototype used: ``v_max = 0.849``, feasible-set area 6.89).

    Returns
    -------
    generators, alpha
        ``(2, m)`` generator matrix and ``alpha``.
    """
    fs = np.column_stack([np.linalg.matrix_power(ak, i) @ bw for i in range(s)])
    h_f, h_fv = zonotope_hrep(fs)
    tail = np.linalg.matrix_power(ak, s) @ fs
    alpha = float(np.max(np.abs(h_f @ tail).sum(axis=1) / h_fv))
    if method != "sum" and alpha >= 1:
        raise InputError(f"tube_mpc: alpha = {alpha:.3g} >= 1; increase n_generators")
    if method == "outer":
        return np.hstack([fs, tail / (1.0 - alpha)]), alpha
    if method == "scaled":
        return fs / (1.0 - alpha), alpha
    if method == "sum":
        return fs, alpha
    raise InputError(f"tube_mpc: e_method must be 'outer', 'scaled' or 'sum', got {method!r}")


@dataclass
class TubeMPC:
    """The tube MPC design; ``solve`` evaluates ``u_MPC`` (eq:LocallyLinearStableSystemTubeBasedMPCOptimizationProblem)."""

    A: np.ndarray
    B: np.ndarray
    N: int
    Q: np.ndarray
    R: np.ndarray
    K: np.ndarray            # (1, 2), u = K x
    P: np.ndarray
    E_generators: np.ndarray  # (2, m), see mrpi_zonotope
    E_alpha: float
    E_H: np.ndarray
    E_h: np.ndarray
    v_max: float
    Xf_H: np.ndarray
    Xf_h: np.ndarray
    w_max: float
    qp_H: np.ndarray = field(repr=False)
    phi_end: np.ndarray = field(repr=False)  # z_{N+1} = phi_end @ y

    @property
    def n_vars(self) -> int:
        """Decision variables of the condensed QP, ``y = [z_1, v_1..v_N]``."""
        return 2 + self.N

    def e_invariance_gap(self) -> float:
        """``max_j h_{A_K E + B W}(n_j) - h_E(n_j)`` over the facets of ``E``; ``<= 0`` iff ``E`` is RPI."""
        ak = self.A + self.B @ self.K
        g2 = np.column_stack([ak @ self.E_generators, self.B[:, 0] * self.w_max])
        return float(np.max(np.abs(self.E_H @ g2).sum(axis=1) - self.E_h))

    def _constraints(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows ``[E normals on z_1; X_f on z_{N+1}; v]`` and the x-independent parts of their bounds."""
        half = self.E_H[: len(self.E_h) // 2]
        m = self.n_vars
        rows = np.vstack([np.hstack([half, np.zeros((len(half), self.N))]), self.Xf_H @ self.phi_end,
                          np.hstack([np.zeros((self.N, 2)), np.eye(self.N)])])
        upper = np.concatenate([self.E_h[: len(half)], self.Xf_h, np.full(self.N, self.v_max)])
        lower = np.concatenate([-self.E_h[: len(half)], np.full(len(self.Xf_h), -_INF), np.full(self.N, -self.v_max)])
        assert rows.shape[1] == m
        return rows, upper, lower

    def solve(self, x_batch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``u_MPC(x) = K (x - z_1) + v_1`` for a batch ``(M, 2)``; returns ``(u, feasible)``, ``u = nan`` if infeasible."""
        daqp = _daqp()
        x_batch = np.atleast_2d(np.asarray(x_batch, dtype=float))
        rows, upper, lower = self._constraints()
        n_e = len(self.E_h) // 2
        half = self.E_H[:n_e]
        f = np.zeros(self.n_vars)
        u = np.full(len(x_batch), np.nan)
        feasible = np.zeros(len(x_batch), dtype=bool)
        sense = np.zeros(len(upper), dtype=np.int32)
        for i, x in enumerate(x_batch):
            shift = np.zeros(len(upper))
            shift[:n_e] = half @ x  # x - z_1 in E  <=>  n x - h <= n z_1 <= n x + h
            y, _, flag, _ = daqp.solve(self.qp_H, f, rows, upper + shift, lower + shift, sense)
            if flag == 1:
                feasible[i] = True
                u[i] = float(self.K[0] @ (x - y[:2]) + y[2])
        return u, feasible

    def _ray_lp(self) -> tuple[np.ndarray, np.ndarray]:
        """Constraints ``G [x; y] <= g`` of the QP's feasible polytope in ``(x, y)``."""
        rows, upper, lower = self._constraints()
        n_e = len(self.E_h) // 2
        half = self.E_H[:n_e]
        xcol = np.zeros((len(upper), 2))
        xcol[:n_e] = -half
        g_up = np.hstack([xcol, rows])
        finite = lower > -_INF / 2
        g_lo = -np.hstack([xcol, rows])[finite]
        return np.vstack([g_up, g_lo]), np.concatenate([upper, -lower[finite]])

    def feasible_set(self, n_dirs: int = 360) -> tuple[np.ndarray, float]:
        """Boundary polygon ``(n_dirs, 2)`` of the MPC feasible set and its area (shoelace formula).

        The feasible set is the projection onto ``x`` of the QP's feasible polytope; ray shooting maximises
        ``t`` with ``x = t d`` feasible for ``n_dirs`` directions ``d`` (one LP each, HiGHS).
        """
        g, gv = self._ray_lp()
        pts = np.zeros((n_dirs, 2))
        for k, th in enumerate(np.linspace(0.0, 2 * np.pi, n_dirs, endpoint=False)):
            d = np.array([np.cos(th), np.sin(th)])
            a_ub = np.hstack([g[:, :2] @ d[:, None], g[:, 2:]])
            c = np.zeros(1 + self.n_vars)
            c[0] = 1.0
            t, _ = _lp_max(c, a_ub, gv, bounds=[(0, None)] + [(None, None)] * self.n_vars)
            pts[k] = t * d
        x, y = pts[:, 0], pts[:, 1]
        area = 0.5 * abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1)))
        return pts, area

    def feasible_extent(self) -> np.ndarray:
        """``[max |x1|, max |x2|]`` over the feasible set (LPs; the set is symmetric)."""
        g, gv = self._ray_lp()
        return np.array([_lp_max(np.eye(2 + self.n_vars)[j], g, gv)[0] for j in range(2)])


def tube_mpc(N: int = 10, q: float = 5.0, r: float = 1.0, u_max: float = 1.0, w_max: float = 0.1,
             n_generators: int = 40, e_method: str = "outer") -> TubeMPC:
    """Design the paper's tube MPC (section "MPC Imitation", eq:LocallyLinearStableSystemTubeBasedMPCOptimizationProblem).

    Parameters
    ----------
    N
        Horizon.
    q, r
        Weights ``Q = q I``, ``R = r``.
    u_max, w_max
        Input bound ``U = [-u_max, u_max]`` and disturbance bound ``W = [-w_max, w_max]``.
    n_generators
        Terms ``s`` of the finite sum approximating the minimal robust positive invariant set ``E``.
    e_method
        How ``E`` is built from the ``s``-term sum ``F_s``, see :func:`mrpi_zonotope`.
    """
    if N < 1 or n_generators < 1:
        raise InputError(f"tube_mpc: expected N >= 1 and n_generators >= 1, got {N}, {n_generators}")
    a, b = A_PLANT, B_PLANT
    qm, rm = q * np.eye(2), np.array([[r]])
    k, p = lqr(a, b, qm, rm)
    ak = a + b @ k
    gens, alpha = mrpi_zonotope(ak, b[:, 0] * w_max, n_generators, e_method)
    e_h, e_hv = zonotope_hrep(gens)
    v_max = float(u_max - np.abs(k @ gens).sum())
    if v_max <= 0:
        raise InputError(f"tube_mpc: the tightened input set is empty (v_max = {v_max:.3g})")
    xf_h, xf_hv = mpi_set(ak, np.vstack([k, -k]), np.array([v_max, v_max]))
    # condensed prediction: z_k = phi_k y, y = [z_1, v_1..v_N]
    m = 2 + N
    phi = np.hstack([np.eye(2), np.zeros((2, N))])
    hq = np.zeros((m, m))
    for i in range(N):
        hq += phi.T @ qm @ phi
        e_v = np.zeros((1, m))
        e_v[0, 2 + i] = 1.0
        hq += r * e_v.T @ e_v
        phi = a @ phi + b @ e_v
    hq += phi.T @ p @ phi
    return TubeMPC(a, b, N, qm, rm, k, p, gens, alpha, e_h, e_hv, v_max, xf_h, xf_hv, w_max, 2.0 * hq, phi)
