"""The SDPs of the sequential invariant-set method: problem A and problem B (paper section ``sec:BarrierFunc``).

Both are instances of ``eq:OptimProblemFormulationInvariantLocalAsymptoticStability`` with
``q(x) = alpha - sigma_q(x)`` (``eq:qDefOptimization``) and a fixed ``alpha`` (the line search varies it):

* decrease on ``Q`` (``eq:LocalLyapunovDecreaseCond``)::

      V(x) - V(x+) - ||x||^2 - sum_i sigma_i(x) g_i - m_V(x) q(x) - sum_j p_j h_j   is SOS,

  with ``m_V = sum_{i in I_0} tau_i g_i + x^T S x`` (the products ``g_i q`` that make the region large, and
  a ``q``-multiplier vanishing at the equilibrium, where the condition is tight);
* invariance of ``Q`` (``eq:BarrierCond`` with ``k = 0``)::

      q(x+) - m_Q(x) q(x) - sum_i mu_i(x) g_i - sum_j r_j h_j   is SOS,   m_Q SOS;

* inside the valid box of cuts (only when ``sets.valid_box`` is set, see :mod:`nnsos.models.bounds`), for each
  state ``k``::

      (x_k - lo_k)(hi_k - x_k) - c_k q(x)   is SOS,   c_k >= 0,

  so ``Q`` lies in the box where the cuts among the ``g_i`` hold;
* problem **A** (``eq:SDPFormulationInvariantLocalAsymptoticStabilityProbA``): ``sigma_q`` fixed, the
  multipliers ``m_V, m_Q`` (and ``c_k``) free; problem **B**
  (``eq:SDPFormulationInvariantLocalAsymptoticStabilityProbB``): ``m_V, m_Q`` (and ``c_k``) fixed to A's values
  (at the point the check proved), ``sigma_q`` free (SOS without constant, so ``sigma_q(0) = 0``) and
  ``eq:InvariantLocalAsymptoticStabilityQbSupersetConstraint``: ``sigma_q^A - sigma_q - c (alpha^A -
  sigma_q^A)`` SOS with ``c >= 0`` (so ``Q^A`` is contained in ``Q^B``).

``V`` and ``sigma_q`` depend on the state only, so no successor lifting variables are needed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nnsos.analysis.multipliers import (accumulate, free_times, identity_degree, pair_products, remainder_basis,
                                        sos_times)
from nnsos.analysis.reductions import Reductions
from nnsos.models.semialgebraic import LoopSets
from nnsos.poly.affine import AffinePoly
from nnsos.poly.basis import monomials
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.program import SOSProgram


FAMILIES = ("g_times_q", "xSx_times_q", "sos_times_g")
"""Default multiplier families of the decrease identity: ``tau_i g_i q`` for ``i`` in ``I_0``, ``x^T S x q``
and ``sigma_i(x) g_i`` (measured on the MPC example: without the first the certified area roughly halves)."""

OPTIONAL_FAMILIES = ("g_pairs",)
"""Opt-in families: ``g_pairs`` adds ``sigma_ij(x) g_i g_j`` for all pairs of linear inequalities to the decrease
and invariance identities (products that let a certificate reason about neurons switching together)."""


@dataclass
class SequentialSDP:
    """A built problem A or B with handles to the pieces Algorithm 1 passes on."""

    program: SOSProgram
    V: AffinePoly
    sigma_q: AffinePoly | Polynomial
    m_V: AffinePoly | Polynomial
    m_Q: AffinePoly | Polynomial
    m_box: list[AffinePoly | Polynomial]
    pair_blocks: dict[tuple[int, int], list[int]]
    """Ids of the Gram blocks of the multipliers of each product ``g_i g_j`` (decrease and invariance)."""


def sigma_q_basis(nz: int, n: int, kind: str) -> np.ndarray:
    """Basis of ``sigma_q``: ``"quadratic"`` ``[x]``, ``"quartic"`` ``[x, x^2]``, ``"quartic_sparse"`` ``[x, x1^2]``."""
    lin = monomials(nz, 1, 1, range(n))
    if kind == "quadratic":
        return lin
    if kind == "quartic":
        return np.vstack([lin, monomials(nz, 2, 2, range(n))])
    if kind == "quartic_sparse":
        sq = np.zeros((1, nz), dtype=np.int64)
        sq[0, 0] = 2
        return np.vstack([lin, sq])
    raise ValueError(f"sigma_q basis: expected 'quadratic', 'quartic' or 'quartic_sparse', got {kind!r}")


def _remainder(prog: SOSProgram, identity: AffinePoly, name: str, reductions: Reductions) -> None:
    """Remainder SOS block on the monomials of half the identity's Newton polytope."""
    basis = remainder_basis(identity, prog.nvars, identity_degree(identity), 0, reductions.newton)
    prog.add_sos(identity, basis, name)


def build_sequential_sdp(sets: LoopSets, alpha: float, lyapunov_degree: int, *, sigma_q: Polynomial | None = None,
                         fixed: tuple[Polynomial, Polynomial, list[Polynomial]] | None = None,
                         sigma_q_kind: str = "quadratic",
                         previous: tuple[Polynomial, float] | None = None, eq_degree: int = 0,
                         grow: tuple[tuple[np.ndarray, np.ndarray], float | None] | None = None,
                         families: frozenset[str] = frozenset(FAMILIES),
                         pairs: frozenset[tuple[int, int]] | None = None,
                         reductions: Reductions = Reductions()) -> SequentialSDP:
    """Problem A (``sigma_q`` given, ``fixed`` None) or problem B (``fixed = (m_V, m_Q, m_box)``, ``previous =
    (sigma_q^A, alpha^A)``) at level ``alpha``.

    ``eq_degree`` is the degree (in ``x``) of the multipliers of the equalities ``h``: 0 (constants, measured
    enough for quadratic ``sigma_q``) keeps the remainder basis at ``[x, dlambda, x^2]``; higher degrees add
    ``x dlambda`` monomials to it. ``families`` selects the multiplier families of :data:`FAMILIES`.
    ``grow = (box, bound)`` (problem B only) makes B pick a ``sigma_q`` that
    grows the set: minimise ``int_box sigma_q`` (``bound`` None) or require ``int_box sigma_q <= bound``.
    ``reductions`` switches Newton pruning and state-only multipliers (:mod:`nnsos.analysis.reductions`).
    """
    nz, n = sets.nz, sets.n
    prog = SOSProgram(nz, list(sets.names))
    zv = Polynomial.variables(nz)
    state = range(n)
    mult = state if reductions.state_multipliers else range(nz)  # variables of the g/h multipliers
    v, _ = prog.sos_poly(monomials(nz, lyapunov_degree // 2, 1, state), "V")
    subs = list(sets.xplus) + zv[n:]
    if sigma_q is None:
        sq, _ = prog.sos_poly(sigma_q_basis(nz, n, sigma_q_kind), "sigma_q")
    else:
        sq = sigma_q
    q = alpha - sq
    q_next = alpha - sq.compose(subs)
    xsq = sum((zv[i] * zv[i] for i in state), Polynomial.zero(nz))
    lhs = v - v.compose(subs) - xsq
    i0 = sets.I0()
    if fixed is None:
        taus = [prog.scalar(f"tau_{i}", nonneg=True) * sets.g[i] for i in i0] if "g_times_q" in families else []
        s_mat = prog.sos_poly(monomials(nz, 1, 1, state), "S")[0] if "xSx_times_q" in families else None
        m_v = accumulate(taus + [s_mat], prog)
        m_q, _ = prog.sos_poly(monomials(nz, 1, 0, state), "m_Q")
        m_box = [] if sets.valid_box is None else [prog.scalar(f"c_box{k}", nonneg=True) for k in state]
    else:
        m_v, m_q, m_box = fixed
    dq = (m_v * q) if fixed is None else (q * m_v)
    target = max(identity_degree(lhs), identity_degree(dq))
    terms = [dq]
    if "sos_times_g" in families:
        terms += [sos_times(prog, gi, target, mult, name=f"sigma_g{i}") for i, gi in enumerate(sets.g)]
    terms += [free_times(prog, hk, min(target, hk.degree + eq_degree), mult, name=f"p_h{k}") for k, hk in enumerate(sets.h)]
    products = pair_products(sets.g, "linear") if "g_pairs" in families else []
    products = [p for p in products if pairs is None or p[:2] in pairs]
    pair_blocks: dict[tuple[int, int], list[int]] = {}

    def pair_term(i: int, j: int, gij: Polynomial, degree: int, name: str, no_constant: bool) -> AffinePoly | None:
        first = len(prog.blocks)
        term = sos_times(prog, gij, degree, mult, no_constant=no_constant, name=f"{name}_g{i}g{j}")
        pair_blocks.setdefault((i, j), []).extend(range(first, len(prog.blocks)))
        return term

    # quadratic multipliers on the (quadratic) products: enough to relate two neurons, and a quartic sigma_q
    # does not multiply their number of Gram entries
    terms += [pair_term(i, j, gij, min(target, 4), "sigma", True) for i, j, gij in products]
    dec = lhs - accumulate(terms, prog)
    _remainder(prog, dec, "decrease", reductions)
    bar_lhs = q_next - (m_q * q if fixed is None else q * m_q)
    tb = identity_degree(bar_lhs)
    bterms = [sos_times(prog, gi, tb, mult, no_constant=False, name=f"mu_g{i}") for i, gi in enumerate(sets.g)]
    bterms += [free_times(prog, hk, min(tb, hk.degree + eq_degree), mult, name=f"r_h{k}") for k, hk in enumerate(sets.h)]
    bterms += [pair_term(i, j, gij, min(tb, 4), "mu", False) for i, j, gij in products]
    bar = bar_lhs - accumulate(bterms, prog)
    _remainder(prog, bar, "invariance", reductions)
    if sets.valid_box is not None:
        lo, hi = sets.valid_box
        for k, c_k in zip(state, m_box):
            face = (zv[k] - float(lo[k])) * (float(hi[k]) - zv[k])
            _remainder(prog, face - (c_k * q if fixed is None else q * c_k), f"in_box_{sets.names[k]}", reductions)
    if previous is not None:
        sq_a, alpha_a = previous
        # the multiplier of alpha^A - sigma_q^A must vanish at 0 (the identity is 0 there): x^T C x
        contain = sq_a - sq - sos_times(prog, alpha_a - sq_a, sq_a.degree + 2, state, name="c_B")
        _remainder(prog, contain, "containment", reductions)
    if grow is not None and sigma_q is None:
        (lo, hi), bound = grow
        integral = sq.functional(sq.exps, box_moments(sq.exps, lo, hi, n))
        if bound is None:
            prog.minimize(integral)
        else:
            prog.add_nonneg(bound - integral, "grow")
    return SequentialSDP(prog, v, sq, m_v, m_q, m_box, pair_blocks)


def box_moments(exps: np.ndarray, lo: np.ndarray, hi: np.ndarray, n: int) -> np.ndarray:
    """``int_box x^e dx`` for each row ``e`` (only the first ``n`` exponents, the state, may be non-zero)."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    e = np.asarray(exps[:, :n], dtype=float)
    return np.prod((hi ** (e + 1) - lo ** (e + 1)) / (e + 1), axis=1)
