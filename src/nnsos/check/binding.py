"""Bind a certificate to its loop: are its identities the stability conditions *of this loop*?

Proving the identities of a certificate (:mod:`nnsos.check.recheck`, :mod:`nnsos.sos.certificate`) says nothing
about which loop they describe: the successor map, the constraint polynomials and the region are data inside
the certificate. Two independent checks tie them to the loop rebuilt from scratch.

:func:`bind_certificate` (coefficient-wise, to the rounding bound of :func:`difference`):

(a) the certificate's ``loop`` entry (:func:`~nnsos.check.serialize.loop_to_dict`) equals the sets rebuilt
    from the given loop with the recorded build options (variables, ``lambda0``, ``g``, ``h``, ``xplus``, tags,
    ``valid_box``; ``g_plus``, ``h_plus``, ``next_subs`` for successor sets). Every option builds a valid
    description of the same loop: redundant bounds hold, normalising is a positive scaling, eliminating an
    identity neuron substitutes it exactly, and cuts (``bounds_box``) hold on ``valid_box``, which the
    certificate must then prove contains its region (identities ``in_box_<state>``, as Algorithm 1 builds);
(b) every node of every identity uses only loop data. The allowed polynomials of a ``mul`` node
    (``term * poly``), read off the builders (``global_stability``, ``local_two_step``, ``reduced``,
    ``sequential_sdp``, ``multipliers``), are

    * a product of 1 to ``max_factors`` of the loop's inequalities (``g``, and ``g_plus`` for successor sets):
      ``sigma_i g_i``, ``tau_i g_i``, the pair products ``g_i g_j`` and the ``S_g`` products of the reduced
      parameterisation;
    * one of its equalities (``h``, ``h_plus``): ``p_k h_k``;
    * each polynomial ``P_k`` of a ``gram_times`` node (a family of SOS multipliers), by the same rules
      (:meth:`_Allowed.batch_problem`, which checks the node's ``factors`` hints for all ``k`` at once);
    * a stated region polynomial ``q_i`` of the problem (``Q = {q >= 0}``, local methods);
    * ``c - f`` for a constant ``c`` and a claimed polynomial ``f``: the certified ``V`` (``gamma - V`` of the
      two-step method's sublevel step) or region polynomial ``sigma_q`` (``alpha - sigma_q`` of Algorithm 1's
      problem A, and the previous region in its containment identity);
    * a constant ``>= 0`` (Algorithm 1's problem B: problem A's box multipliers ``c_k``, fixed).

    A ``product`` node (``term * F``) multiplies by a *fixed expression* ``F``: problem B's ``m_V`` and ``m_Q``,
    problem A's multipliers frozen at its proven point. ``F`` must be proven non-negative on the loop's set by
    its own tree: sums, non-negative scalings and constants, Gram leaves (which the identity check proves PSD)
    and products of the loop's inequalities (:meth:`_Allowed.factor_problem`).

    Every ``compose`` node must substitute the loop's successor map (``xplus`` and the identity on the
    lifting variables; ``next_subs`` for successor sets). A certificate that states no loop (``loop: None``)
    may use neither. Anything else is rejected naming the node.

    Part (b) applies to the identities that are hypotheses of the method's theorem (:data:`HYPOTHESES`, by
    certificate label: each must be present); the others are auxiliary and reported as such. The one auxiliary
    identity the methods build is Algorithm 1's ``containment`` (``Q^A`` inside ``Q^B``, eq:InvariantLocalAsymptoticStabilityQbSupersetConstraint):
    it makes the regions grow and is no part of the stability argument.

(c) every such hypothesis identity still states the theorem's condition: its key terms (``V(x)``, ``-V(x+)``,
    ``-||x||^2``; ``alpha - sigma_q(x+)`` and ``-m_Q q``; the box face; ``sigma_q q_i`` and ``-(gamma - V)``)
    occur with the right signs and every other term is subtracted (:mod:`nnsos.check.theorems`).

:func:`nnsos.check.graph.sample_graph` samples the true closed loop and checks that every sample lies in the
certificate's own sets.
"""
from __future__ import annotations

from itertools import combinations, islice
from typing import Iterator, Sequence

import numpy as np

from nnsos.check.graph import sample_graph
from nnsos.check.identity import Unsound, read_batch, tree_value
from nnsos.check.serialize import poly_from_dict
from nnsos.check.theorems import TemplateData, template_problems
from nnsos.errors import InputError
from nnsos.models.loop import NeuralLoop
from nnsos.models.semialgebraic import LoopSets, SuccessorSets, build_loop_sets, with_successor
from nnsos.poly.batch import PolyBatch
from nnsos.poly.polynomial import Polynomial

EPS = float(np.finfo(float).eps)
REL_ROUND = 64 * EPS  # per-coefficient rounding allowance, relative to the coefficients compared
ABS_ROUND = 8 * EPS  # ... plus a few units of the largest coefficient (cancellations to exactly zero)
FILTER_POINTS, FILTER_SEED = 8, 20_251_218
"""Random points at which candidate products of inequalities are compared with a multiplied polynomial in value
(a filter before the exact comparison, :meth:`_Allowed._products_like`)."""
FILTER_CHUNK = 100_000  # factor sets compared at once (bounded memory)
FILTER_RTOL = 1e-9
"""Relative tolerance of that filter, against the values with absolute coefficients (far above rounding)."""
MAX_FACTORS = 3  # largest product of inequalities a multiplier may carry (reduced: max_factors, default 2)
LoopLike = LoopSets | SuccessorSets
HYPOTHESES: dict[str, tuple[str, ...]] = {
    "decrease": ("decrease",),  # global: eq:SDPFormulationGlobalAsymptoticStability
    "local_sdp": ("decrease", "in_box_"),  # two-step, step 1: eq:LocalLyapunovDecreaseCond on Q (Q in the cuts' box)
    "sublevel": ("sublevel",),  # two-step, step 2: eq:SublevelSetCond, one per q_i
    "sequential": ("decrease", "invariance", "in_box_"),  # Algorithm 1: decrease, eq:BarrierCond, Q in the cuts' box
    "iqc": ("decrease", "in_box_"),  # quadratic constraints: decrease wherever they hold, {V <= 1} in the box
}
"""Per certificate label, the name prefixes of the identities that are hypotheses of the method's theorem (the
first ones must occur; ``in_box_`` ones when the loop has box cuts)."""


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


def _fit(p: Polynomial, nvars: int) -> Polynomial | None:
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


# ------------------------------------------------------------------------------------------- loop data
def rebuild_sets(loop: NeuralLoop, entry: dict) -> LoopLike:
    """The sets of ``loop`` built with the options recorded in a certificate's ``loop`` entry.

    Raises
    ------
    InputError
        The entry's ``build`` options are malformed.
    """
    try:
        build = entry["build"]
        lo_hi = build.get("bounds_box")
        box = None if lo_hi is None else (np.asarray(lo_hi[0], dtype=float), np.asarray(lo_hi[1], dtype=float))
        sets = build_loop_sets(loop, redundant=bool(build["redundant"]), normalize=bool(build["normalize"]),
                               eliminate=bool(build["eliminate"]), bounds_box=box)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"result.json: certificate loop.build: expected {{eliminate, bounds_box, redundant, "
                         f"normalize}} ({type(exc).__name__}: {exc})") from None
    return with_successor(sets) if entry.get("kind") == "successor" else sets


def _base(sets: LoopLike) -> LoopSets:
    return sets.base if isinstance(sets, SuccessorSets) else sets


def _recorded(sets: LoopLike) -> dict[str, list[Polynomial]]:
    """The polynomial lists of the ``loop`` entry, computed from rebuilt sets."""
    base = _base(sets)
    out = {"g": list(base.g), "h": list(base.h), "xplus": list(base.xplus)}
    if isinstance(sets, SuccessorSets):
        out.update(g_plus=list(sets.g_plus), h_plus=list(sets.h_plus), next_subs=list(sets.next_subs))
    return out


def successor_subs(sets: LoopLike) -> list[Polynomial]:
    """The substitution ``zeta -> zeta+`` of ``V(zeta+)``: ``xplus`` then the identity (``next_subs`` for ``xi``)."""
    if isinstance(sets, SuccessorSets):
        return list(sets.next_subs) + Polynomial.variables(sets.nxi)[sets.base.nz:]
    return list(sets.xplus) + Polynomial.variables(sets.nz)[sets.n:]


def _compare_entry(entry: dict, sets: LoopLike) -> tuple[list[str], float]:
    """Part (a): differences between the recorded and the rebuilt loop data."""
    base, problems, worst = _base(sets), [], 0.0
    if list(entry.get("vars", [])) != list(sets.names):
        problems.append(f"variables {entry.get('vars')} are not the loop's {list(sets.names)}")
    if entry.get("n") != base.n or list(entry.get("g_tags", [])) != list(base.g_tags) or list(
            entry.get("h_tags", [])) != list(base.h_tags):
        problems.append("state count or constraint tags differ from the loop's")
    lam = np.asarray(entry.get("lambda0", []), dtype=float)
    if lam.shape != base.lambda0.shape or np.any(np.abs(lam - base.lambda0) > REL_ROUND * (1 + np.abs(base.lambda0))):
        problems.append("equilibrium values lambda0 differ from the loop's")
    box = entry.get("valid_box")
    want = None if base.valid_box is None else [np.asarray(c, dtype=float).tolist() for c in base.valid_box]
    if box != want:
        problems.append(f"valid_box {box} is not the rebuilt {want}")
    for key, polys in _recorded(sets).items():
        got = entry.get(key)
        if not isinstance(got, list) or len(got) != len(polys):
            problems.append(f"{key}: expected {len(polys)} polynomials, got {len(got) if isinstance(got, list) else got}")
            continue
        for i, (d, p) in enumerate(zip(got, polys)):
            diff, ok = difference(poly_from_dict(d), p)
            worst = max(worst, diff if np.isfinite(diff) else worst)
            if not ok:
                problems.append(f"{key}[{i}] differs from the loop's (by {diff:.3g})")
    return problems, worst


# ------------------------------------------------------------------------------------------- tree nodes
def _walk(node: dict, path: str) -> Iterator[tuple[dict, str]]:
    """Every node below ``node`` with a readable path (iterative)."""
    stack = [(node, path)]
    while stack:
        nd, p = stack.pop()
        yield nd, p
        for i, t in enumerate(nd.get("terms", [])):
            stack.append((t, f"{p}.terms[{i}]"))
        if "term" in nd:
            stack.append((nd["term"], f"{p}.{nd['op']}"))


class _Allowed:
    """The polynomials a certificate in ``nvars`` variables may multiply by (see the module docstring)."""

    def __init__(self, sets: LoopLike | None, nvars: int, region: Sequence[Polynomial] | None,
                 claimed: Sequence[Polynomial] | None, max_factors: int) -> None:
        self.nvars = nvars
        base = None if sets is None else _base(sets)
        ineqs = [] if base is None else list(base.g) + (list(sets.g_plus) if isinstance(sets, SuccessorSets) else [])
        eqs = [] if base is None else list(base.h) + (list(sets.h_plus) if isinstance(sets, SuccessorSets) else [])
        self.ineqs = [q for q in (_fit(p, nvars) for p in ineqs) if q is not None]
        self.n = base.n if base is not None else nvars
        self.max_factors = max_factors
        self.index: dict[bytes, list[Polynomial]] = {}
        for q in self.ineqs:
            self.index.setdefault(_key(q), []).append(q)
        self.support = [_support(q) for q in self.ineqs]
        self.degrees = np.array([q.degree if q.nterms else 0 for q in self.ineqs], dtype=int)
        self.points = np.random.default_rng(FILTER_SEED).uniform(-2.0, 2.0, size=(FILTER_POINTS, nvars))
        self.values, self.bounds = self._values(self.ineqs)
        self.products: dict[bytes, list[Polynomial]] = {}  # inequalities and their products only: >= 0
        self.ineq_batch: PolyBatch | None = None
        self.batch_cache: dict[int, str] = {}  # gram_times node id -> batch_problem
        self.eqs = [q for q in (_fit(p, nvars) for p in eqs) if q is not None]
        self.eq_index: dict[bytes, list[Polynomial]] = {}
        for p in self.eqs:
            self.index.setdefault(_key(p), []).append(p)
            self.eq_index.setdefault(_key(p), []).append(p)
        self.region = None if region is None else [q for q in (_fit(p, nvars) for p in region) if q is not None]
        self.claimed = None if claimed is None else [q for q in (_fit(p, nvars) for p in claimed) if q is not None]

    def _values(self, polys: Sequence[Polynomial]) -> tuple[np.ndarray, np.ndarray]:
        """Values of ``polys`` at :attr:`points` and the same with absolute coefficients at ``|points|`` (a scale
        of their rounding errors), each of shape ``(len(polys), FILTER_POINTS)``."""
        if not polys:
            return np.zeros((0, FILTER_POINTS)), np.zeros((0, FILTER_POINTS))
        vals = np.array([q(self.points) for q in polys])
        absolute = np.array([q.abs_coefs()(np.abs(self.points)) for q in polys])
        return vals, absolute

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
            (pv,), (pa,) = self._values([p])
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
        """``""`` when every polynomial ``P_k`` of a ``gram_times`` node is one :meth:`why_not` accepts or an
        equality (the node's Gram matrices are proven PSD by the identity check); else what the first bad one is.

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
                    if self.ineq_batch is None:
                        self.ineq_batch = PolyBatch.of(self.ineqs, self.nvars)
                    prods = self.ineq_batch.products([hints[k] for k in valid])
                    ok[valid] = polys.take(valid).agree(prods, REL_ROUND, ABS_ROUND)
            why = ""
            for k in np.flatnonzero(~ok):
                p = polys[int(k)]
                if not self.is_equality(p) and (why := self.why_not(p)):
                    why = f"its polynomial {int(k)} is {why}"
                    break
            self.batch_cache[key] = why
        return self.batch_cache[key]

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
        if any(difference(p, c)[1] for c in self.index.get(_key(p), [])) or self.is_inequality_product(p):
            return ""
        if self.region is None or self.claimed is None:
            return "" if self.n == 0 or p.nterms == 0 or not np.any(p.exps[:, self.n:]) else "a polynomial of the lifting variables"
        if any(difference(p, q)[1] for q in self.region):
            return ""
        if p.nterms == 0 or (p.degree == 0 and p.coefs[0] >= 0):
            return ""
        for f in self.claimed:
            c = p + f  # constant iff p = c - f
            if difference(c, Polynomial.constant(self.nvars, c.coefficient([0] * self.nvars)))[1]:
                return ""
        return ("not a loop constraint, a product of them, a stated region polynomial, a non-negative constant, "
                "nor c - V or c - sigma_q for the claimed V and region")


def bind_certificate(cert: dict, loop: NeuralLoop, region: Sequence[Polynomial] | None = None,
                     claimed: Sequence[Polynomial] | None = None, max_factors: int = MAX_FACTORS,
                     label: str | None = None, sets: LoopLike | None = None) -> dict:
    """Prove that a certificate's identities use the data of ``loop`` and state its theorem (parts (a) to (c)).

    Parameters
    ----------
    cert
        One certificate as :func:`~nnsos.check.serialize.certificate_to_dict` writes it (a dict or parsed JSON).
    loop
        The closed loop, rebuilt from the result's source (``nnsos check``) or the run's own.
    region
        The problem's region polynomials ``q_i`` (in the state), and
    claimed
        the claimed ``V`` and region polynomial in the loop's shifted coordinates ``dz`` (or the state alone).
        When either is ``None`` (a live run vouching for the polynomials it built itself), polynomials of the
        state alone that are not loop constraints are accepted and counted under ``unchecked``.
    max_factors
        Largest product of inequalities allowed as one multiplied polynomial.
    label
        The certificate's label, selecting its hypotheses in :data:`HYPOTHESES` (``None``: every identity is one).
    sets
        :func:`rebuild_sets` of ``loop`` and the certificate's ``loop`` entry, when the caller already built them.

    Returns
    -------
    dict
        ``ok``, ``reason``, ``loop_max_difference`` (part (a)), ``mul_nodes``, ``compose_nodes``,
        ``compose_max_difference``, ``unchecked``, ``auxiliary`` (identities parts (b) and (c) do not apply
        to), ``templates`` (the identities part (c) compared with their theorem's template).
    """
    out: dict = {"ok": False, "reason": "", "loop_max_difference": None, "mul_nodes": 0, "compose_nodes": 0,
           "compose_max_difference": 0.0, "unchecked": int(region is None or claimed is None), "auxiliary": [],
           "templates": []}
    if "loop" not in cert:
        return {**out, "reason": "certificate does not state its loop"}
    entry, nvars, problems = cert["loop"], int(cert["nvars"]), list[str]()
    names = {str(c.get("name")) for c in cert["constraints"]}
    if entry is None:
        sets = None
        if list(cert["vars"]) != list(loop.state_names):
            problems.append(f"a certificate without loop data must be in the states {list(loop.state_names)}")
    else:
        sets = sets if sets is not None else rebuild_sets(loop, entry)
        problems, out["loop_max_difference"] = _compare_entry(entry, sets)
        if list(cert["vars"]) != list(sets.names)[:nvars]:
            problems.append(f"certificate variables {cert['vars']} are not the loop's {list(sets.names)}")
        box = _base(sets).valid_box
        missing = [] if box is None else [s for s in _base(sets).names[:_base(sets).n] if f"in_box_{s}" not in names]
        if missing:
            problems.append(f"cuts hold only on valid_box, but no identity proves the region inside it for {missing}")
    allowed = _Allowed(sets, nvars, region, claimed, max_factors)
    subs = None if sets is None else [_fit(p, nvars) for p in successor_subs(sets)[:nvars]]
    prefixes = HYPOTHESES.get(str(label)) if label is not None else None
    if label is not None and prefixes is None:
        problems.append(f"unknown certificate {label!r}; known: {', '.join(HYPOTHESES)}")
    for prefix in (prefixes or ()):
        if prefix != "in_box_" and not any(nm.startswith(prefix) for nm in names):  # in_box_: checked above
            problems.append(f"the theorem's identity {prefix!r} is missing")
    hypotheses = []
    for con in cert["constraints"]:
        if prefixes is not None and not str(con.get("name")).startswith(prefixes):
            out["auxiliary"].append(str(con.get("name")))
            continue
        hypotheses.append(con)
        for node, path in _walk(con["expr"], f"{con.get('name')}"):
            if node["op"] == "mul":
                out["mul_nodes"] += 1
                why = allowed.why_not(poly_from_dict(node["poly"]))
                if why:
                    problems.append(f"mul node {path}: its polynomial is {why}")
            elif node["op"] == "gram_times":
                out["mul_nodes"] += len(node["blocks"])
                why = allowed.batch_problem(node)
                if why:
                    problems.append(f"gram_times node {path}: {why}")
            elif node["op"] == "product":
                out["mul_nodes"] += 1
                why = allowed.factor_problem(node["factor"])
                if why:
                    problems.append(f"product node {path}: its fixed factor is {why}")
            elif node["op"] == "compose":
                out["compose_nodes"] += 1
                got = [poly_from_dict(s) for s in node["subs"]]
                if subs is None or len(got) != len(subs) or None in subs:
                    problems.append(f"compose node {path}: substitution is not the loop's successor map")
                    continue
                diffs = [difference(g, s) for g, s in zip(got, subs) if s is not None]
                out["compose_max_difference"] = max([out["compose_max_difference"]] + [d for d, _ in diffs])
                if not all(ok for _, ok in diffs):
                    problems.append(f"compose node {path}: substitution differs from the loop's successor map")
    valid_box = None if sets is None else _base(sets).valid_box
    out["templates"], wrong = template_problems(hypotheses, TemplateData(
        nvars, allowed.n, list(cert["vars"]), allowed.region, allowed.claimed, allowed.is_equality, valid_box,
        difference, allowed.term_problem))
    problems += wrong
    out["ok"], out["reason"] = not problems, "; ".join(problems[:4]) + (f" (+{len(problems) - 4} more)" if len(problems) > 4 else "")
    return out


def bind_to_loop(cert: dict, loop: NeuralLoop, region: Sequence[Polynomial], claimed: Sequence[Polynomial],
                 label: str, samples: int, seed: int, box: tuple[np.ndarray, np.ndarray] | None = None,
                 sets: LoopLike | None = None) -> dict:
    """Both checks of one certificate against ``loop``, as the run's pipeline and ``nnsos check`` make them.

    Returns
    -------
    dict
        ``binding`` (:func:`bind_certificate`) and ``graph`` (:func:`~nnsos.check.graph.sample_graph` with at
        least 10,000 samples; ``None`` for a certificate that does not state its loop, which the binding rejects).
    """
    binding = bind_certificate(cert, loop, region=region, claimed=claimed, label=label, sets=sets)
    graph = sample_graph(cert, loop, max(samples, 10_000), seed=seed, box=box) if "loop" in cert else None
    return {"binding": binding, "graph": graph}


def binding_failures(reports: dict[str, dict]) -> list[str]:
    """``label: reason`` of every failed check in ``{label: bind_to_loop(...)}``."""
    return [f"{label}: {part['reason']}" for label, rep in reports.items() for part in rep.values()
            if part is not None and not part["ok"]]
