"""Multiplier families: the selectable building blocks of Positivstellensatz-type SOS identities.

Each function adds decision variables to an :class:`~nnsos.sos.program.SOSProgram` and returns the affine
polynomial to subtract from an identity's left-hand side. Degrees are *planned* against the identity's
target degree ``D`` so that no multiplier creates a monomial the remainder cannot match:

* :func:`sos_times` -- ``sigma(z) g(z)`` with ``sigma`` SOS of degree ``<= D - deg g`` (``sigma^{Delta V}_ineq``);
  ``no_constant`` drops the constant monomial from ``sigma``'s basis, which is required when the identity
  is tight at the equilibrium and ``g`` is strictly positive there;
* :func:`free_times` -- ``p(z) h(z)`` with ``p`` free of degree ``<= D - deg h`` (``p^{Delta V}_eq``);
* :func:`pair_products` -- the products ``g_i g_j`` (Schmuedgen-type terms, paper's remark on products).

:func:`identity_degree` reads ``D`` off the terms of an identity (so it includes ``V(x+)``, whose degree is
``deg V`` times :func:`successor_degree`); builders plan every multiplier against it.
"""
from __future__ import annotations

from itertools import combinations
from typing import Sequence

import numpy as np

from nnsos.poly.affine import AffinePoly
from nnsos.poly.basis import monomials, newton_prune
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.program import SOSProgram


def zero_expr(prog: SOSProgram) -> AffinePoly:
    """The zero affine polynomial in the program's variables."""
    return AffinePoly.from_poly(Polynomial.zero(prog.nvars), prog.ndec)


def sos_times(prog: SOSProgram, g: Polynomial, target_degree: int, variables: Sequence[int] | None = None,
              no_constant: bool = True, name: str = "sigma") -> AffinePoly | None:
    """``sigma * g`` with ``sigma`` SOS on monomials of degree ``[1 or 0, (D - deg g) // 2]``.

    With ``no_constant`` the constant monomial is dropped only when ``g`` is non-zero at the origin (a
    constant multiplier would put a constant into an identity that is tight there). Returns ``None`` when no
    monomial fits the degree budget.
    """
    top = (target_degree - g.degree) // 2
    low = 1 if no_constant and g.coefficient([0] * g.nvars) != 0 else 0
    if top < low:
        return None
    basis = monomials(prog.nvars, top, low, variables)
    sigma, _ = prog.sos_poly(basis, name)
    return sigma * g


def free_times(prog: SOSProgram, h: Polynomial, target_degree: int, variables: Sequence[int] | None = None,
               min_degree: int = 0, name: str = "p") -> AffinePoly | None:
    """``p * h`` with ``p`` free of degree ``<= D - deg h``; ``None`` if no monomial fits.

    ``min_degree`` is the lowest monomial degree the identity's remainder can match: monomials ``mu`` of
    ``p`` with ``deg mu + mindeg h < min_degree`` would only produce terms that must cancel exactly, so
    they are left out.
    """
    top = target_degree - h.degree
    low = max(0, min_degree - h.min_degree)
    if top < low:
        return None
    p = prog.free_poly(monomials(prog.nvars, top, low, variables), name)
    return p * h


def pair_products(g: Sequence[Polynomial], which: str = "linear") -> list[tuple[int, int, Polynomial]]:
    """Products ``g_i g_j`` (``i < j``): ``"none"``, ``"linear"`` (both factors of degree 1) or ``"all"``."""
    if which == "none":
        return []
    idx = [i for i, gi in enumerate(g) if which == "all" or gi.degree == 1]
    return [(i, j, g[i] * g[j]) for i, j in combinations(idx, 2)]


def even(degree: int) -> int:
    """The least even number ``>= degree`` (SOS identities have even degree)."""
    return int(degree + (degree % 2))


def identity_degree(*polys: Polynomial | AffinePoly) -> int:
    """Even degree bound ``D`` of an identity whose left-hand side contains ``polys``."""
    deg = 0
    for p in polys:
        exps = p.exps
        if exps.shape[0]:
            deg = max(deg, int(exps.sum(axis=1).max()))
    return even(deg)


def successor_degree(xplus: Sequence[Polynomial]) -> int:
    """Degree ``d`` of the successor map ``x+`` (at least 1): ``V(x+)`` has degree ``d deg V``, so the degrees
    of the multipliers of an identity containing ``V(x+)`` or ``q(x+)`` follow the plant through ``d``."""
    return max([1] + [p.degree for p in xplus])


def remainder_basis(identity: AffinePoly, nvars: int, target: int, low: int = 0, newton: bool = True) -> np.ndarray:
    """Monomials of degree ``low..target/2`` of a remainder, pruned to half the identity's Newton polytope
    unless ``newton`` is off (reduction ``newton``)."""
    basis = monomials(nvars, target // 2, low)
    return newton_prune(basis, identity.exps) if newton else basis


def accumulate(terms: Sequence[AffinePoly | None], prog: SOSProgram) -> AffinePoly:
    """Sum of the non-``None`` terms (zero if none), as one flat sum."""
    return AffinePoly.sum([zero_expr(prog)] + [t for t in terms if t is not None])


def lyapunov_basis(nvars: int, n_state: int, degree: int) -> np.ndarray:
    """``nu(x)``: monomials of degree ``1..degree/2`` in the state variables only (no constant)."""
    return monomials(nvars, degree // 2, 1, range(n_state))
