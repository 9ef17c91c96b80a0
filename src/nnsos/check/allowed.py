"""The polynomials a certificate may multiply by, decided against the loop's own data (see
:mod:`nnsos.check.binding`, part (b)), and the rounding-bound comparison of polynomials the binding uses.

:class:`Allowed` holds the loop's inequalities and equalities (in the certificate's variables), the stated region
polynomials and the claimed ``V`` and region polynomial; its predicates decide single multiplied polynomials
(:meth:`Allowed.why_not`), families of them (:meth:`Allowed.batch_problem`, vectorised over the family), the
subtracted terms of an identity (:meth:`Allowed.term_problem`) and fixed factors (:meth:`Allowed.factor_problem`).
"""
from __future__ import annotations

from itertools import combinations, islice
from typing import Sequence

import numpy as np

from nnsos.check.identity import Unsound, read_batch, tree_value
from nnsos.check.serialize import poly_from_dict
from nnsos.models.semialgebraic import LoopSets, SuccessorSets
from nnsos.poly.batch import PolyBatch
from nnsos.poly.polynomial import Polynomial

EPS = float(np.finfo(float).eps)
REL_ROUND = 64 * EPS  # per-coefficient rounding allowance, relative to the coefficients compared
ABS_ROUND = 8 * EPS  # ... plus a few units of the largest coefficient (cancellations to exactly zero)
FILTER_POINTS, FILTER_SEED = 8, 20_251_218
"""Random points at which candidate products of inequalities are compared with a multiplied polynomial in value
(a filter before the exact comparison, :meth:`Allowed._products_like`)."""
FILTER_CHUNK = 100_000  # factor sets compared at once (bounded memory)
FILTER_RTOL = 1e-9
"""Relative tolerance of that filter, against the values with absolute coefficients (far above rounding)."""
MAX_FACTORS = 3  # largest product of inequalities a multiplier may carry (reduced: max_factors, default 2)
LoopLike = LoopSets | SuccessorSets


# ------------------------------------------------------------------------------------------- comparisons
def difference(p: Polynomial, q: Polynomial) -> tuple[float, bool]:
    """Largest coefficient difference of ``p`` and ``q`` and whether it is within the rounding bound.

    Coefficient ``e`` may differ by ``REL_ROUND * (|p_e| + |q_e|) + ABS_ROUND * max(|p|, |q|)`` (``max`` over
    all coefficients of both); polynomials in different numbers of variables never agree.
    """
    if p.nvars != q.nvars:
        return float("inf"), False
    d = p - q
    if d.nterms == 0:
        return 0.0, True
    mags = {e.tobytes(): c for e, c in zip((p.abs_coefs() + q.abs_coefs()).exps, (p.abs_coefs() + q.abs_coefs()).coefs)}
    scale = max(p.max_abs_coef() if p.nterms else 0.0, q.max_abs_coef() if q.nterms else 0.0)
    ok = all(abs(c) <= REL_ROUND * mags.get(e.tobytes(), 0.0) + ABS_ROUND * scale for e, c in zip(d.exps, d.coefs))
    return float(np.abs(d.coefs).max()), ok


def fit(p: Polynomial, nvars: int) -> Polynomial | None:
    """``p`` in ``nvars`` variables (embedded, or trailing unused variables dropped); ``None`` if impossible."""
    if p.nvars == nvars:
        return p
    if p.nvars < nvars:
        return p.embed(nvars, list(range(p.nvars)))
    if p.nterms and np.any(p.exps[:, nvars:]):
        return None
    return Polynomial(p.exps[:, :nvars].copy(), p.coefs.copy(), check=False) if p.nterms else Polynomial.zero(nvars)


def _key(p: Polynomial) -> bytes:
    return p.exps.tobytes() + bytes(str(p.exps.shape), "ascii")


def _support(p: Polynomial) -> frozenset[int]:
    """The variables ``p`` uses."""
    return frozenset(np.flatnonzero(p.exps.any(axis=0)).tolist()) if p.nterms else frozenset()


def base_sets(sets: LoopLike) -> LoopSets:
    """The loop sets of ``sets`` (the base of successor sets)."""
    return sets.base if isinstance(sets, SuccessorSets) else sets


# ------------------------------------------------------------------------------------------- allowed polynomials
class Allowed:
    """The polynomials a certificate in ``nvars`` variables may multiply by (:mod:`nnsos.check.binding`, part (b))."""

    def __init__(self, sets: LoopLike | None, nvars: int, region: Sequence[Polynomial] | None,
                 claimed: Sequence[Polynomial] | None, max_factors: int) -> None:
        self.nvars = nvars
        base = None if sets is None else base_sets(sets)
        ineqs = [] if base is None else list(base.g) + (list(sets.g_plus) if isinstance(sets, SuccessorSets) else [])
        eqs = [] if base is None else list(base.h) + (list(sets.h_plus) if isinstance(sets, SuccessorSets) else [])
        self.ineqs = [q for q in (fit(p, nvars) for p in ineqs) if q is not None]
        self.n = base.n if base is not None else nvars
        self.max_factors = max_factors
        self.index: dict[bytes, list[Polynomial]] = {}
        for q in self.ineqs:
            self.index.setdefault(_key(q), []).append(q)
        self.support = [_support(q) for q in self.ineqs]
        self.degrees = np.array([q.degree if q.nterms else 0 for q in self.ineqs], dtype=int)
        self.points = np.random.default_rng(FILTER_SEED).uniform(-2.0, 2.0, size=(FILTER_POINTS, nvars))
        self.ineq_batch = PolyBatch.of(self.ineqs, nvars)
        # values at the filter points, and with absolute coefficients at |points| (a scale of their rounding errors)
        values, bounds = self.ineq_batch.values_and_magnitudes(self.points)
        self.values, self.bounds = values.T, bounds.T
        self.products: dict[bytes, list[Polynomial]] = {}  # inequalities and their products only: >= 0
        self.batch_cache: dict[int, str] = {}  # gram_times node id -> batch_problem
        self.eqs = [q for q in (fit(p, nvars) for p in eqs) if q is not None]
        self.eq_index: dict[bytes, list[Polynomial]] = {}
        for p in self.eqs:
            self.index.setdefault(_key(p), []).append(p)
            self.eq_index.setdefault(_key(p), []).append(p)
        self.region = None if region is None else [q for q in (fit(p, nvars) for p in region) if q is not None]
        self.claimed = None if claimed is None else [q for q in (fit(p, nvars) for p in claimed) if q is not None]

    def _products_like(self, p: Polynomial) -> list[Polynomial]:
        """The products of 1 to ``max_factors`` of the loop's inequalities equal to ``p``, found on demand (all
        products up front are millions on a 64-neuron loop): of the factor sets of total degree ``deg p`` (a
        product's degree is the sum of its factors'), only those whose product matches ``p`` in value at
        :data:`FILTER_POINTS` random points are multiplied out, and those are compared with ``p`` exactly by the
        caller. The values only select candidates; they decide nothing."""
        key, exact = _key(p), _key(p) + p.coefs.tobytes()  # the filter is by value: one entry per polynomial
        if exact not in self.products:
            supp = _support(p)
            cand = np.array([i for i, s in enumerate(self.support) if s <= supp and 1 <= self.degrees[i] <= p.degree],
                            dtype=int)
            pv, pa = p(self.points), p.abs_coefs()(np.abs(self.points))
            found = []
            for k in range(1, min(self.max_factors, p.degree, len(cand)) + 1):
                every = combinations(cand.tolist(), k)
                while chunk := list(islice(every, FILTER_CHUNK)):
                    combos = np.array(chunk, dtype=int).reshape(-1, k)
                    combos = combos[self.degrees[combos].sum(axis=1) == p.degree]
                    prod_v, prod_a = self.values[combos].prod(axis=1), self.bounds[combos].prod(axis=1)
                    near = np.all(np.abs(prod_v - pv) <= FILTER_RTOL * (prod_a + pa), axis=1)
                    for combo in combos[near]:
                        prod = Polynomial.constant(self.nvars, 1.0)
                        for i in combo:
                            prod = prod * self.ineqs[i]
                        if _key(prod) == key:
                            found.append(prod)
            self.products[exact] = found
        return self.products[exact]

    def batch_problem(self, node: dict) -> str:
        """``""`` when every polynomial ``P_k`` of a ``gram_times`` node is loop data: one of the loop's constraints
        or a product of 1 to ``max_factors`` of its inequalities (the node's Gram matrices are proven PSD by the
        identity check); else what the first bad one is. Never ``c - V``, ``c - sigma_q`` or a region polynomial:
        those must stay terms of their own, where the templates and ``nnsos check`` read the level ``c`` off.

        A node's ``factors`` hint (``P_k`` is the product of the loop inequalities ``factors[k]``) is checked for
        all ``k`` at once: the products are multiplied out from the rebuilt inequalities and compared with
        ``P_k`` to the rounding bound of :func:`difference`. Polynomials whose hint is absent or does not hold
        go through :meth:`why_not` one by one. The hint only selects; the exact comparison decides."""
        key = id(node)
        if key not in self.batch_cache:
            polys = read_batch(node["polys"], "gram_times.polys")
            ok = np.zeros(len(polys), dtype=bool)
            hints = node.get("factors")
            if isinstance(hints, list) and len(hints) == len(polys) and self.ineqs:
                valid = [k for k, f in enumerate(hints) if isinstance(f, list) and 1 <= len(f) <= self.max_factors
                         and all(isinstance(i, int) and 0 <= i < len(self.ineqs) for i in f)]
                if valid:
                    prods = self.ineq_batch.products([hints[k] for k in valid])
                    ok[valid] = polys.take(valid).agree(prods, REL_ROUND, ABS_ROUND)
            why = ""
            for k in np.flatnonzero(~ok):
                p = polys[int(k)]
                if p.nterms and not (self.is_loop_constraint(p) or self.is_inequality_product(p)):
                    why = (f"its polynomial {int(k)} is not a loop constraint or a product of them (a family holds "
                           "only those: a c - V or region polynomial must be a term of its own)")
                    break
            self.batch_cache[key] = why
        return self.batch_cache[key]

    def is_loop_constraint(self, p: Polynomial) -> bool:
        """``p`` is one of the loop's inequalities or equalities (up to the rounding bound)."""
        return any(difference(p, c)[1] for c in self.index.get(_key(p), []))

    def is_equality(self, p: Polynomial) -> bool:
        """``p`` is one of the loop's equalities (up to the rounding bound), looked up by its monomials."""
        return any(difference(p, h)[1] for h in self.eq_index.get(_key(p), []))

    def is_inequality_product(self, p: Polynomial) -> bool:
        """``p`` is a product of 1 to ``max_factors`` of the loop's inequalities (so ``p >= 0`` on its set)."""
        return p.nterms > 0 and any(difference(p, c)[1] for c in self._products_like(p))

    def term_problem(self, node: dict) -> str:
        """``""`` when a subtracted term of an identity is non-negative on the set the identity is about, by its
        tree; else what it is. Allowed: a Gram leaf (the identity check proves it PSD), a decision scalar marked
        non-negative, a non-negative constant, non-negative sums and scalings of allowed terms, ``m p`` for an
        allowed term ``m`` and a polynomial ``p`` that :meth:`why_not` accepts (``p`` an equality: the term
        vanishes on the set, any ``m``), a ``product`` whose fixed factor :meth:`factor_problem` accepts, and a
        tree that spells out a polynomial :meth:`why_not` accepts (problem B's ``q = alpha - sigma_q``)."""
        op = node.get("op")
        if op == "gram":
            return ""
        if op == "gram_times":
            return self.batch_problem(node)
        if op == "linear":
            return "" if node.get("nonneg") and all(node["nonneg"]) else "a multiplier of free sign"
        if op == "mul":
            p = poly_from_dict(node["poly"])
            if self.is_equality(p):
                return ""
            why = self.why_not(p)
            return f"a multiple of a polynomial that is {why}" if why else self.term_problem(node["term"])
        if op == "product":
            return self.factor_problem(node["factor"]) or self.term_problem(node["term"])
        if op in ("const", "sum", "scale"):
            try:
                spelled = tree_value(node, self.nvars)
            except Unsound as exc:
                return f"a term with unusable numbers ({exc})"
            if not self.why_not(spelled):
                return ""
            if op == "const":
                return "a constant that is not a non-negative number"
            if op == "scale" and float(node["factor"]) >= 0:
                return self.term_problem(node["term"])
            if op == "sum":
                return next((why for why in map(self.term_problem, node["terms"]) if why), "")
            return "a negative multiple"
        return f"a {op!r} node"

    def factor_problem(self, factor: dict) -> str:
        """``""`` when a fixed factor (a ``product`` node's) is proven non-negative on the loop's set by its tree:
        sums, non-negative scalings and constants, Gram leaves (proven PSD by the identity check) and products
        of the loop's inequalities; else what is wrong."""
        stack = [factor]
        while stack:
            nd = stack.pop()
            op = nd.get("op")
            if op == "sum":
                stack.extend(nd["terms"])
            elif op == "scale" and float(nd["factor"]) >= 0:
                stack.append(nd["term"])
            elif op == "mul" and self.is_inequality_product(poly_from_dict(nd["poly"])):
                stack.append(nd["term"])
            elif op == "gram_times":
                if why := self.batch_problem(nd):
                    return f"a gram_times family whose {why.removeprefix('its ')}"
            elif op == "const":
                p = poly_from_dict(nd["poly"])
                if p.nterms and (p.degree > 0 or p.coefs.min() < 0):
                    return "a constant that is not a non-negative number"
            elif op != "gram":
                return f"not built from SOS multipliers of the loop's inequalities (node {op!r})"
        return ""

    def why_not(self, p: Polynomial) -> str:
        """``""`` when ``p`` is allowed, else what it is not."""
        if self.is_loop_constraint(p) or self.is_inequality_product(p):
            return ""
        if self.region is None or self.claimed is None:
            return "" if self.n == 0 or p.nterms == 0 or not np.any(p.exps[:, self.n:]) else "a polynomial of the lifting variables"
        if any(difference(p, q)[1] for q in self.region):
            return ""
        if p.nterms == 0 or (p.degree == 0 and p.coefs[0] >= 0):
            return ""
        zero = [0] * self.nvars
        for f in self.claimed:  # p = c - f: compared term by term with c - f, so that the rounding bound is that of
            c = (p + f).coefficient(zero)  # p's and f's coefficients, not of what is left after they cancel
            if difference(p, Polynomial.constant(self.nvars, c) - f)[1]:
                return ""
        return ("not a loop constraint, a product of them, a stated region polynomial, a non-negative constant, "
                "nor c - V or c - sigma_q for the claimed V and region")
