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

:func:`add_identities` states the identities for given multipliers (decision or fixed polynomials);
:func:`build_problem_a` and :func:`build_problem_b` only choose which of them are decisions.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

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


def _remainder(prog: SOSProgram, identity: AffinePoly, name: str, reductions: Reductions) -> None:
    """Remainder SOS block on the monomials of half the identity's Newton polytope."""
    basis = remainder_basis(identity, prog.nvars, identity_degree(identity), 0, reductions.newton)
    prog.add_sos(identity, basis, name)


def _times_q(m: Multiplier, q: Multiplier) -> AffinePoly:
    """``m q`` (a frozen multiplier keeps its tree; a product of two decision polynomials is refused)."""
    if isinstance(m, AffinePoly):
        return m * q
    return q * m if isinstance(q, AffinePoly) else AffinePoly.from_poly(q * m)


def add_identities(prog: SOSProgram, sets: LoopSets, v: AffinePoly, sigma_q: Multiplier, alpha: float,
                   m_v: Multiplier, m_q: Multiplier, m_box: list[Multiplier], plan: DegreePlan, shape: SDPShape,
                   pairs: frozenset[tuple[int, int]] | None = None) -> dict[tuple[int, int], list[int]]:
    """State the decrease, invariance and box-containment identities with the given ``q``-multipliers.

    Adds the ``g``/``h`` (and pair) multipliers, sized to the degree of the identity they enter (that of
    ``V - V(x+)`` and ``m_V q``, resp. ``q(x+)`` and ``m_Q q``; the caps of the ``h`` and pair multipliers
    rise by ``plan``'s excess degrees), and the remainder blocks. ``sigma_q`` and the multipliers are fixed
    polynomials or decision polynomials, never both decisions in one product. Returns the Gram block ids of
    the pair multipliers of each product ``g_i g_j``.
    """
    nz, n = sets.nz, sets.n
    zv = Polynomial.variables(nz)
    state = range(n)
    mult = state if shape.reductions.state_multipliers else range(nz)  # variables of the g/h multipliers
    subs = list(sets.xplus) + zv[n:]
    q = alpha - sigma_q
    # q(x+) through the construction tree, so that the check bounds the rounding of the composition too
    sq_tree = sigma_q if isinstance(sigma_q, AffinePoly) else AffinePoly.from_poly(sigma_q, prog.ndec)
    q_next = alpha - sq_tree.compose(subs)
    xsq = sum((zv[i] * zv[i] for i in state), Polynomial.zero(nz))
    lhs = v - v.compose(subs) - xsq
    dq = _times_q(m_v, q)
    target = identity_degree(lhs, dq)
    terms: list[AffinePoly | None] = [dq]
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
    _remainder(prog, lhs - accumulate(terms, prog), "decrease", shape.reductions)
    bar_lhs = q_next - _times_q(m_q, q)
    tb = identity_degree(bar_lhs)
    eq_inv = shape.eq_degree + plan.invariance_excess()
    bterms: list[AffinePoly | None] = list(sos_times_all(prog, sets.g, _targets(sets, tb, constant),
                                                         [f"mu_g{i}" for i in range(len(sets.g))], mult,
                                                         no_constant=False, factors=singles))
    bterms += free_times_all(prog, sets.h, [min(tb, hk.degree + eq_inv) for hk in sets.h],
                             [f"r_h{k}" for k in range(len(sets.h))], mult)
    bterms += pair_terms(min(tb, shape.pair_degree + plan.invariance_excess()), "mu", False)
    _remainder(prog, bar_lhs - accumulate(bterms, prog), "invariance", shape.reductions)
    if sets.valid_box is not None:
        lo, hi = sets.valid_box
        for k, c_k in zip(state, m_box):
            face = (zv[k] - float(lo[k])) * (float(hi[k]) - zv[k])
            _remainder(prog, -_times_q(c_k, q) + face, f"in_box_{sets.names[k]}", shape.reductions)
    return pair_blocks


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


def build_problem_a(sets: LoopSets, alpha: float, sigma_q: Polynomial, shape: SDPShape = SDPShape(),
                    pairs: frozenset[tuple[int, int]] | None = None) -> SequentialSDP:
    """Problem A (``eq:SDPFormulationInvariantLocalAsymptoticStabilityProbA``) at level ``alpha``: ``sigma_q``
    fixed, ``V`` and the multipliers ``m_V``, ``m_Q`` (and ``c_k``) free. ``pairs`` keeps only those products
    ``g_i g_j`` of the ``g_pairs`` family (``None``: all)."""
    prog, v = _program_and_v(sets, shape)
    plan = DegreePlan.of(sets, shape, identity_degree(sigma_q))
    m_v, m_q, m_box = _decision_multipliers(prog, sets, plan, shape)
    pair_blocks = add_identities(prog, sets, v, sigma_q, alpha, m_v, m_q, m_box, plan, shape, pairs)
    return SequentialSDP(prog, v, sigma_q, m_v, m_q, m_box, pair_blocks, plan)


def build_problem_b(sets: LoopSets, alpha: float, fixed: FixedMultipliers, previous: Previous,
                    shape: SDPShape = SDPShape(), pairs: frozenset[tuple[int, int]] | None = None,
                    grow: GrowObjective | None = None) -> SequentialSDP:
    """Problem B (``eq:SDPFormulationInvariantLocalAsymptoticStabilityProbB``) at level ``alpha``: A's
    multipliers ``fixed``, ``V`` and ``sigma_q`` (SOS without constant, basis ``shape.sigma_q_kind``) free, and
    ``previous``'s region inside the new one; ``grow`` adds the growth objective or bound."""
    prog, v = _program_and_v(sets, shape)
    sq, _ = prog.sos_poly(sigma_q_basis(sets.nz, sets.n, shape.sigma_q_kind), "sigma_q")
    plan = DegreePlan.of(sets, shape, identity_degree(sq))
    m_box: list[Multiplier] = list(fixed.box)
    pair_blocks = add_identities(prog, sets, v, sq, alpha, fixed.m_v, fixed.m_q, m_box, plan, shape, pairs)
    sq_a, alpha_a = previous.sigma_q, previous.alpha
    # the multiplier of alpha^A - sigma_q^A must vanish at 0 (the identity is 0 there): x^T C x
    c_b = sos_times(prog, alpha_a - sq_a, sq_a.degree + 2, range(sets.n), name="c_B")
    contain = sq_a - sq - accumulate([c_b], prog)
    _remainder(prog, contain, "containment", shape.reductions)
    if grow is not None:
        lo, hi = grow.box
        integral = sq.functional(sq.exps, box_moments(sq.exps, lo, hi, sets.n))
        if grow.bound is None:
            prog.minimize(integral)
        else:
            prog.add_nonneg(grow.bound - integral, "grow")
    return SequentialSDP(prog, v, sq, fixed.m_v, fixed.m_q, m_box, pair_blocks, plan)


@dataclass(frozen=True)
class ProblemA:
    """What problem A needs besides its level: the fixed ``sigma_q`` and the pair products kept."""

    sigma_q: Polynomial
    pairs: frozenset[tuple[int, int]] | None = None
    kind: ClassVar[str] = "A"

    def build(self, sets: LoopSets, alpha: float, shape: SDPShape) -> SequentialSDP:
        """:func:`build_problem_a` at level ``alpha``."""
        return build_problem_a(sets, alpha, self.sigma_q, shape, self.pairs)


@dataclass(frozen=True)
class ProblemB:
    """What problem B needs besides its level: A's fixed multipliers, A's region, pairs kept, growth objective."""

    fixed: FixedMultipliers
    previous: Previous
    pairs: frozenset[tuple[int, int]] | None = None
    grow: GrowObjective | None = None
    kind: ClassVar[str] = "B"

    def build(self, sets: LoopSets, alpha: float, shape: SDPShape) -> SequentialSDP:
        """:func:`build_problem_b` at level ``alpha``."""
        return build_problem_b(sets, alpha, self.fixed, self.previous, shape, self.pairs, self.grow)


def box_moments(exps: np.ndarray, lo: np.ndarray, hi: np.ndarray, n: int) -> np.ndarray:
    """``int_box x^e dx`` for each row ``e`` (only the first ``n`` exponents, the state, may be non-zero)."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    e = np.asarray(exps[:, :n], dtype=float)
    return np.prod((hi ** (e + 1) - lo ** (e + 1)) / (e + 1), axis=1)
