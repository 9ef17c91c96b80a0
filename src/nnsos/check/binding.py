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
    * each polynomial ``P_k`` of a ``gram_times`` node (a family of SOS multipliers): loop data only, one of
      the above two kinds (:meth:`Allowed.batch_problem`, which checks the node's ``factors`` hints for all
      ``k`` at once);
    * a stated region polynomial ``q_i`` of the problem (``Q = {q >= 0}``, local methods);
    * ``c - f`` for a constant ``c`` and a claimed polynomial ``f``: the certified ``V`` (``gamma - V`` of the
      two-step method's sublevel step) or region polynomial ``sigma_q`` (``alpha - sigma_q`` of Algorithm 1's
      problem A, and the previous region in its containment identity);
    * a constant ``>= 0`` (Algorithm 1's problem B: problem A's box multipliers ``c_k``, fixed).

    A ``product`` node (``term * F``) multiplies by a *fixed expression* ``F``: problem B's ``m_V`` and ``m_Q``,
    problem A's multipliers frozen at its proven point. ``F`` must be proven non-negative on the loop's set by
    its own tree: sums, non-negative scalings and constants, Gram leaves (which the identity check proves PSD)
    and products of the loop's inequalities (:meth:`Allowed.factor_problem`).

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

from typing import Iterator, Sequence

import numpy as np

from nnsos.check.allowed import MAX_FACTORS, REL_ROUND, Allowed, LoopLike, base_sets, difference, fit
from nnsos.check.graph import sample_graph
from nnsos.check.serialize import poly_from_dict
from nnsos.check.theorems import TemplateData, template_problems
from nnsos.errors import InputError
from nnsos.models.loop import NeuralLoop
from nnsos.models.semialgebraic import SuccessorSets, build_loop_sets, with_successor
from nnsos.poly.polynomial import Polynomial

HYPOTHESES: dict[str, tuple[str, ...]] = {
    "decrease": ("decrease",),  # global: eq:SDPFormulationGlobalAsymptoticStability
    "local_sdp": ("decrease", "in_box_"),  # two-step, step 1: eq:LocalLyapunovDecreaseCond on Q (Q in the cuts' box)
    "sublevel": ("sublevel",),  # two-step, step 2: eq:SublevelSetCond, one per q_i
    "sequential": ("decrease", "invariance", "in_box_"),  # Algorithm 1: decrease, eq:BarrierCond, Q in the cuts' box
    "iqc": ("decrease", "in_box_"),  # quadratic constraints: decrease wherever they hold, {V <= 1} in the box
}
"""Per certificate label, the name prefixes of the identities that are hypotheses of the method's theorem (the
first ones must occur; ``in_box_`` ones when the loop has box cuts)."""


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


def _recorded(sets: LoopLike) -> dict[str, list[Polynomial]]:
    """The polynomial lists of the ``loop`` entry, computed from rebuilt sets."""
    base = base_sets(sets)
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
    base, problems, worst = base_sets(sets), [], 0.0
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
        box = base_sets(sets).valid_box
        missing = [] if box is None else [s for s in base_sets(sets).names[:base_sets(sets).n] if f"in_box_{s}" not in names]
        if missing:
            problems.append(f"cuts hold only on valid_box, but no identity proves the region inside it for {missing}")
    allowed = Allowed(sets, nvars, region, claimed, max_factors)
    subs = None if sets is None else [fit(p, nvars) for p in successor_subs(sets)[:nvars]]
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
    valid_box = None if sets is None else base_sets(sets).valid_box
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
