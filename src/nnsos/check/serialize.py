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
``sum``        ``{"terms": [...]}`` (nested sums are flattened)
``scale``      ``{"factor": f, "term": T}``: ``f * T``
``mul``        ``{"poly": P, "term": T}``: ``T * P``
``compose``    ``{"subs": [P_0, ...], "term": T}``: ``T(P_0, P_1, ...)``
``functional`` ``{"exponents", "weights", "term": T}``: the constant ``sum_k weights[k] * [z^exponents[k]] T``
=============  ================================================================================================

A node type this module does not know is written as ``{"op": "unsupported", "type": name}`` (the run is
never failed over its export; ``nnsos check`` refuses such a certificate as bad input).

A polynomial ``P`` is ``{"nvars", "exponents", "coefficients"}``. A constraint is ``{"name", "kind", "expr"}``
with ``kind`` ``"sos"`` (``expr = nu^T Q nu`` for the remainder ``{"basis", "Q"}`` stored under
``"remainder"``), ``"zero"`` (``expr = 0``) or ``"nonneg"`` (the scalar ``expr >= 0``).
"""
from __future__ import annotations

import numpy as np

from nnsos.poly.affine import ComposeExpr, ConstExpr, Expr, GramLeaf, LinearLeaf, MulExpr, ScaleExpr, SumExpr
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
        if isinstance(expr, SumExpr):
            return {"op": "sum", "terms": [self.node(t) for t in _flatten_sum(expr)]}
        if isinstance(expr, ScaleExpr):
            return {"op": "scale", "factor": float(expr.factor), "term": self.node(expr.term)}
        if isinstance(expr, MulExpr):
            return {"op": "mul", "poly": poly_to_dict(expr.poly), "term": self.node(expr.term)}
        if isinstance(expr, ComposeExpr):
            return {"op": "compose", "subs": [poly_to_dict(s) for s in expr.subs], "term": self.node(expr.term)}
        if type(expr).__name__ == "FunctionalExpr":  # scalar: sum_k weights[k] * coefficient of z^exps[k] in term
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


def certificate_to_dict(program: SOSProgram, x: np.ndarray) -> dict:
    """Every constraint of ``program`` with the decision values ``x`` substituted, as JSON-ready dicts.

    Parameters
    ----------
    program
        A built SOS program.
    x
        Its decision vector as returned by the solver (program order).

    Returns
    -------
    dict
        ``{"format", "vars", "nvars", "constraints": [...]}``; see the module docstring for the node format.
        Non-finite numbers are left as floats (``write_json``'s sanitiser turns them into strings, which
        the re-check reads back as non-finite values and rejects).
    """
    ser = _Serializer(program, x)
    constraints = []
    for con in program.constraints:
        entry = {"name": con.name, "kind": con.kind, "expr": ser.node(con.expr.expr)}
        if con.kind == "sos":
            entry["remainder"] = {"block": con.block.name, "basis": np.asarray(con.block.basis).tolist(),
                                  "Q": ser.gram(con.block.id).tolist()}
        constraints.append(entry)
    return {"format": FORMAT, "vars": list(program.names), "nvars": int(program.nvars), "constraints": constraints}
