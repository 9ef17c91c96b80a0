"""Theorem templates: does each hypothesis identity still state the method's condition, key terms and signs included?

Parts (a) and (b) of :mod:`nnsos.check.binding` prove that an identity uses only the loop's data; they do not
prove that it says what the theorem needs. A certificate whose decrease identity lost its ``-V(x+)`` or
``-||x||^2`` term (the remainder's Gram matrix adjusted to match) still passes them and the identity proof, but
proves nothing about the loop. :func:`template_problems` reads each hypothesis identity's tree at its *linear
positions*: the nodes reached from the root through ``sum`` and ``scale`` nodes only, each with its sign (the
product of the ``scale`` factors on the way); ``mul``, ``product``, ``compose``, ``gram``, ``linear`` and
``const`` nodes there are the identity's *terms* (their insides are not walked, only recognised). Every identity
is ``sum_k c_k T_k`` (proven SOS); its template, by name:

``decrease`` (global ``eq:LyapunovDecreaseCond``; local, reduced and Algorithm 1 ``eq:LocalLyapunovDecreaseCond``)
    ``V(x) - V(x+) - ||x||^2 - sum(multiplier terms)``: exactly one ``compose`` term, with sign ``-1``; its
    inner tree ``V`` (read at its own linear positions) must contain a Gram leaf of the Lyapunov block (``P``,
    ``V``, or the reduced parameterisation's ``V.Q`` and ``V.P`` of ``eq:ReducedLyapunovParam``, whose other
    terms are ``P_eps ||x||^2`` and the ``S_g`` products ``mul(V.S_g[..], g_I)``) and each of ``V``'s terms
    must occur in the identity with the same sign (identical nodes: same block, basis and ``Q``), so ``V(x)``
    and ``V(x+)`` are one function (the substitution itself is part (b)'s); no further Lyapunov Gram leaf may
    occur; the ``const`` terms not in ``V`` must sum to exactly ``-sum_i x_i^2`` over the states (the strict
    decrease margin), to the rounding bound of :func:`~nnsos.check.binding.difference`.
``invariance`` (Algorithm 1, ``eq:BarrierCond`` with ``q = alpha - sigma_q``)
    ``q(x+) - m_Q q - sum(multiplier terms)``: exactly one ``compose`` term, sign ``-1``, of ``sigma_q`` (a
    ``const`` node in problem A, the ``sigma_q`` Gram leaf in problem B); a subtracted ``m_Q q`` term whose
    ``q`` is ``alpha - sigma_q`` for that same ``sigma_q`` (problem A: ``mul`` by the polynomial
    ``alpha - sigma_q``; problem B: ``product`` of ``m_Q`` with the tree ``alpha - sigma_q``); the ``const``
    terms summing to exactly that ``alpha > 0``.
``in_box_<state>`` (Algorithm 1: ``Q`` inside the cuts' box)
    ``(x_k - lo_k)(hi_k - x_k) - c_k q``: the ``const`` terms summing to exactly the face polynomial of the
    recorded ``valid_box``.
``sublevel<i>`` (two-step, step 2, ``eq:SublevelSetCond``)
    ``sigma_q q_i - (gamma - V) - sum(multiplier terms)``: exactly one term with sign ``+``, a ``mul`` by the
    stated ``q_i`` (every stated ``q_i`` needs its identity); ``gamma - V`` subtracted, for a claimed ``V``:
    as ``const`` terms summing to ``V - gamma`` (variant "fixed", or the linear ``gamma`` leaf with sign ``-``
    plus ``const`` ``V`` for the maximisation), or a subtracted ``mul`` by ``gamma - V`` (variant
    "bisection", ``sigma_gamma (gamma - V)``, then no ``const`` term). When no ``V`` is claimed (a live run
    vouching for its own polynomials), ``gamma - V`` is any non-constant polynomial and ``sigma_gamma`` is
    recognised by its Gram block's name.

Every other term must be subtracted (sign ``< 0``; a ``mul`` by one of the loop's equalities may have either
sign): a term added to the left-hand side with sign ``+`` weakens what the identity says. Identities of other
names (Algorithm 1's auxiliary ``containment``) have no template.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from nnsos.check.serialize import poly_from_dict
from nnsos.poly.polynomial import Polynomial

LYAPUNOV_BLOCKS = ("P", "V", "V.Q", "V.P")
"""Gram block names of ``V``: global ``P``, local and Algorithm 1 ``V``, reduced ``V.Q`` and ``V.P``."""
TOL = 64 * float(np.finfo(float).eps)  # signs and scalings are exact products of the builders' +-1 factors

Term = tuple[float, dict]
Difference = Callable[[Polynomial, Polynomial], tuple[float, bool]]


@dataclass(frozen=True)
class TemplateData:
    """What the templates compare against, in the certificate's ``nvars`` variables.

    Parameters
    ----------
    nvars, n
        Number of variables of the certificate and of states (the first ``n``).
    names
        The certificate's variable names.
    region
        The stated region polynomials ``q_i`` (``None``: not known).
    claimed
        The claimed ``V`` and region polynomial (``None`` or empty: not known; ``gamma - V`` is then recognised
        by its form only).
    is_equality
        Whether a polynomial is one of the loop's equalities ``h`` (and ``h_plus``): their multipliers are free,
        either sign is allowed.
    valid_box
        The recorded ``valid_box`` ``(lo, hi)`` of the cuts, or ``None``.
    difference
        The rounding-bound comparison of :mod:`nnsos.check.binding`.
    nonneg
        ``""`` when a subtracted term is non-negative on the identity's set by its tree, else what it is
        (:meth:`nnsos.check.allowed.Allowed.term_problem`).
    """

    nvars: int
    n: int
    names: Sequence[str]
    region: Sequence[Polynomial] | None
    claimed: Sequence[Polynomial] | None
    is_equality: Callable[[Polynomial], bool]
    valid_box: tuple[np.ndarray, np.ndarray] | None
    difference: Difference
    nonneg: Callable[[dict], str]


def linear_terms(node: dict, sign: float = 1.0) -> list[Term]:
    """The terms of ``node`` at linear positions (through ``sum`` and ``scale`` only) with their signs."""
    out, stack = [], [(node, sign)]
    while stack:
        nd, s = stack.pop()
        if nd.get("op") == "sum":
            stack.extend((t, s) for t in reversed(nd["terms"]))
        elif nd.get("op") == "scale":
            stack.append((nd["term"], s * float(nd["factor"])))
        else:
            out.append((s, nd))
    return out


def _same(a: dict, b: dict) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def _is(c: float, want: float) -> bool:
    return abs(c - want) <= TOL * max(1.0, abs(want))


def _const_sum(terms: list[Term], nvars: int) -> Polynomial:
    total = Polynomial.zero(nvars)
    for c, nd in terms:
        if nd["op"] == "const":
            total = total + poly_from_dict(nd["poly"]) * c
    return total


def _constant_of(p: Polynomial, data: TemplateData) -> float | None:
    """The constant ``p`` is (to the rounding bound), or ``None`` when it is not constant."""
    c = p.coefficient([0] * p.nvars) if p.nterms else 0.0
    return c if data.difference(p, Polynomial.constant(p.nvars, c))[1] else None


def _equal_to(term: Term) -> Callable[[float, dict], bool]:
    """Predicate: the same node with the same sign."""
    return lambda c, nd: _is(c, term[0]) and _same(nd, term[1])


def _gram_block(nd: dict) -> str:
    return str(nd.get("gram", {}).get("block", "")) if nd.get("op") == "gram" else ""


class _Reader:
    """One identity's terms, the ones a template takes as its key terms, and what is wrong."""

    def __init__(self, con: dict, data: TemplateData) -> None:
        self.name, self.data = str(con.get("name")), data
        self.terms = linear_terms(con["expr"])
        self.used: set[int] = set()
        self.problems: list[str] = []

    def fail(self, what: str) -> None:
        self.problems.append(f"identity {self.name!r} is not the theorem's condition: {what}")

    def take(self, pred: Callable[[float, dict], bool], limit: int | None = None) -> list[Term]:
        """The unused terms satisfying ``pred`` (the first ``limit`` of them), marked used."""
        hits = [(i, t) for i, t in enumerate(self.terms) if i not in self.used and pred(*t)][:limit]
        self.used.update(i for i, _ in hits)
        return [t for _, t in hits]

    def successor_term(self, what: str) -> dict | None:
        """The inner tree of the one ``compose`` term, which must have sign ``-1`` (``None`` and a problem if not)."""
        comp = self.take(lambda c, nd: nd["op"] == "compose")
        if len(comp) == 1 and _is(comp[0][0], -1.0):
            return comp[0][1]["term"]
        self.fail(f"expected one {what} term (compose with sign -1), found {[f'{c:+.3g}' for c, _ in comp] or 'none'}")
        return None

    def consts(self) -> Polynomial:
        """Sum of the unused ``const`` terms (marked used)."""
        return _const_sum(self.take(lambda c, nd: nd["op"] == "const"), self.data.nvars)

    def rest_subtracted(self) -> None:
        """Every term no template key took must be subtracted (or multiply an equality) and be non-negative on
        the identity's set by its tree (so that it only strengthens what the identity proves)."""
        for i, (c, nd) in enumerate(self.terms):
            if i in self.used:
                continue
            if nd["op"] == "mul" and self.data.is_equality(poly_from_dict(nd["poly"])):
                continue
            if c >= 0:
                self.fail(f"a {nd['op']!r} term with sign {c:+.3g} (multiplier terms must be subtracted)")
            elif why := self.data.nonneg(nd):
                self.fail(f"a subtracted {nd['op']!r} term that is not proven non-negative: {why}")


def _decrease(r: _Reader) -> None:
    data = r.data
    composed = r.successor_term("-V(x+)")
    if composed is None:
        return
    v_terms = linear_terms(composed)
    if not any(_gram_block(nd) in LYAPUNOV_BLOCKS for _, nd in v_terms):
        r.fail("the composed term V(x+) has no Gram leaf of the Lyapunov block")
    for term in v_terms:
        if not r.take(_equal_to(term), limit=1):
            r.fail(f"the term {term[1]['op']!r} of V(x+) does not occur as +V(x) (V(x) and V(x+) must be one V)")
            return
    extra = r.take(lambda c, nd: _gram_block(nd) in LYAPUNOV_BLOCKS)
    if extra:
        r.fail(f"{len(extra)} further Gram leaves of the Lyapunov block besides V(x)")
    margin = r.consts()
    want = Polynomial.zero(data.nvars)
    for i in range(data.n):
        want = want - Polynomial.variable(data.nvars, i) ** 2
    diff, ok = data.difference(margin, want)
    if not ok:
        r.fail(f"the constant terms are not the strict-decrease margin -sum_i x_i^2 (off by {diff:.3g})")


def _q_of(nd: dict, s_node: dict, data: TemplateData) -> float | None:
    """``alpha`` when the multiplier term ``nd`` multiplies ``q = alpha - sigma_q`` for ``sigma_q = s_node``."""
    if nd["op"] == "mul" and s_node["op"] == "const":
        return _constant_of(poly_from_dict(nd["poly"]) + poly_from_dict(s_node["poly"]), data)
    if nd["op"] == "product":
        inner = linear_terms(nd["term"])
        consts = [t for t in inner if t[1]["op"] == "const"]
        sq = [t for t in inner if t[1]["op"] != "const"]
        if len(sq) == 1 and _is(sq[0][0], -1.0) and _same(sq[0][1], s_node):
            return _constant_of(_const_sum(consts, data.nvars), data)
    return None


def _invariance(r: _Reader) -> None:
    s_node = r.successor_term("-sigma_q(x+)")
    if s_node is None:
        return
    m_q = r.take(lambda c, nd: c < 0 and _q_of(nd, s_node, r.data) is not None)
    if not m_q:
        r.fail("no subtracted m_Q q term with q = alpha - sigma_q for the composed sigma_q")
        return
    if why := r.data.nonneg(m_q[0][1]):
        r.fail(f"the m_Q q term is not proven non-negative: {why}")
    alpha = _q_of(m_q[0][1], s_node, r.data)
    got = _constant_of(r.consts(), r.data)
    if alpha is None or alpha <= 0 or got is None or abs(got - alpha) > TOL * max(1.0, abs(alpha)):
        r.fail(f"the constant terms ({got}) are not alpha = {alpha} > 0 of q = alpha - sigma_q")


def _in_box(r: _Reader) -> None:
    data, state = r.data, r.name[len("in_box_"):]
    names = list(data.names[: data.n])
    if data.valid_box is None or state not in names:
        r.fail(f"no valid_box face for {state!r}")
        return
    k, (lo, hi) = names.index(state), data.valid_box
    zk = Polynomial.variable(data.nvars, k)
    face = (zk - float(lo[k])) * (float(hi[k]) - zk)
    diff, ok = data.difference(r.consts(), face)
    if not ok:
        r.fail(f"the constant terms are not the face (x_k - lo_k)(hi_k - x_k) of valid_box (off by {diff:.3g})")


def _minus_v(p: Polynomial, data: TemplateData) -> bool:
    """``p = gamma - V`` for a claimed ``V`` (any non-constant ``p`` when none is known)."""
    if not data.claimed:
        return p.nterms > 0 and p.degree > 0
    return any(f.degree > 0 and _constant_of(p + f, data) is not None for f in data.claimed)


def _sublevel(r: _Reader) -> None:
    data = r.data
    index = r.name[len("sublevel"):]
    qs = r.take(lambda c, nd: c > 0 and nd["op"] == "mul")
    if len(qs) != 1:
        r.fail(f"expected one +sigma_q q_i term, found {len(qs)}")
    elif data.region is not None:
        i = int(index) if index.isdigit() else -1
        if not 0 <= i < len(data.region) or not data.difference(poly_from_dict(qs[0][1]["poly"]), data.region[i])[1]:
            r.fail(f"the +sigma_q q_i term does not multiply the stated q_{index}")
    slack = r.take(lambda c, nd: c < 0 and nd["op"] == "mul" and _minus_v(poly_from_dict(nd["poly"]), data) and (
        bool(data.claimed) or _gram_block(nd["term"]).startswith("sigma_gamma")))  # V unknown: by its multiplier
    for _, nd in qs + slack:
        if why := data.nonneg(nd):
            r.fail(f"a multiplier term that is not proven non-negative: {why}")
    r.take(lambda c, nd: c < 0 and nd["op"] == "linear" and nd.get("vars") == ["gamma"])
    consts = r.consts()
    if slack:
        if consts.nterms and not data.difference(consts, Polynomial.zero(data.nvars))[1]:
            r.fail("constant terms besides sigma_gamma (gamma - V)")
    elif not _minus_v(-consts, data):
        r.fail("no subtracted gamma - V term for the claimed V (as constants, or sigma_gamma (gamma - V))")


TEMPLATES: dict[str, Callable[[_Reader], None]] = {
    "decrease": _decrease, "invariance": _invariance, "in_box_": _in_box, "sublevel": _sublevel}
"""Template by identity-name prefix (module docstring)."""


def template_problems(constraints: Sequence[dict], data: TemplateData) -> tuple[list[str], list[str]]:
    """Check each identity against its theorem's template (module docstring).

    Parameters
    ----------
    constraints
        The hypothesis identities of one certificate (``{"name", "expr", ...}``).
    data
        What to compare against.

    Returns
    -------
    tuple of list of str
        The names of the identities checked against a template, and what is wrong (empty when all match).
    """
    checked, problems = [], []
    names = {str(c.get("name")) for c in constraints}
    if data.region is not None and any(n.startswith("sublevel") for n in names):
        problems += [f"no identity 'sublevel{i}' proves the sublevel set inside q_{i} >= 0"
                     for i in range(len(data.region)) if f"sublevel{i}" not in names]
    for con in constraints:
        name = str(con.get("name"))
        rule = next((f for prefix, f in TEMPLATES.items() if name.startswith(prefix)), None)
        if rule is None:
            continue
        reader = _Reader(con, data)
        rule(reader)
        if not reader.problems:
            reader.rest_subtracted()
        checked.append(name)
        problems += reader.problems
    return checked, problems
