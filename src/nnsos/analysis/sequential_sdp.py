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

Degrees follow the plant (:class:`DegreePlan`): with a successor map of degree ``d``, ``V(x+)`` has degree
``d deg V`` and ``q(x+)`` degree ``d deg q``; problem A's multipliers ``m_V`` and ``m_Q`` (and every
``g``/``h`` multiplier) are sized to the identity they enter, so that ``m_V q`` and ``m_Q q`` can match the top
degree of ``V(x+)`` and ``q(x+)`` (for ``x+ = 0.5 x + x^3`` the top term ``-v x^6`` of ``-V(x+)`` needs
``m_V`` of degree 4). For a linear plant (``d = 1``) the plan is the paper's: ``m_V = sum tau_i g_i + x^T S x``
with scalars ``tau_i``, ``m_Q`` on ``[1, x]``.

:func:`level_free` states what of the identities does not depend on the level ``alpha``, for given multipliers
(decision or fixed polynomials), and :meth:`LevelFree.at_level` adds what does; :func:`problem_a_free` and
:func:`problem_b_free` only choose which of them are decisions. A line search builds the level-free part once
(:mod:`nnsos.analysis.sequential_specs`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from nnsos.analysis.multipliers import (accumulate, even, free_times_all, identity_degree, pair_batch, remainder_basis,
                                        sos_times, sos_times_all, successor_degree)
from nnsos.analysis.reductions import Reductions
from nnsos.models.semialgebraic import LoopSets
from nnsos.poly.affine import AffinePoly
from nnsos.poly.basis import monomials
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.program import SOSProgram

if TYPE_CHECKING:
    from nnsos.analysis.options import SequentialOptions


FAMILIES = ("g_times_q", "xSx_times_q", "sos_times_g")
"""Default multiplier families of the decrease identity: ``tau_i g_i q`` for ``i`` in ``I_0``, ``x^T S x q``
and ``sigma_i(x) g_i`` (measured on the MPC example: without the first the certified area roughly halves)."""

OPTIONAL_FAMILIES = ("g_pairs",)
"""Opt-in families: ``g_pairs`` adds ``sigma_ij(x) g_i g_j`` for all pairs of linear inequalities to the decrease
and invariance identities (products that let a certificate reason about neurons switching together)."""

PAIR_DEGREE = 4
"""Default degree budget of the pair terms ``sigma_ij g_i g_j`` for a linear plant: quadratic multipliers on the
quadratic products (enough to relate two neurons; a quartic ``sigma_q`` does not multiply their Gram entries).
A plant of higher degree raises it by the identity's excess degree (:meth:`DegreePlan.decrease_excess`). Budget
2 leaves non-negative constants ``lambda_ij`` (one scalar per pair, in the non-negative cone): the quadratic
constraints of method ``iqc``, which start Algorithm 1 on bias-free ReLU networks (``pendulum_yin`` relu32)."""

Multiplier = AffinePoly | Polynomial
"""A multiplier of ``q``: a decision polynomial (problem A) or a fixed one (problem B)."""


@dataclass(frozen=True)
class SDPShape:
    """Settings that shape problems A and B (from :class:`~nnsos.analysis.sequential.SequentialOptions`).

    Parameters
    ----------
    lyapunov_degree
        Even degree of ``V``.
    sigma_q_kind
        Basis of the free ``sigma_q`` of problem B (:func:`sigma_q_basis`).
    eq_degree
        Degree (in ``x``) of the multipliers of the equalities ``h`` for a linear plant: 0 (constants, measured
        enough for quadratic ``sigma_q``) keeps the remainder basis at ``[x, dlambda, x^2]``; a plant of
        higher degree adds the identity's excess degree.
    families
        Multiplier families (:data:`FAMILIES`, :data:`OPTIONAL_FAMILIES`).
    pair_degree
        Degree budget of the pair terms ``sigma_ij g_i g_j`` (:data:`PAIR_DEGREE`).
    cut_multipliers
        ``"sos"``: every ``g_i`` gets an SOS multiplier sized to the identity (and a ``tau_i g_i q`` term when
        ``g_i(0) = 0``); ``"constant"``: the inequalities of degree 2 or more in the lifting variables (the cuts
        of smooth functions, :func:`constant_cuts`) get one non-negative constant each and no ``g_i q`` term.
    reductions
        Newton pruning and state-only multipliers (:mod:`nnsos.analysis.reductions`).
    """

    lyapunov_degree: int = 2
    sigma_q_kind: str = "quadratic"
    eq_degree: int = 0
    families: frozenset[str] = frozenset(FAMILIES)
    pair_degree: int = PAIR_DEGREE
    cut_multipliers: str = "sos"
    reductions: Reductions = Reductions()

    @classmethod
    def from_options(cls, opts: "SequentialOptions") -> "SDPShape":
        """The shape Algorithm 1's settings ask for."""
        return cls(opts.lyapunov_degree, opts.sigma_q, opts.eq_degree, frozenset(opts.families), opts.pair_degree,
                   opts.cut_multipliers, opts.reductions)


@dataclass(frozen=True)
class FixedMultipliers:
    """Problem A's ``q``-multipliers at the point its check proved, fixed in problem B."""

    m_v: AffinePoly
    m_q: AffinePoly
    box: tuple[Polynomial, ...] = ()
    """``m_V`` and ``m_Q`` frozen with their trees (:meth:`~nnsos.poly.affine.AffinePoly.freeze`), the box
    multipliers ``c_k`` as non-negative constants."""


@dataclass(frozen=True)
class Previous:
    """The region ``{sigma_q <= alpha}`` of problem A that problem B's region must contain
    (``eq:InvariantLocalAsymptoticStabilityQbSupersetConstraint``)."""

    sigma_q: Polynomial
    alpha: float


@dataclass(frozen=True)
class GrowObjective:
    """Make problem B grow its set: minimise ``int_box sigma_q`` (``bound`` None) or require it ``<= bound``."""

    box: tuple[np.ndarray, np.ndarray]
    bound: float | None = None


@dataclass(frozen=True)
class DegreePlan:
    """Degrees of the decrease and invariance identities, planned from the successor map's degree.

    ``V(x+)`` has degree ``successor * lyapunov`` and ``q(x+)`` degree ``successor * q``; the ``q``-multiplier
    terms need at least ``q + 2`` (``x^T S x q`` and ``m_Q`` on ``[1, x]`` vanish to the order the identities
    are tight at the equilibrium). The excess degrees are what the plant adds to the identity of a linear plant.
    """

    successor: int
    lyapunov: int
    q: int
    q_terms: bool = True

    @classmethod
    def of(cls, sets: LoopSets, shape: SDPShape, q_degree: int) -> "DegreePlan":
        """The plan for ``sets`` and a ``sigma_q`` of degree ``q_degree``."""
        q_terms = bool({"g_times_q", "xSx_times_q"} & shape.families)
        return cls(successor_degree(sets.xplus), shape.lyapunov_degree, q_degree, q_terms)

    def decrease(self, successor: int | None = None) -> int:
        """Even degree of ``V - V(x+) - ||x||^2 - m_V q``."""
        d = self.successor if successor is None else successor
        return even(max(d * self.lyapunov, self.q + 2 if self.q_terms else 0))

    def invariance(self, successor: int | None = None) -> int:
        """Even degree of ``q(x+) - m_Q q``."""
        d = self.successor if successor is None else successor
        return even(max(d * self.q, self.q + 2))

    def decrease_excess(self) -> int:
        """Degree the plant adds to the decrease identity (0 for a linear plant)."""
        return self.decrease() - self.decrease(1)

    def invariance_excess(self) -> int:
        """Degree the plant adds to the invariance identity (0 for a linear plant)."""
        return self.invariance() - self.invariance(1)


@dataclass
class SequentialSDP:
    """A built problem A or B with handles to the pieces Algorithm 1 passes on."""

    program: SOSProgram
    V: AffinePoly
    sigma_q: Multiplier
    m_V: AffinePoly
    m_Q: AffinePoly
    m_box: list[Multiplier]
    pair_blocks: dict[tuple[int, int], list[int]]
    """Ids of the Gram blocks of the multipliers of each product ``g_i g_j`` (decrease and invariance)."""
    plan: DegreePlan
    """The degrees its multipliers were planned with."""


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


def constant_cuts(sets: LoopSets, shape: SDPShape) -> frozenset[int]:
    """Indices of the inequalities whose multipliers are non-negative constants (``cut_multipliers:
    constant``): those of degree 2 or more in the lifting variables.

    Such a ``g_i`` times a multiplier in the state, or times ``q``, has terms ``x_k x_l dlambda_i dlambda_j``
    that only monomials ``x_k dlambda_i`` of the remainder can match: on the 64 tanh neurons of ``pendulum_yin``
    they grow the remainder from 70 to 200 monomials. With constants the remainder basis stays ``[x, dlambda,
    x^2]``, as for ReLU networks, whose inequalities are linear.
    """
    if shape.cut_multipliers != "constant":
        return frozenset()
    return frozenset(i for i, gi in enumerate(sets.g) if gi.nterms and int(gi.exps[:, sets.n:].sum(axis=1).max()) >= 2)


def _targets(sets: LoopSets, target: int, constant: frozenset[int]) -> list[int]:
    """Per inequality, the degree its multiplier is planned against: ``deg g_i`` (a constant) for ``constant``."""
    return [gi.degree if i in constant else target for i, gi in enumerate(sets.g)]


def _remainder(prog: SOSProgram, identity: AffinePoly, name: str, reductions: Reductions,
               bases: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> None:
    """Remainder SOS block on the monomials of half the identity's Newton polytope; ``bases`` keeps the basis of
    each identity by name with the support it was pruned for, and reuses it for an identity of the same support
    (the same polytope: the same basis)."""
    hit = None if bases is None else bases.get(name)
    if hit is not None and np.array_equal(hit[0], identity.exps):
        basis = hit[1]
    else:
        basis = remainder_basis(identity, prog.nvars, identity_degree(identity), 0, reductions.newton)
        if bases is not None:
            bases[name] = (identity.exps, basis)
    prog.add_sos(identity, basis, name)


def _times_q(m: Multiplier, q: Multiplier) -> AffinePoly:
    """``m q`` (a frozen multiplier keeps its tree; a product of two decision polynomials is refused)."""
    if isinstance(m, AffinePoly):
        return m * q
    return q * m if isinstance(q, AffinePoly) else AffinePoly.from_poly(q * m)


def _degree(p: Multiplier) -> int:
    """Total degree of a (decision or fixed) polynomial's support (0 for the zero polynomial)."""
    return int(p.exps.sum(axis=1).max()) if p.exps.shape[0] else 0


def _product_degree(m: Multiplier, q_degree: int) -> int:
    """Degree of ``m q`` for ``q`` of degree ``q_degree`` (0 when ``m`` is the zero polynomial)."""
    return _degree(m) + q_degree if m.exps.shape[0] else 0


@dataclass
class LevelFree:
    """Problem A or B without its level ``alpha``: the program with every decision and term that does not depend
    on ``alpha`` (``V``, the multipliers, ``V - V(x+) - ||x||^2`` and ``-sigma_q(x+)`` less their ``g``/``h``/pair
    terms, problem B's containment), built once; :meth:`at_level` adds what does (the ``q``-multiplier terms,
    the level ``alpha`` of ``q(x+)``, the remainders) to a copy, so that a line search builds each problem once
    (issue "line searches that do not rebuild").

    The identities at a level are the same polynomials with the same trees' terms as when built in one go
    (only grouped differently under sum nodes), so the checks and the theorem templates read them alike.
    """

    program: SOSProgram
    v: AffinePoly
    sigma_q: Multiplier
    m_v: AffinePoly
    m_q: AffinePoly
    m_box: list[Multiplier]
    pair_blocks: dict[tuple[int, int], list[int]]
    plan: DegreePlan
    decrease: AffinePoly
    """``V - V(x+) - ||x||^2 - sum sigma_i g_i - sum p_j h_j - pair terms`` (no ``m_V q``)."""
    invariance: AffinePoly
    """``-sigma_q(x+) - sum mu_i g_i - sum r_j h_j - pair terms`` (no ``alpha``, no ``m_Q q``)."""
    valid_box: tuple[np.ndarray, np.ndarray] | None
    names: tuple[str, ...]
    after: list[tuple[str, AffinePoly]] = field(default_factory=list)
    """Level-free identities (problem B's ``containment``) whose remainders follow the level's identities."""
    bases: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    """Remainder bases by identity, with the support each was pruned for (:func:`_remainder`)."""

    def at_level(self, alpha: float, reductions: Reductions) -> SequentialSDP:
        """The problem at level ``alpha``: a copy of :attr:`program` with the decrease, invariance and
        box-containment identities of ``q = alpha - sigma_q`` and their remainders."""
        prog = self.program.copy()
        q = alpha - self.sigma_q
        _remainder(prog, self.decrease - _times_q(self.m_v, q), "decrease", reductions, self.bases)
        _remainder(prog, self.invariance + alpha - _times_q(self.m_q, q), "invariance", reductions, self.bases)
        if self.valid_box is not None:
            lo, hi = self.valid_box
            zv = Polynomial.variables(prog.nvars)
            for k, c_k in enumerate(self.m_box):
                face = (zv[k] - float(lo[k])) * (float(hi[k]) - zv[k])
                _remainder(prog, -_times_q(c_k, q) + face, f"in_box_{self.names[k]}", reductions, self.bases)
        for name, identity in self.after:
            _remainder(prog, identity, name, reductions, self.bases)
        return SequentialSDP(prog, self.v, self.sigma_q, self.m_v, self.m_q, self.m_box, self.pair_blocks, self.plan)


def level_free(prog: SOSProgram, sets: LoopSets, v: AffinePoly, sigma_q: Multiplier, m_v: AffinePoly,
               m_q: AffinePoly, m_box: list[Multiplier], plan: DegreePlan, shape: SDPShape,
               pairs: frozenset[tuple[int, int]] | None = None) -> LevelFree:
    """The level-free part of the decrease, invariance and box-containment identities with the given
    ``q``-multipliers (see :class:`LevelFree`).

    Adds the ``g``/``h`` (and pair) multipliers, sized to the degree of the identity they enter (that of
    ``V - V(x+)`` and ``m_V q``, resp. ``q(x+)`` and ``m_Q q``; the caps of the ``h`` and pair multipliers
    rise by ``plan``'s excess degrees). ``sigma_q`` and the multipliers are fixed polynomials or decision
    polynomials, never both decisions in one product. ``pairs`` keeps only those products ``g_i g_j`` of the
    ``g_pairs`` family (``None``: all).
    """
    nz, n = sets.nz, sets.n
    zv = Polynomial.variables(nz)
    state = range(n)
    mult = state if shape.reductions.state_multipliers else range(nz)  # variables of the g/h multipliers
    subs = list(sets.xplus) + zv[n:]
    # sigma_q(x+) through the construction tree, so that the check bounds the rounding of the composition too
    sq_tree = sigma_q if isinstance(sigma_q, AffinePoly) else AffinePoly.from_poly(sigma_q, prog.ndec)
    sq_next = sq_tree.compose(subs)
    xsq = sum((zv[i] * zv[i] for i in state), Polynomial.zero(nz))
    lhs = v - v.compose(subs) - xsq
    deg_q = _degree(sigma_q)  # q = alpha - sigma_q has the degree of sigma_q at every level
    target = even(max(_degree(lhs), _product_degree(m_v, deg_q)))
    terms: list[AffinePoly | None] = []
    singles = [(i,) for i in range(len(sets.g))]
    constant = constant_cuts(sets, shape)
    if "sos_times_g" in shape.families:
        terms += sos_times_all(prog, sets.g, _targets(sets, target, constant),
                               [f"sigma_g{i}" for i in range(len(sets.g))], mult, factors=singles)
    eq_dec = shape.eq_degree + plan.decrease_excess()
    terms += free_times_all(prog, sets.h, [min(target, hk.degree + eq_dec) for hk in sets.h],
                            [f"p_h{k}" for k in range(len(sets.h))], mult)
    ij, products = pair_batch(sets.g, prog.nvars, "linear" if "g_pairs" in shape.families else "none", pairs)
    pair_blocks: dict[tuple[int, int], list[int]] = {}

    def pair_terms(degree: int, name: str, no_constant: bool) -> list[AffinePoly]:
        first, names = len(prog.blocks), [f"{name}_g{i}g{j}" for i, j in ij]
        out = sos_times_all(prog, products, degree, names, mult, no_constant=no_constant, factors=ij)
        ids = {blk.name: blk.id for blk in prog.blocks[first:]}
        for pair, nm in zip(ij, names):
            pair_blocks.setdefault(pair, []).extend([ids[nm]] if nm in ids else [])
        return out

    terms += pair_terms(min(target, shape.pair_degree + plan.decrease_excess()), "sigma", True)
    decrease = lhs - accumulate(terms, prog)
    tb = even(max(_degree(sq_next), _product_degree(m_q, deg_q)))
    eq_inv = shape.eq_degree + plan.invariance_excess()
    bterms: list[AffinePoly | None] = list(sos_times_all(prog, sets.g, _targets(sets, tb, constant),
                                                         [f"mu_g{i}" for i in range(len(sets.g))], mult,
                                                         no_constant=False, factors=singles))
    bterms += free_times_all(prog, sets.h, [min(tb, hk.degree + eq_inv) for hk in sets.h],
                             [f"r_h{k}" for k in range(len(sets.h))], mult)
    bterms += pair_terms(min(tb, shape.pair_degree + plan.invariance_excess()), "mu", False)
    invariance = -sq_next - accumulate(bterms, prog)
    return LevelFree(prog, v, sigma_q, m_v, m_q, m_box, pair_blocks, plan, decrease, invariance, sets.valid_box,
                     tuple(sets.names))


def _program_and_v(sets: LoopSets, shape: SDPShape) -> tuple[SOSProgram, AffinePoly]:
    prog = SOSProgram(sets.nz, list(sets.names))
    v, _ = prog.sos_poly(monomials(sets.nz, shape.lyapunov_degree // 2, 1, range(sets.n)), "V")
    return prog, v


def _decision_multipliers(prog: SOSProgram, sets: LoopSets, plan: DegreePlan, shape: SDPShape
                          ) -> tuple[AffinePoly, AffinePoly, list[Multiplier]]:
    """Problem A's ``m_V = sum_{i in I_0} tau_i g_i + x^T S x``, ``m_Q`` SOS and ``c_k >= 0``, sized by ``plan``.

    ``tau_i`` is a non-negative constant (a 1x1 Gram block, in the non-negative cone) when the plan leaves no
    degree for more (a linear plant), else an SOS polynomial of degree ``D - deg q - deg g_i``; the ``tau_i g_i``
    are one batch (:func:`~nnsos.analysis.multipliers.sos_times_all`). ``S`` spans ``D - deg q`` and ``m_Q``
    ``D_inv - deg q``.
    """
    state = range(sets.n)
    mult = state if shape.reductions.state_multipliers else range(sets.nz)
    top_v, top_q = (plan.decrease() - plan.q) // 2, (plan.invariance() - plan.q) // 2
    taus: list[AffinePoly | None] = []
    if "g_times_q" in shape.families:
        constant = constant_cuts(sets, shape)
        idx = [i for i in sets.I0() if i not in constant]
        taus += sos_times_all(prog, [sets.g[i] for i in idx], plan.decrease() - plan.q, [f"tau_{i}" for i in idx],
                              mult, no_constant=False, factors=[(i,) for i in idx])
    s_mat = prog.sos_poly(monomials(sets.nz, top_v, 1, state), "S")[0] if "xSx_times_q" in shape.families else None
    m_v = accumulate(taus + [s_mat], prog)
    m_q, _ = prog.sos_poly(monomials(sets.nz, top_q, 0, state), "m_Q")
    m_box: list[Multiplier] = [] if sets.valid_box is None else [prog.scalar(f"c_box{k}", nonneg=True) for k in state]
    return m_v, m_q, m_box


def problem_a_free(sets: LoopSets, sigma_q: Polynomial, shape: SDPShape = SDPShape(),
                   pairs: frozenset[tuple[int, int]] | None = None) -> LevelFree:
    """Problem A (``eq:SDPFormulationInvariantLocalAsymptoticStabilityProbA``) without its level: ``sigma_q``
    fixed, ``V`` and the multipliers ``m_V``, ``m_Q`` (and ``c_k``) free. ``pairs`` keeps only those products
    ``g_i g_j`` of the ``g_pairs`` family (``None``: all)."""
    prog, v = _program_and_v(sets, shape)
    plan = DegreePlan.of(sets, shape, identity_degree(sigma_q))
    m_v, m_q, m_box = _decision_multipliers(prog, sets, plan, shape)
    return level_free(prog, sets, v, sigma_q, m_v, m_q, m_box, plan, shape, pairs)


def problem_b_free(sets: LoopSets, fixed: FixedMultipliers, previous: Previous, shape: SDPShape = SDPShape(),
                   pairs: frozenset[tuple[int, int]] | None = None) -> LevelFree:
    """Problem B (``eq:SDPFormulationInvariantLocalAsymptoticStabilityProbB``) without its level: A's
    multipliers ``fixed``, ``V`` and ``sigma_q`` (SOS without constant, basis ``shape.sigma_q_kind``) free, and
    ``previous``'s region inside the new one (``eq:InvariantLocalAsymptoticStabilityQbSupersetConstraint``,
    which does not depend on the level)."""
    prog, v = _program_and_v(sets, shape)
    sq, _ = prog.sos_poly(sigma_q_basis(sets.nz, sets.n, shape.sigma_q_kind), "sigma_q")
    plan = DegreePlan.of(sets, shape, identity_degree(sq))
    free = level_free(prog, sets, v, sq, fixed.m_v, fixed.m_q, list(fixed.box), plan, shape, pairs)
    sq_a, alpha_a = previous.sigma_q, previous.alpha
    # the multiplier of alpha^A - sigma_q^A must vanish at 0 (the identity is 0 there): x^T C x
    c_b = sos_times(prog, alpha_a - sq_a, sq_a.degree + 2, range(sets.n), name="c_B")
    free.after.append(("containment", sq_a - sq - accumulate([c_b], prog)))
    return free


def add_grow(sdp: SequentialSDP, sets: LoopSets, grow: GrowObjective) -> None:
    """Problem B's growth objective ``min int_box sigma_q`` (``grow.bound`` None) or bound ``<= grow.bound``."""
    sq = sdp.sigma_q
    if not isinstance(sq, AffinePoly):
        raise TypeError(f"the growth objective needs problem B's decision sigma_q, got {type(sq).__name__}")
    lo, hi = grow.box
    integral = sq.functional(sq.exps, box_moments(sq.exps, lo, hi, sets.n))
    if grow.bound is None:
        sdp.program.minimize(integral)
    else:
        sdp.program.add_nonneg(grow.bound - integral, "grow")


def build_problem_a(sets: LoopSets, alpha: float, sigma_q: Polynomial, shape: SDPShape = SDPShape(),
                    pairs: frozenset[tuple[int, int]] | None = None) -> SequentialSDP:
    """Problem A at level ``alpha`` (:func:`problem_a_free`, then :meth:`LevelFree.at_level`)."""
    return problem_a_free(sets, sigma_q, shape, pairs).at_level(alpha, shape.reductions)


def build_problem_b(sets: LoopSets, alpha: float, fixed: FixedMultipliers, previous: Previous,
                    shape: SDPShape = SDPShape(), pairs: frozenset[tuple[int, int]] | None = None,
                    grow: GrowObjective | None = None) -> SequentialSDP:
    """Problem B at level ``alpha`` (:func:`problem_b_free`, then :meth:`LevelFree.at_level`); ``grow`` adds the
    growth objective or bound (:func:`add_grow`)."""
    sdp = problem_b_free(sets, fixed, previous, shape, pairs).at_level(alpha, shape.reductions)
    if grow is not None:
        add_grow(sdp, sets, grow)
    return sdp


def box_moments(exps: np.ndarray, lo: np.ndarray, hi: np.ndarray, n: int) -> np.ndarray:
    """``int_box x^e dx`` for each row ``e`` (only the first ``n`` exponents, the state, may be non-zero)."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    e = np.asarray(exps[:, :n], dtype=float)
    return np.prod((hi ** (e + 1) - lo ** (e + 1)) / (e + 1), axis=1)
