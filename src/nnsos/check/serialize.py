"""Self-contained, JSON-ready form of a solved SOS program (the ``certificate`` entry of ``result.json``).

:func:`certificate_to_dict` writes every constraint of an :class:`~nnsos.sos.program.SOSProgram` with the
solver's numbers substituted, so that ``nnsos check`` (:mod:`nnsos.check.recheck`) can rebuild and re-check
each identity later without the program, the solver or the code that built the program. Each constraint's
construction tree (:class:`~nnsos.poly.affine.Expr`) becomes nested dictionaries, one per node, keyed by
``"op"``:

=============  ================================================================================================
``const``      ``{"poly": P}``, a fixed polynomial
``linear``     ``{"exponents", "scale", "values", "nonneg", "vars"}``: ``sum_k scale[k] values[k] z^exponents[k]``
               where ``values[k]`` is the decision variable and ``nonneg[k]`` says it must be ``>= 0``
``gram``       ``{"gram": {"block", "basis", "Q"}}``: ``nu^T Q nu`` with ``nu`` the monomials ``basis``
               (``Q`` is a multiplier's Gram matrix and must be PSD)
``gram_times`` ``{"basis", "blocks", "Q", "polys", "factors"}``: ``sum_k (nu^T Q[k] nu) P_k`` for the batch
               ``polys`` (:func:`batch_to_dict`); every ``Q[k]`` must be PSD; ``factors[k]`` (or ``None``)
               names the loop inequalities ``P_k`` is claimed to be the product of (read back by
               :func:`nnsos.check.identity.read_batch`)
``sum``        ``{"terms": [...]}`` (nested sums are flattened)
``scale``      ``{"factor": f, "term": T}``: ``f * T``
``mul``        ``{"poly": P, "term": T}``: ``T * P``
``product``    ``{"factor": F, "term": T}``: ``T * F`` for a fixed expression ``F`` (a multiplier frozen at an
               earlier program's proven point; its Gram leaves, blocks named ``fixed:<name>``, must be PSD)
``compose``    ``{"subs": [P_0, ...], "term": T}``: ``T(P_0, P_1, ...)``
``functional`` ``{"exponents", "weights", "term": T}``: the constant ``sum_k weights[k] * [z^exponents[k]] T``
=============  ================================================================================================

A node type this module does not know is written as ``{"op": "unsupported", "type": name}`` (the run is
never failed over its export; ``nnsos check`` refuses such a certificate as bad input).

A polynomial ``P`` is ``{"nvars", "exponents", "coefficients"}``. A constraint is ``{"name", "kind", "expr"}``
with ``kind`` ``"sos"`` (``expr = nu^T Q nu`` for the remainder ``{"basis", "Q"}`` stored under
``"remainder"``), ``"zero"`` (``expr = 0``) or ``"nonneg"`` (the scalar ``expr >= 0``).

The entry ``loop`` (:func:`loop_to_dict`) states the loop data the identities were built from: the constraint
polynomials ``g >= 0``, ``h = 0``, the successor map and the options that built them, so that
:mod:`nnsos.check.binding` can rebuild them from the problem's source and compare. It is ``None`` for a program
in the state alone that uses no loop data (the two-step method's sublevel step when ``V`` depends on ``x`` only).
"""
from __future__ import annotations

import numpy as np

from nnsos.errors import InputError
from nnsos.models.semialgebraic import LoopSets, SuccessorSets
from nnsos.poly.affine import (ComposeExpr, ConstExpr, Expr, FixedGramLeaf, FunctionalExpr, GramLeaf, GramTimesExpr,
                               LinearLeaf, MulExpr, ProductExpr, ScaleExpr, SumExpr)
from nnsos.poly.batch import PolyBatch
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.program import SOSProgram

FORMAT = "nnsos-certificate-1"


def poly_to_dict(poly: Polynomial) -> dict:
    """``{"nvars", "exponents", "coefficients"}`` of a polynomial (``nvars`` keeps the zero polynomial typed).

    Parameters
    ----------
    poly
        Any polynomial.

    Returns
    -------
    dict
        JSON-ready lists.
    """
    return {"nvars": int(poly.nvars), "exponents": poly.exps.tolist(), "coefficients": poly.coefs.tolist()}


def loop_to_dict(sets: LoopSets | SuccessorSets) -> dict:
    """The loop data a program was built from, JSON-ready (the certificate's ``loop`` entry).

    Parameters
    ----------
    sets
        :class:`~nnsos.models.semialgebraic.LoopSets` (variables ``dz = [x, dlambda]``) or
        :class:`~nnsos.models.semialgebraic.SuccessorSets` (``xi = [x, dlambda, dlambda+]``).

    Returns
    -------
    dict
        ``vars``, ``n``, ``lambda0``, ``g``, ``g_tags``, ``h``, ``h_tags``, ``xplus`` (polynomials in ``dz``),
        ``valid_box`` (``[lo, hi]`` or ``None``), ``build`` (``eliminate``, ``bounds_box``, ``redundant``,
        ``normalize``: arguments of :func:`~nnsos.models.semialgebraic.build_loop_sets` that rebuild the same
        ``g`` and ``h``) and ``kind`` (``"loop"``); successor sets add ``g_plus``, ``h_plus``, ``next_subs``
        (in ``xi``) and have ``kind`` ``"successor"``.

    Notes
    -----
    :class:`LoopSets` does not store its build options; they are read off the sets: ``eliminate`` is false
    exactly when an identity neuron was kept as a lifting variable, ``redundant`` true when a redundant bound
    (tag ``:bound``) is present, ``normalize`` true when every ``g_i`` and ``h_j`` already has largest
    coefficient 1 (normalising them again changes nothing), ``bounds_box`` is ``valid_box``. Options that cannot
    be read off this way give the same sets either way.
    """
    succ = sets if isinstance(sets, SuccessorSets) else None
    base: LoopSets = sets.base if isinstance(sets, SuccessorSets) else sets
    loop = base.loop
    kept_identity = any(loop.activations[i].is_identity for i in base.kept_neurons)
    box = None if base.valid_box is None else [np.asarray(c, dtype=float).tolist() for c in base.valid_box]
    polys = list(base.g) + list(base.h)
    out = {"kind": "loop", "vars": list(sets.names), "n": int(base.n), "lambda0": np.asarray(base.lambda0).tolist(),
           "g": [poly_to_dict(p) for p in base.g], "g_tags": list(base.g_tags),
           "h": [poly_to_dict(p) for p in base.h], "h_tags": list(base.h_tags),
           "xplus": [poly_to_dict(p) for p in base.xplus], "valid_box": box,
           "build": {"eliminate": not kept_identity, "bounds_box": box,
                     "redundant": any(":bound" in t for t in base.g_tags),
                     "normalize": bool(polys) and all(p.nterms == 0 or p.max_abs_coef() == 1.0 for p in polys)}}
    if succ is not None:
        out.update(kind="successor", g_plus=[poly_to_dict(p) for p in succ.g_plus],
                   h_plus=[poly_to_dict(p) for p in succ.h_plus], next_subs=[poly_to_dict(p) for p in succ.next_subs])
    return out


def poly_from_dict(d: dict) -> Polynomial:
    """Inverse of :func:`poly_to_dict`.

    Raises
    ------
    InputError
        ``d`` is not ``{"nvars", "exponents", "coefficients"}`` with matching sizes.
    """
    try:
        n = int(d["nvars"])
        return Polynomial.from_terms(np.asarray(d["exponents"], dtype=np.int64).reshape(-1, n),
                                     np.asarray(d["coefficients"], dtype=float), nvars=n)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"result.json: expected a polynomial {{nvars, exponents, coefficients}} ({exc})") from None


def batch_to_dict(batch: PolyBatch) -> dict:
    """``{"nvars", "offsets", "monomials", "index", "coefficients"}``: polynomial ``k`` is the terms
    ``offsets[k]:offsets[k+1]``, term ``t`` the monomial ``monomials[index[t]]`` with ``coefficients[t]``."""
    table, index = batch.indexed()
    return {"nvars": batch.nvars, "offsets": batch.offsets.tolist(), "monomials": table.tolist(),
            "index": index.tolist(), "coefficients": batch.coefs.tolist()}


class _Serializer:
    """Walks construction trees of one program at one decision vector."""

    def __init__(self, program: SOSProgram, x: np.ndarray) -> None:
        self.program = program
        self.x = np.asarray(x, dtype=float)
        if self.x.shape != (program.ndec,):
            raise ValueError(f"decision vector of shape {self.x.shape} does not match the program ({program.ndec})")
        self.kind = np.full(program.ndec, "", dtype=object)
        self.var_name = np.full(program.ndec, "", dtype=object)
        for var in program.variables:
            self.kind[var.start: var.start + var.length] = var.kind
            self.var_name[var.start: var.start + var.length] = var.name
        self.blocks = {blk.id: blk for blk in program.blocks}

    def gram(self, block_id: int) -> np.ndarray:
        """The full symmetric Gram matrix of a block at ``x``."""
        return self.blocks[block_id].gram(self.x)

    def node(self, expr: Expr) -> dict:
        """One tree node (recursive; sums are flattened so deep accumulations stay shallow)."""
        if isinstance(expr, ConstExpr):
            return {"op": "const", "poly": poly_to_dict(expr.poly)}
        if isinstance(expr, LinearLeaf):
            idx = np.asarray(expr.index, dtype=np.int64)
            return {"op": "linear", "exponents": np.asarray(expr.basis).tolist(),
                    "scale": np.asarray(expr.scale, dtype=float).tolist(), "values": self.x[idx].tolist(),
                    "nonneg": [bool(k == "nonneg") for k in self.kind[idx]],
                    "vars": sorted({str(v) for v in self.var_name[idx]})}
        if isinstance(expr, GramLeaf):
            blk = self.blocks[expr.block]
            return {"op": "gram", "gram": {"block": blk.name, "basis": np.asarray(expr.basis).tolist(),
                                           "Q": self.gram(expr.block).tolist()}}
        if isinstance(expr, FixedGramLeaf):
            return {"op": "gram", "gram": {"block": f"fixed:{expr.name}", "basis": np.asarray(expr.basis).tolist(),
                                           "Q": np.asarray(expr.q, dtype=float).tolist()}}
        if isinstance(expr, GramTimesExpr):
            names = ([f"fixed:{nm}" for nm in expr.names] if expr.fixed is not None
                     else [self.blocks[b].name for b in expr.blocks])
            return {"op": "gram_times", "basis": np.asarray(expr.basis).tolist(), "blocks": names,
                    "Q": expr.grams(self.gram).tolist(), "polys": batch_to_dict(expr.polys),
                    "factors": None if expr.factors is None else [list(f) for f in expr.factors]}
        if isinstance(expr, ProductExpr):
            return {"op": "product", "factor": self.node(expr.factor), "term": self.node(expr.term)}
        if isinstance(expr, SumExpr):
            return {"op": "sum", "terms": [self.node(t) for t in _flatten_sum(expr)]}
        if isinstance(expr, ScaleExpr):
            return {"op": "scale", "factor": float(expr.factor), "term": self.node(expr.term)}
        if isinstance(expr, MulExpr):
            return {"op": "mul", "poly": poly_to_dict(expr.poly), "term": self.node(expr.term)}
        if isinstance(expr, ComposeExpr):
            return {"op": "compose", "subs": [poly_to_dict(s) for s in expr.subs], "term": self.node(expr.term)}
        if isinstance(expr, FunctionalExpr):  # scalar: sum_k weights[k] * coefficient of z^exps[k] in term
            return {"op": "functional", "exponents": np.asarray(expr.exps).tolist(),
                    "weights": np.asarray(expr.weights, dtype=float).tolist(), "term": self.node(expr.term)}
        # never fail the run over the certificate's export: ``nnsos check`` refuses this node instead
        return {"op": "unsupported", "type": type(expr).__name__}


def _flatten_sum(expr: SumExpr) -> list[Expr]:
    """Terms of nested sums in order, without recursion (``accumulate`` builds long left-leaning chains)."""
    out: list[Expr] = []
    stack: list[Expr] = [expr]
    while stack:
        e = stack.pop()
        if isinstance(e, SumExpr):
            stack.extend(reversed(e.terms))
        else:
            out.append(e)
    return out


def certificate_to_dict(program: SOSProgram, x: np.ndarray, loop: LoopSets | SuccessorSets | None = None) -> dict:
    """Every constraint of ``program`` with the decision values ``x`` substituted, as JSON-ready dicts.

    Parameters
    ----------
    program
        A built SOS program.
    x
        Its decision vector as returned by the solver (program order).
    loop
        The loop sets the program was built from (written as ``loop``, :func:`loop_to_dict`); ``None`` for a
        program in the state alone that uses no loop data (written as ``loop: None``).

    Returns
    -------
    dict
        ``{"format", "vars", "nvars", "constraints": [...], "loop"}``; see the module docstring for the node
        format.
        Non-finite numbers are left as floats (``write_json``'s sanitiser turns them into strings, which
        the re-check reads back as non-finite values and rejects).
    """
    ser = _Serializer(program, x)
    constraints = []
    for con in program.constraints:
        entry = {"name": con.name, "kind": con.kind, "expr": ser.node(con.expr.expr)}
        if con.block is not None:  # kind "sos"
            entry["remainder"] = {"block": con.block.name, "basis": np.asarray(con.block.basis).tolist(),
                                  "Q": ser.gram(con.block.id).tolist()}
        constraints.append(entry)
    return {"format": FORMAT, "vars": list(program.names), "nvars": int(program.nvars), "constraints": constraints,
            "loop": None if loop is None else loop_to_dict(loop)}
