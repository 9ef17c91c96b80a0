"""Reduced parameterisation of candidate Lyapunov functions (paper section ``sec:ReducedParamV``).

``eq:ReducedLyapunovParam``: ``V(zeta) = nu(dzeta)^T Q nu(dzeta) + x^T P x + S_g(zeta)`` with ``Q >= 0``,
``P > 0`` (here ``P = P' + eps I``, ``P' >= 0``) and ``S_g`` built from ``K_phi``:

1. ``eq:S_g_Full_SOS_Multiplier``: ``sigma(zeta) * prod_{I} g_I * prod_{J} g_J`` with at least one factor
   from ``I_0`` (the inequalities that vanish at the equilibrium), ``sigma`` SOS;
2. ``eq:S_g_Reduced_SOS_Multiplier``: ``sigma_0(dzeta) * prod_{J} g_J`` with factors from the complement of
   ``I_0`` and ``sigma_0`` SOS vanishing at the equilibrium (no constant monomial).

Products that vanish identically on ``K_phi`` (a multiple of an equality, like ``g_3 g_4 = u_2 (u_2 - x_1 + 1)``
for a ReLU) are left out. Every candidate satisfies ``V(zeta(0)) = 0`` and ``V > 0`` on ``Q \\ {0}``.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations
from typing import Sequence

import numpy as np

from nnsos.analysis.multipliers import accumulate
from nnsos.poly.affine import AffinePoly
from nnsos.poly.basis import monomials
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.program import SOSProgram

P_EPS = 1e-6


@dataclass(frozen=True)
class SgTerm:
    """One term family member: the factor indices and whether its multiplier may have a constant."""

    factors: tuple[int, ...]
    family: int  # 1: eq:S_g_Full_SOS_Multiplier, 2: eq:S_g_Reduced_SOS_Multiplier

    def label(self) -> str:
        """E.g. ``g1*g3`` (1-based like the paper)."""
        return "*".join(f"g{i + 1}" for i in self.factors) or "1"


def _proportional(p: Polynomial, q: Polynomial, tol: float = 1e-12) -> bool:
    if p.nterms != q.nterms or p.nterms == 0 or not np.array_equal(p.exps, q.exps):
        return False
    ratio = p.coefs / q.coefs
    return bool(np.all(np.abs(ratio - ratio[0]) <= tol * np.abs(ratio[0])))


def sg_terms(g: Sequence[Polynomial], h: Sequence[Polynomial], i0: Sequence[int], degree: int,
             max_factors: int = 2) -> list[SgTerm]:
    """The products of ``S_g`` whose degree fits ``degree`` (multiplier degree counted as in the paper).

    A family-1 product of degree ``k`` gets an SOS multiplier of degree ``<= degree - k`` (constant allowed);
    a family-2 product needs a multiplier without constant, so ``k + 2 <= degree``; the empty family-2 product
    is the ``nu(dzeta)^T Q nu(dzeta)`` term itself and is not listed.
    """
    i0_set = set(i0)
    out: list[SgTerm] = []
    for size in range(1, max_factors + 1):
        for combo in combinations(range(len(g)), size):
            prod = Polynomial.constant(g[0].nvars, 1.0)
            for i in combo:
                prod = prod * g[i]
            if any(_proportional(prod, hk) for hk in h):
                continue
            k = prod.degree
            if i0_set & set(combo):
                if k <= degree:
                    out.append(SgTerm(combo, 1))
            elif k + 2 <= degree:
                out.append(SgTerm(combo, 2))
    return out


def reduced_lyapunov(prog: SOSProgram, g: Sequence[Polynomial], h: Sequence[Polynomial], i0: Sequence[int],
                     n_state: int, nz: int, degree: int, max_factors: int = 2) -> tuple[AffinePoly, list[SgTerm]]:
    """Build ``V`` of ``eq:ReducedLyapunovParam`` in the program's variables (``V`` uses the first ``nz``).

    Parameters
    ----------
    g, h
        ``K_phi`` in the program's variable space (only the first ``nz`` variables occur).
    i0
        Indices of ``g`` vanishing at the equilibrium.
    degree
        Even degree of ``V``.
    """
    nv = prog.nvars
    xvars = Polynomial.variables(nv)
    quad, _ = prog.sos_poly(monomials(nv, degree // 2, 1, range(nz)), "V.Q")
    pmat, _ = prog.sos_poly(monomials(nv, 1, 1, range(n_state)), "V.P")
    xsq = sum((xvars[i] * xvars[i] for i in range(n_state)), Polynomial.zero(nv))
    terms: list[AffinePoly | None] = [quad, pmat, AffinePoly.from_poly(xsq * P_EPS, prog.ndec)]
    chosen = sg_terms(g, h, i0, degree, max_factors)
    for t in chosen:
        prod = Polynomial.constant(nv, 1.0)
        for i in t.factors:
            prod = prod * g[i]
        budget = degree - prod.degree
        low = 0 if t.family == 1 else 1
        if budget // 2 < low:
            continue
        if budget // 2 == 0:
            c = prog.scalar(f"V.S_g[{t.label()}]", nonneg=True)
            terms.append(c * prod)
        else:
            sigma, _ = prog.sos_poly(monomials(nv, budget // 2, low, range(nz)), f"V.S_g[{t.label()}]")
            terms.append(sigma * prod)
    return accumulate(terms, prog), chosen
