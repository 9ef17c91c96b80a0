"""Theorem templates: a certificate whose identities lost a key term of the theorem, or its sign, is rejected.

Each forgery leaves the loop data (parts (a) and (b) of the binding) untouched; the value-preserving one (``-V(x+)``
replaced by its expanded polynomial) even keeps every identity proven, so only the template can reject it.
"""
from __future__ import annotations

import copy
import json
from typing import Callable

import numpy as np
import pytest

from nnsos.analysis.sequential_sdp import build_problem_a
from nnsos.check.binding import bind_certificate
from nnsos.check.identity import read_batch, read_gram
from nnsos.check.recheck import recheck
from nnsos.check.serialize import batch_to_dict, certificate_to_dict, poly_from_dict, poly_to_dict
from nnsos.check.theorems import linear_terms
from nnsos.examples import get_example
from nnsos.models.activations import Saturation
from nnsos.models.loop import NeuralLoop
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import run_method
from nnsos.report.writer import write_json
from nnsos.sos.certificate import check_certificate
from nnsos.sources import rebuild

CASES = {"msd": ("msd", "global"), "sat_local": ("sat_lqr", "local"), "sat_reduced": ("sat_lqr", "reduced"),
         "sat_sequential": ("sat_lqr", "sequential")}
TEMPLATE = "is not the theorem's condition"


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> dict[str, dict]:
    """The genuine result.json of each case (run, written and read back)."""
    out = {}
    for key, (example, method) in CASES.items():
        problem = get_example(example)
        result = run_method(problem, method)
        assert result.verdict in ("GAS", "LAS"), result.reason
        path = tmp_path_factory.mktemp(key) / "result.json"
        write_json(result, problem, path)
        out[key] = json.loads(path.read_text())
    return out


def _check(data: dict) -> dict:
    return recheck(data, rebuild=rebuild, samples=2000, starts=2)


def _holders(node: dict) -> list[tuple[dict | list, int | str, float]]:
    """``(parent, key, sign)`` of every term at a linear position of ``node`` (``parent[key]`` is the term)."""
    out: list[tuple[dict | list, int | str, float]] = []
    stack: list[tuple[dict | list, int | str, float]] = [([node], 0, 1.0)]
    while stack:
        parent, key, sign = stack.pop()
        nd = parent[key]  # type: ignore[index]
        if nd["op"] == "sum":
            stack += [(nd["terms"], i, sign) for i in range(len(nd["terms"]))]
        elif nd["op"] == "scale":
            stack.append((nd, "term", sign * float(nd["factor"])))
        else:
            out.append((parent, key, sign))
    return out


def _forged(data: dict, label: str, identity: str, pick: Callable[[dict, float], bool],
            change: Callable[[dict, int], dict]) -> dict:
    """A copy of ``data`` with the first term of ``certificate[label].identity`` that ``pick`` selects replaced."""
    bad = copy.deepcopy(data)
    cert = bad["certificate"][label]
    con = next(c for c in cert["constraints"] if c["name"] == identity)
    parent, key, _ = next(h for h in _holders(con["expr"]) if pick(h[0][h[1]], h[2]))  # type: ignore[index]
    parent[key] = change(parent[key], int(cert["nvars"]))  # type: ignore[index]
    return bad


def _zero(node: dict, nvars: int) -> dict:
    return {"op": "const", "poly": poly_to_dict(Polynomial.zero(nvars))}


def _flip(node: dict, nvars: int) -> dict:
    return {"op": "scale", "factor": -1.0, "term": node}


def _expanded(node: dict, nvars: int) -> dict:
    """A ``compose`` of one Gram leaf replaced by the polynomial it equals (same value, no successor map)."""
    basis, q = read_gram(node["term"]["gram"], nvars, "V")
    return {"op": "const", "poly": poly_to_dict(Polynomial.from_gram(basis, q).compose([poly_from_dict(s) for s in node["subs"]]))}


def _compose(nd: dict, sign: float) -> bool:
    return nd["op"] == "compose"


def _margin(nd: dict, sign: float) -> bool:
    return nd["op"] == "const" and sign < 0 and len(nd["poly"]["coefficients"]) > 0


def _gamma_minus_v(nd: dict, sign: float) -> bool:
    return nd["op"] == "const" and sign < 0 and len(nd["poly"]["coefficients"]) > 1


def _rejected_by_template(data: dict, label: str, what: str) -> dict:
    rep = _check(data)
    assert rep["verdict"] == "rejected"
    binding = rep["loop_binding"][label]["binding"]
    assert not binding["ok"] and TEMPLATE in binding["reason"] and what in binding["reason"], binding["reason"]
    assert TEMPLATE in rep["reason"]
    return rep


@pytest.mark.parametrize("key", list(CASES))
def test_genuine_confirmed(results, key):
    rep = _check(results[key])
    assert rep["verdict"] == "confirmed", rep["reason"]
    checked = {label: part["binding"]["templates"] for label, part in rep["loop_binding"].items()}
    assert all("decrease" in names for label, names in checked.items() if label != "sublevel")
    assert checked.get("sublevel", ["sublevel0"]) == ["sublevel0"]
    if key == "sat_sequential":
        assert checked["sequential"] == ["decrease", "invariance"]


DECREASE = {"msd": "decrease", "sat_local": "local_sdp", "sat_reduced": "local_sdp", "sat_sequential": "sequential"}


@pytest.mark.parametrize("key", list(CASES))
def test_dropped_successor_term_rejected(results, key):
    """``-V(x+)`` dropped from the decrease identity."""
    bad = _forged(results[key], DECREASE[key], "decrease", _compose, _zero)
    _rejected_by_template(bad, DECREASE[key], "expected one -V(x+) term")


@pytest.mark.parametrize("key", list(CASES))
def test_dropped_margin_rejected(results, key):
    """``-||x||^2`` dropped from the decrease identity."""
    bad = _forged(results[key], DECREASE[key], "decrease", _margin, _zero)
    _rejected_by_template(bad, DECREASE[key], "strict-decrease margin")


@pytest.mark.parametrize("key", ["msd", "sat_local"])
def test_flipped_successor_term_rejected(results, key):
    """``-V(x+)`` turned into ``+V(x+)``."""
    bad = _forged(results[key], DECREASE[key], "decrease", _compose, _flip)
    _rejected_by_template(bad, DECREASE[key], "compose with sign -1")


@pytest.mark.parametrize("key", ["msd", "sat_local", "sat_sequential"])
def test_successor_term_expanded_rejected(results, key):
    """``-V(x+)`` replaced by the polynomial it equals: every identity still proven and no compose node left for
    the binding's part (b) to check; only the template sees that the successor map is no longer the loop's."""
    bad = _forged(results[key], DECREASE[key], "decrease", _compose, _expanded)
    rep = _rejected_by_template(bad, DECREASE[key], "expected one -V(x+) term")
    assert rep["sound"] is True


def test_flipped_invariance_compose_rejected(results):
    """Algorithm 1's ``-sigma_q(x+)`` of ``q(x+) = alpha - sigma_q(x+)`` turned into ``+sigma_q(x+)``."""
    bad = _forged(results["sat_sequential"], "sequential", "invariance", _compose, _flip)
    _rejected_by_template(bad, "sequential", "-sigma_q(x+) term")


@pytest.mark.parametrize("key", ["sat_local", "sat_reduced"])
def test_dropped_sublevel_slack_rejected(results, key):
    """``-(gamma - V)`` dropped from the sublevel identity."""
    bad = _forged(results[key], "sublevel", "sublevel0", _gamma_minus_v, _zero)
    _rejected_by_template(bad, "sublevel", "gamma - V")


def test_sublevel_slack_sign_flipped_rejected(results):
    """``-(gamma - V)`` turned into ``+(gamma - V)``."""
    bad = _forged(results["sat_local"], "sublevel", "sublevel0", _gamma_minus_v, _flip)
    _rejected_by_template(bad, "sublevel", "gamma - V")


def test_linear_terms_signs():
    """Signs multiply through ``scale`` and pass through ``sum``; other nodes are terms, not walked."""
    zero = {"op": "const", "poly": poly_to_dict(Polynomial.zero(1))}
    mul = {"op": "mul", "poly": poly_to_dict(Polynomial.constant(1, 1.0)), "term": {"op": "scale", "factor": -5.0,
                                                                                   "term": zero}}
    tree = {"op": "sum", "terms": [zero, {"op": "scale", "factor": -2.0, "term": {"op": "sum", "terms": [
        {"op": "scale", "factor": 3.0, "term": mul}, zero]}}]}
    assert [(c, nd["op"]) for c, nd in linear_terms(tree)] == [(1.0, "const"), (-6.0, "mul"), (-2.0, "const")]


@pytest.mark.parametrize("key", ["msd", "sat_local"])
def test_dropped_margin_with_adjusted_remainder_rejected(results, key):
    """``-||x||^2`` dropped and ``||x||^2`` added to the remainder's Gram matrix: the identity is still proven (it
    now states only ``V(x) - V(x+) >= 0``, no strict decrease), so only the template rejects it."""
    bad = _forged(results[key], DECREASE[key], "decrease", _margin, _zero)
    cert = bad["certificate"][DECREASE[key]]
    rem = next(c for c in cert["constraints"] if c["name"] == "decrease")["remainder"]
    n = int(cert["loop"]["n"])
    for k, row in enumerate(rem["basis"]):
        if sum(row) == 1 and row.index(1) < n:
            rem["Q"][k][k] += 1.0
    rep = _rejected_by_template(bad, DECREASE[key], "strict-decrease margin")
    assert rep["sound"] is True


def _sequential_a_certificate() -> tuple[dict, NeuralLoop, Polynomial]:
    """Problem A of Algorithm 1 on a 1-state saturated loop with cuts on a box (so with ``in_box_x``)."""
    x, w = Polynomial.variables(2)
    loop = NeuralLoop(np.array([[-0.5]]), np.zeros((1, 1)), np.zeros(1), [Saturation(-1, 1)], [0.9 * x + 0.2 * w],
                      ["x"], ["sat"])
    sets = build_loop_sets(loop, bounds_box=(np.array([-2.0]), np.array([2.0])))
    sq = Polynomial.variables(sets.nz)[0] ** 2
    a = build_problem_a(sets, 1.0, sq)
    sol = a.program.solve("clarabel")
    assert sol.ok and check_certificate(a.program, sol.x).sound
    return json.loads(json.dumps(certificate_to_dict(a.program, sol.x, loop=sets))), loop, sq


def test_sequential_problem_a_with_box():
    """Problem A's shapes (``m_Q`` times the polynomial ``alpha - sigma_q``, ``c_k q``) and the box face."""
    cert, loop, sq = _sequential_a_certificate()
    rep = bind_certificate(cert, loop, region=[], claimed=[sq], label="sequential")
    assert rep["ok"], rep["reason"]
    assert rep["templates"] == ["decrease", "invariance", "in_box_x"]
    bad = copy.deepcopy(cert)  # the face (x + 2)(2 - x) widened to (x + 3)(3 - x): the constant 4 becomes 9
    con = next(c for c in bad["constraints"] if c["name"] == "in_box_x")
    face = next(nd for _, nd in linear_terms(con["expr"]) if nd["op"] == "const" and nd["poly"]["coefficients"])
    face["poly"] = poly_to_dict(poly_from_dict(face["poly"]) + 5.0)
    rep = bind_certificate(bad, loop, region=[], claimed=[sq], label="sequential")
    assert not rep["ok"] and "in_box_x" in rep["reason"] and "face" in rep["reason"]
    bad = copy.deepcopy(cert)  # alpha of q(x+) = alpha - sigma_q(x+) changed
    con = next(c for c in bad["constraints"] if c["name"] == "invariance")
    alpha = next(nd for s, nd in linear_terms(con["expr"]) if nd["op"] == "const" and s > 0)
    alpha["poly"]["coefficients"][0] *= 2.0
    rep = bind_certificate(bad, loop, region=[], claimed=[sq], label="sequential")
    assert not rep["ok"] and "alpha" in rep["reason"]


def test_bisection_sublevel_slack_dropped_rejected(tmp_path):
    """Variant "bisection": ``sigma_gamma (gamma - V)`` is a subtracted ``mul`` node; dropping it is rejected."""
    problem = get_example("sat_lqr")
    problem.settings.local.sublevel = "bisection"
    result = run_method(problem, "local")
    assert result.verdict == "LAS", result.reason
    data = write_json(result, problem, tmp_path / "result.json")
    assert _check(data)["verdict"] == "confirmed"
    bad = _forged(data, "sublevel", "sublevel0", lambda nd, s: nd["op"] == "mul" and s < 0
                  and str(nd["term"].get("gram", {}).get("block", "")).startswith("sigma_gamma"), _zero)
    _rejected_by_template(bad, "sublevel", "gamma - V")


def _free_sign(node: dict, nvars: int) -> dict:
    """An inequality's SOS multiplier ``mul(gram, g)`` with the Gram leaf replaced by a linear leaf of free sign
    spelling out the same polynomial (the identity's value is unchanged, so it stays proven). From a
    ``gram_times`` family the first member is taken out and forged that way."""
    if node["op"] == "gram_times":
        polys = read_batch(node["polys"], "polys")
        rest = polys.take(range(1, len(polys)))
        family = {**node, "blocks": node["blocks"][1:], "Q": node["Q"][1:], "polys": batch_to_dict(rest),
                  "factors": None if node["factors"] is None else node["factors"][1:]}
        first = {"op": "mul", "poly": poly_to_dict(polys[0]),
                 "term": {"op": "gram", "gram": {"block": node["blocks"][0], "basis": node["basis"], "Q": node["Q"][0]}}}
        return {"op": "sum", "terms": [family, _free_sign(first, nvars)]}
    basis, q = read_gram(node["term"]["gram"], nvars, "sigma")
    p = Polynomial.from_gram(basis, q)
    leaf = {"op": "linear", "exponents": p.exps.tolist(), "scale": [1.0] * p.nterms, "values": p.coefs.tolist(),
            "nonneg": [False] * p.nterms, "vars": ["forged"]}
    return {**node, "term": leaf}


def _sos_times_inequality(nd: dict, sign: float) -> bool:
    return sign < 0 and (nd["op"] == "mul" and nd["term"].get("op") == "gram" or nd["op"] == "gram_times")


@pytest.mark.parametrize("key,label", [("msd", "decrease"), ("sat_local", "local_sdp")])
def test_multiplier_of_free_sign_rejected(results, key, label):
    """sigma_i g_i with sigma_i of free sign is no longer non-negative on the set: the template rejects it though
    every identity is still proven."""
    bad = _forged(results[key], label, "decrease", _sos_times_inequality, _free_sign)
    rep = _rejected_by_template(bad, label, "a multiplier of free sign")
    assert rep["sound"], rep["reason"]
