"""Multiplier families: the selectable building blocks of Positivstellensatz-type SOS identities.

Each function adds decision variables to an :class:`~nnsos.sos.program.SOSProgram` and returns the affine
polynomial to subtract from an identity's left-hand side. Degrees are *planned* against the identity's
target degree ``D`` so that no multiplier creates a monomial the remainder cannot match:

* :func:`sos_times` -- ``sigma(z) g(z)`` with ``sigma`` SOS of degree ``<= D - deg g`` (``sigma^{Delta V}_ineq``);
  ``no_constant`` drops the constant monomial from ``sigma``'s basis, which is required when the identity
  is tight at the equilibrium and ``g`` is strictly positive there; :func:`sos_times_all` builds a whole
  family of them at once;
* :func:`free_times_all` -- ``p_k(z) h_k(z)`` with ``p_k`` free of degree ``<= D - deg h_k``
  (``p^{Delta V}_eq``), a whole family at once;
* :func:`pair_batch` -- the products ``g_i g_j`` (Schmuedgen-type terms, paper's remark on products).

:func:`identity_degree` reads ``D`` off the terms of an identity (so it includes ``V(x+)``, whose degree is
``deg V`` times :func:`successor_degree`); builders plan every multiplier against it.
"""
from __future__ import annotations

from itertools import combinations
from typing import Collection, Sequence

import numpy as np

from nnsos.poly.affine import AffinePoly
from nnsos.poly.basis import monomials, newton_prune
from nnsos.poly.batch import PolyBatch
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.program import SOSProgram


def zero_expr(prog: SOSProgram) -> AffinePoly:
    """The zero affine polynomial in the program's variables."""
    return AffinePoly.from_poly(Polynomial.zero(prog.nvars), prog.ndec)


def _sigma_degrees(target_degree: int, g_degree: int, g_at_zero: bool, no_constant: bool) -> tuple[int, int]:
    """``(low, top)`` monomial degrees of ``sigma`` in ``sigma * g`` (empty when ``top < low``)."""
    return (1 if no_constant and g_at_zero else 0), (target_degree - g_degree) // 2


def sos_times(prog: SOSProgram, g: Polynomial, target_degree: int, variables: Sequence[int] | None = None,
              no_constant: bool = True, name: str = "sigma") -> AffinePoly | None:
    """``sigma * g`` with ``sigma`` SOS on monomials of degree ``[1 or 0, (D - deg g) // 2]``.

    With ``no_constant`` the constant monomial is dropped only when ``g`` is non-zero at the origin (a
    constant multiplier would put a constant into an identity that is tight there). Returns ``None`` when no
    monomial fits the degree budget.
    """
    low, top = _sigma_degrees(target_degree, g.degree, g.coefficient([0] * g.nvars) != 0, no_constant)
    if top < low:
        return None
    sigma, _ = prog.sos_poly(monomials(prog.nvars, top, low, variables), name)
    return sigma * g


def sos_times_all(prog: SOSProgram, gs: PolyBatch | Sequence[Polynomial], target_degree: int | Sequence[int],
                  names: Sequence[str], variables: Sequence[int] | None = None, no_constant: bool = True,
                  factors: Sequence[tuple[int, ...]] | None = None) -> list[AffinePoly]:
    """``sum_i sigma_i g_i`` for a whole family, each ``sigma_i`` planned as in :func:`sos_times` (against
    ``target_degree``, one for all or one per member): the ``g_i`` whose multipliers share a basis become one
    batch (:meth:`~nnsos.sos.program.SOSProgram.sos_times_batch`), so the build does no work per multiplier.
    Returns one term per batch; ``factors`` (per ``g_i``, the loop inequalities it is the product of) is passed
    on as the binding's hint."""
    batch = gs if isinstance(gs, PolyBatch) else PolyBatch.of(gs, prog.nvars)
    if len(batch) == 0:
        return []
    row_degree = batch.exps.sum(axis=1, dtype=np.int64)
    owner = batch.owner
    degree = np.zeros(len(batch), dtype=np.int64)
    np.maximum.at(degree, owner, row_degree)
    at_zero = np.zeros(len(batch), dtype=bool)
    at_zero[owner[row_degree == 0]] = True
    targets = np.broadcast_to(np.asarray(target_degree, dtype=np.int64), degree.shape)
    plans = [_sigma_degrees(int(t), int(d), bool(z), no_constant) for t, d, z in zip(targets, degree, at_zero)]
    return [prog.sos_times_batch(monomials(prog.nvars, top, low, variables), batch.take(idx), [names[i] for i in idx],
                                 None if factors is None else [factors[i] for i in idx])
            for (low, top), idx in _by_plan(plans)]


def _by_plan(plans: Sequence[tuple[int, int]]) -> list[tuple[tuple[int, int], list[int]]]:
    """The members sharing each planned ``(low, top)`` monomial degree range, in sorted order, leaving out the
    empty ranges (``top < low``): one batch per multiplier basis."""
    return [(plan, [i for i, p in enumerate(plans) if p == plan]) for plan in sorted(set(plans)) if plan[1] >= plan[0]]


def pair_batch(g: Sequence[Polynomial], nvars: int, which: str = "linear",
               only: Collection[tuple[int, int]] | None = None) -> tuple[list[tuple[int, int]], PolyBatch]:
    """The products ``g_i g_j`` (``i < j``) -- ``"none"``, ``"linear"`` (both factors of degree 1) or ``"all"``,
    restricted to the pairs ``only`` when given -- as index pairs and one :class:`PolyBatch` (built vectorised, with
    narrow exponents: on a 64-neuron loop the thousands of products are the bulk of a program's data;
    Schmuedgen-type terms, paper's remark on products). Only the pairs kept are multiplied out."""
    if which == "none":
        return [], PolyBatch.of([], nvars)
    idx = [i for i, gi in enumerate(g) if which == "all" or gi.degree == 1]
    pairs = [ij for ij in combinations(idx, 2) if only is None or ij in only]
    return pairs, PolyBatch.of(list(g), nvars).products(pairs)


def free_times_all(prog: SOSProgram, hs: Sequence[Polynomial], targets: Sequence[int], names: Sequence[str],
                   variables: Sequence[int] | None = None, min_degree: int = 0) -> list[AffinePoly]:
    """``sum_k p_k h_k`` with each ``p_k`` free of degree ``<= D_k - deg h_k`` (``D_k = targets[k]``;
    ``p^{Delta V}_eq``): the members whose multipliers share a basis become one batch
    (:meth:`~nnsos.sos.program.SOSProgram.free_times_batch`). Returns one term per batch.

    ``min_degree`` is the lowest monomial degree the identity's remainder can match: monomials ``mu`` of
    ``p_k`` with ``deg mu + mindeg h_k < min_degree`` would only produce terms that must cancel exactly, so
    they are left out (a member with no monomial left is dropped).
    """
    plans = [(max(0, min_degree - h.min_degree), target - h.degree) for h, target in zip(hs, targets)]
    return [prog.free_times_batch(monomials(prog.nvars, top, low, variables), [hs[k] for k in idx],
                                  [names[k] for k in idx]) for (low, top), idx in _by_plan(plans)]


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
