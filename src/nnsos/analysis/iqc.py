"""Method ``iqc``: the quadratic-constraint invariant ellipsoid of Yin, Seiler and Arcak (IEEE TAC 2021), as a baseline.

The loop's nonlinearities (activations and plant functions) are described by the *quadratic constraints* among
the loop sets: the inequalities ``g_i >= 0`` and equalities ``h_k = 0`` that are quadratic forms in the shifted
coordinates ``dz`` (the pinched sectors ``(s - m d)(L d - s) >= 0`` of the smooth functions, with their local
slopes over the box of the cuts, and the ReLU complementarity ``y (y - v) = 0``; optionally the products
``g_i g_j`` of the linear homogeneous inequalities, such as ``y_i >= 0``, ``y_j - v_j >= 0``). With
``V = x^T P x`` one SDP states::

    V(x) - V(x+) - ||x||^2 - sum_i lambda_i g_i - sum_k p_k h_k      SOS (a PSD quadratic form in dz)
    (x_k - lo_k)(hi_k - x_k) - c_k (gamma - V)                       SOS in x, for every state k

with ``lambda_i >= 0`` and ``c_k = (1 - 1e-3) hi_k^2 / gamma`` fixed (the box ``[lo, hi] = [-hi, hi]`` of the cuts
is symmetric about the equilibrium). The search (margin ``1e-3 ||x||^2``, ``gamma = 1``, so the box sets the scale
of ``P``) minimises ``trace(W P)``: ``W = diag(hi^2)`` first, then ``W = P_prev^{-1}`` (a majorisation of
``log det P``, so each step enlarges the ellipse); the certificate is the same ellipse with the theorem's margin,
``V = (1 + 1e-3) x^T P x / 1e-3`` on ``gamma = 1e3`` (margin ``1e-2`` or ``5e-2`` where that does not check),
its multipliers found by a feasibility solve.

**Theorem.** For a state ``x`` of ``E = {V <= gamma}``, ``E`` lies in the box (second identity), so the true lifted
point satisfies every constraint used, and the first identity gives ``V(x+) <= V(x) - ||x||^2``: ``E`` is
invariant, ``V >= ||x||^2`` on it and ``V`` decreases strictly, so ``E`` lies in the region of attraction (LAS).
Unlike Algorithm 1's decrease (which holds on ``Q`` only, ``eq:LocalLyapunovDecreaseCond``), this decrease
holds wherever the constraints do, so invariance needs no identity of its own.

:func:`quadratic_lyapunov_P` solves the first identity alone (no box, no objective): a common quadratic Lyapunov
function of the loop's quadratic constraints, which starts Algorithm 1 on networks with kinks at the equilibrium.
"""
from __future__ import annotations

import copy
import hashlib

import numpy as np

from nnsos.analysis.claim import Claim, Proof, SearchClock
from nnsos.analysis.multipliers import accumulate, free_times_all, pair_batch, remainder_basis, sos_times_all
from nnsos.analysis.options import IQCOptions
from nnsos.analysis.progress import Emitter, ProgressFn
from nnsos.errors import InputError
from nnsos.models.semialgebraic import LoopSets
from nnsos.poly.affine import AffinePoly
from nnsos.poly.basis import monomials
from nnsos.poly.batch import PolyBatch
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.program import SOSProgram

BOX_SHRINK = 1.0 - 1e-3
"""``c_k = BOX_SHRINK hi_k^2``: the box identity's constant Gram entry ``(1 - BOX_SHRINK) hi_k^2`` stays positive."""
MARGINS = (1e-3, 1e-2, 5e-2)
"""The certified ``V`` is ``(1 + margin)`` times the (rescaled) optimum, so that its identities hold with a PSD
margin: the first margin whose feasibility solve passes the certificate check."""
CHECK_MARGIN = 1e-3
"""Relative decrease :func:`check_quadratic_P` requires: ``V(x) - V(x+) >= CHECK_MARGIN lambda_min(P) ||x||^2``."""
SEARCH_MARGIN = 1e-3
"""Decrease margin of the search (small, so that the box and not the margin sets the scale of ``P``; with ``1e-6``
the rescaled certificate of the 64-neuron pendulum was too badly scaled to check). The certificate is
``V = (1 + margin) x^T P x / SEARCH_MARGIN`` on the level ``1 / SEARCH_MARGIN``: the same ellipse, with the
theorem's margin ``||x||^2``."""


def _form(p: Polynomial, degree: int) -> bool:
    """``p`` is a non-zero form (all monomials) of the given degree."""
    return p.nterms > 0 and bool(np.all(p.exps.sum(axis=1) == degree))


def quadratic_constraints(sets: LoopSets, pairs: bool) -> tuple[PolyBatch, list[tuple[int, ...]]]:
    """The inequalities of ``sets`` that are quadratic forms in ``dz``, and with ``pairs`` the products of its
    linear forms (the quadratic constraints a constant multiplier can use in a quadratic identity), with the
    indices in ``sets.g`` of the factors of each."""
    quad = [i for i, g in enumerate(sets.g) if _form(g, 2)]
    out = PolyBatch.of([sets.g[i] for i in quad], sets.nz)
    factors: list[tuple[int, ...]] = [(i,) for i in quad]
    if pairs:
        linear = [i for i, g in enumerate(sets.g) if _form(g, 1)]
        ij, products = pair_batch([sets.g[i] for i in linear], sets.nz)
        out, factors = out.concat(products), factors + [(linear[a], linear[b]) for a, b in ij]
    return out, factors


def _successor_check(sets: LoopSets) -> None:
    bad = max((p.degree for p in sets.xplus), default=1)
    if bad > 1:
        raise InputError(f"method iqc needs a successor map affine in the state and the lifting variables (quadratic "
                         f"constraints with V = x^T P x); this loop's has degree {bad}")


def build_qc_program(sets: LoopSets, pairs: bool, box_hi: np.ndarray | None = None,
                     fixed_v: Polynomial | None = None, margin: float = 1.0, level: float = 1.0
                     ) -> tuple[SOSProgram, AffinePoly]:
    """The quadratic-constraint program (module docstring); ``V`` is block ``V`` unless ``fixed_v`` is given.

    Parameters
    ----------
    sets
        Loop sets (with the cuts of a symmetric box when ``box_hi`` is given).
    pairs
        Also use the products of the linear homogeneous inequalities.
    box_hi
        Half-widths of the symmetric box whose faces the ellipse must stay inside (``None``: no box identities).
    fixed_v
        A given quadratic ``V``: block ``V``'s coefficients are pinned to it (identity ``V_given``), so the program
        only looks for multipliers.
    margin, level
        The decrease margin ``margin ||x||^2`` (the theorem's is 1; the search uses a small one, so that the box and
        not the margin sets the scale of ``P``) and the level ``gamma`` of the ellipse ``{V <= gamma}``.
    """
    _successor_check(sets)
    nz, n = sets.nz, sets.n
    prog = SOSProgram(nz, list(sets.names))
    v, _ = prog.sos_poly(monomials(nz, 1, 1, range(n)), "V")
    if fixed_v is not None:  # V stays the Gram leaf the theorem names, its coefficients pinned
        prog.add_zero(v - fixed_v, "V_given")
    zv = Polynomial.variables(nz)
    xsq = sum((zv[i] * zv[i] * margin for i in range(n)), Polynomial.zero(nz))
    lhs = v - v.compose(list(sets.xplus) + zv[n:]) - xsq
    quadratic, factors = quadratic_constraints(sets, pairs)
    terms: list[AffinePoly | None] = list(sos_times_all(prog, quadratic, 2, [f"lambda_g{i}" for i in range(len(factors))],
                                                        no_constant=False, factors=factors))
    terms += free_times_all(prog, sets.h, [2] * len(sets.h), [f"p_h{k}" for k in range(len(sets.h))], min_degree=2)
    identity = lhs - accumulate(terms, prog)
    prog.add_sos(identity, remainder_basis(identity, nz, 2, 1), "decrease")
    if box_hi is not None:
        for k in range(n):
            face = (zv[k] + float(box_hi[k])) * (float(box_hi[k]) - zv[k])
            c_k = Polynomial.constant(nz, BOX_SHRINK * float(box_hi[k]) ** 2 / level)
            prog.add_sos(-((level - v) * c_k) + face, monomials(nz, 1, 0, range(n)), f"in_box_{sets.names[k]}")
    return prog, v


def _symmetric_half_widths(sets: LoopSets) -> np.ndarray:
    if sets.valid_box is None:
        raise InputError("method iqc needs iqc.bounds_box (the box over which the local sectors hold)")
    lo, hi = sets.valid_box
    if not np.allclose(-lo, hi, rtol=1e-12, atol=0.0):
        raise InputError(f"iqc.bounds_box: the ellipse is centred at the equilibrium; expected a box symmetric about "
                         f"it, got lo={lo.tolist()}, hi={hi.tolist()}")
    return np.asarray(hi, dtype=float)


def _trace_weight(prog: SOSProgram, v: AffinePoly, w: np.ndarray) -> AffinePoly:
    """``trace(W P)`` for ``V = x^T P x`` as a functional of ``V``'s coefficients."""
    n = w.shape[0]
    exps, weights = [], []
    for i in range(n):
        for j in range(i, n):
            e = np.zeros(prog.nvars, dtype=np.int64)
            e[i] += 1
            e[j] += 1
            exps.append(e)
            weights.append(w[i, i] if i == j else w[i, j])  # coef(x_i x_j) = 2 P_ij, weight 2 W_ij / 2
    return v.functional(np.array(exps), np.array(weights, dtype=float))


def quadratic_form(sets: LoopSets, p: np.ndarray) -> Polynomial:
    """``x^T P x`` in the variables of ``sets``."""
    zv = Polynomial.variables(sets.nz)
    v = Polynomial.zero(sets.nz)
    for i in range(sets.n):
        for j in range(sets.n):
            v = v + zv[i] * zv[j] * float(p[i, j])
    return v


def _p_of(v: Polynomial, n: int) -> np.ndarray:
    p = np.zeros((n, n))
    for e, c in zip(v.exps, v.coefs):
        idx = np.flatnonzero(e[:n])
        if e[:n].sum() == 2 and len(idx) == 1:
            p[idx[0], idx[0]] = c
        elif e[:n].sum() == 2:
            p[idx[0], idx[1]] = p[idx[1], idx[0]] = c / 2
    return p


_LAST_SEARCH: dict[bytes, Claim] = {}
"""The last search's claim under its :func:`_search_key`: method ``iqc`` over the box of a ``start: iqc`` in the
same run (``pendulum_yin``, its peer) solves its SDPs once."""


def _search_key(sets: LoopSets, opts: IQCOptions, solver: str, solver_options: dict | None) -> bytes:
    """A digest of everything :func:`search_iqc` depends on: the loop sets' polynomials, names, equilibrium and
    box, the options ``pairs`` and ``logdet_steps``, the solver and its options."""
    digest = hashlib.sha256(repr((sets.names, sets.n, sets.g_tags, sets.h_tags, opts.pairs, opts.logdet_steps, solver,
                                  sorted((solver_options or {}).items()))).encode())
    for p in [*sets.xplus, *sets.g, *sets.h]:
        digest.update(f"{p.exps.shape}".encode() + np.ascontiguousarray(p.exps).tobytes() + p.coefs.tobytes())
    for a in (sets.lambda0, sets.kept_neurons, *(sets.valid_box or ())):
        digest.update(np.ascontiguousarray(a).tobytes())
    return digest.digest()


def search_iqc(sets: LoopSets, opts: IQCOptions, solver: str = "clarabel", solver_options: dict | None = None,
               progress: ProgressFn | None = None) -> Claim:
    """The largest invariant ellipsoid certified by quadratic constraints (module docstring): claim LAS of
    ``{V <= gamma}``, proof ``iqc`` (identities ``decrease`` and ``in_box_<state>``; ``V_given`` pins ``V``).

    The same search twice in a row (the same :func:`_search_key`) solves once: the second call gets a copy of the
    first one's claim (:data:`_LAST_SEARCH`)."""
    key = _search_key(sets, opts, solver, solver_options)
    if key in _LAST_SEARCH:
        Emitter(progress, method="iqc")("step", "iqc: the same program as earlier in this run; its claim reused")
        return copy.deepcopy(_LAST_SEARCH[key])
    claim = _search(sets, opts, solver, solver_options, progress)
    _LAST_SEARCH.clear()
    _LAST_SEARCH[key] = copy.deepcopy(claim)
    return claim


def _search(sets: LoopSets, opts: IQCOptions, solver: str, solver_options: dict | None,
            progress: ProgressFn | None) -> Claim:
    claim = Claim("iqc", "LAS", sets, lyapunov_block=("iqc", "V"))
    try:
        hi = _symmetric_half_widths(sets)
        _successor_check(sets)
    except InputError as exc:
        claim.failure = str(exc)
        return claim
    say = Emitter(progress, method="iqc")
    clock = SearchClock()
    weight, p_best = np.diag(hi ** 2), None
    for step in range(opts.logdet_steps):
        name = f"log-det step {step + 1}/{opts.logdet_steps}"
        say.building(name)
        prog, v = build_qc_program(sets, opts.pairs, hi, margin=SEARCH_MARGIN)
        prog.minimize(_trace_weight(prog, v, weight))
        clock.built()
        say.solving(name, prog, logdet_step=step + 1)
        sol = clock.solved(prog.solve(solver, **(solver_options or {})))
        if not sol.ok:
            if p_best is None:
                claim.solver_status, claim.sizes = sol.status.value, prog.sizes()
                claim.proofs.append(Proof("iqc", sol, sets))
            break
        p_best = _p_of(sol.value(v), sets.n)
        weight = np.linalg.inv(p_best)
    if p_best is not None:
        # the optimum is on the boundary (singular Gram matrices): the certificate is the slightly smaller ellipse
        # of (1 + margin) P, whose multipliers a feasibility solve finds with a PSD margin
        level = 1.0 / SEARCH_MARGIN
        for margin in MARGINS:  # a larger margin (a slightly smaller ellipse) when the first does not check
            p_cert = (1.0 + margin) * p_best / SEARCH_MARGIN
            prog, v = build_qc_program(sets, opts.pairs, hi, fixed_v=quadratic_form(sets, p_cert), level=level)
            clock.built()
            say.solving("certificate", prog, margin=margin)
            sol = clock.solved(prog.solve(solver, **(solver_options or {})))
            proof = Proof("iqc", sol, sets)
            report = proof.checked()
            clock.checked()
            if report is not None and report.sound:
                break
        claim.proofs = [proof]
        claim.solver_status, claim.sizes = sol.status.value, prog.sizes()
        claim.lyapunov = claim.region = quadratic_form(sets, p_cert)
        claim.region_level = level
        area = float(np.pi / np.sqrt(np.linalg.det(p_cert / level))) if sets.n == 2 else None
        claim.extra["iqc"] = {"P": (p_cert / level).tolist(), "ellipse": "x^T P x <= 1", "ellipse_area": area,
                              "constraints": len(quadratic_constraints(sets, opts.pairs)[1]), "half_widths": hi.tolist()}
        claim.summary = f"quadratic-constraint ellipsoid ({opts.logdet_steps} log-det steps)"
    claim.timing = clock.timing()
    return claim


def quadratic_lyapunov_P(sets: LoopSets, solver: str = "clarabel", pairs: bool = True) -> tuple[np.ndarray | None, str]:
    """A common quadratic Lyapunov function of the loop's quadratic constraints near the equilibrium.

    Solves the decrease identity of :func:`build_qc_program` without box and objective. On a network with kinks at
    the equilibrium (ReLU without biases) the constraints ``y (y - v) = 0`` and the products of ``y >= 0``,
    ``y - v >= 0`` describe every local activation pattern at once, so the result is a common Lyapunov function
    of the piecewise-linear loop near 0 (where the linearisation is undefined).

    Returns
    -------
    tuple
        ``P`` (or ``None``) and a sentence saying what was found.
    """
    try:
        prog, v = build_qc_program(sets, pairs)
    except InputError as exc:
        return None, str(exc)
    sol = prog.solve(solver)
    if not sol.ok:
        return None, (f"no common quadratic Lyapunov function of the loop's quadratic constraints near the "
                      f"equilibrium (solver status {sol.status.value})")
    return _p_of(sol.value(v), sets.n), "common quadratic Lyapunov function of the quadratic constraints near 0"


def check_quadratic_P(sets: LoopSets, p: np.ndarray, solver: str = "clarabel", pairs: bool = True) -> bool:
    """Whether ``x^T P x`` satisfies the decrease identity of :func:`build_qc_program` (multipliers exist), with the
    scale-free margin ``CHECK_MARGIN lambda_min(P) ||x||^2 <= CHECK_MARGIN V``: being a common quadratic Lyapunov
    function does not depend on the scale of ``P`` (the ``iqc`` ellipse's ``P``, on level 1, is small)."""
    low = float(np.linalg.eigvalsh(0.5 * (p + p.T)).min())
    if not low > 0:
        return False
    prog, _ = build_qc_program(sets, pairs, fixed_v=quadratic_form(sets, p), margin=CHECK_MARGIN * low)
    return prog.solve(solver).ok
