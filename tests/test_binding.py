"""Certificates bound to their loop: a certificate moved to another loop, or with a constraint changed, is rejected."""
from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import scipy.linalg as la
from tamper import bump_multiplied

from nnsos.analysis.local_two_step import LocalOptions, build_local_sdp
from nnsos.analysis.sequential_sdp import FixedMultipliers, Previous, build_problem_a, build_problem_b
from nnsos.check.binding import bind_certificate
from nnsos.check.graph import sample_graph
from nnsos.check.identity import check_identity
from nnsos.check.serialize import certificate_to_dict
from nnsos.models.activations import Saturation
from nnsos.models.loop import NeuralLoop
from nnsos.models.semialgebraic import build_loop_sets, with_successor
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.certificate import check_certificate, proven_point

A = np.array([[1.0, 0.1], [0.0, 1.05]])
B = np.array([[0.0], [0.1]])
BOX = (-2.0 * np.ones(2), 2.0 * np.ones(2))


def sat_loop(scale: float = 1.0) -> NeuralLoop:
    """The paper's saturated plant ``x+ = A x + B sat(K x)`` with its LQR gain times ``scale``."""
    p = la.solve_discrete_are(A, B, 5 * np.eye(2), np.eye(1))
    k = -np.linalg.solve(np.eye(1) + B.T @ p @ B, B.T @ p @ A) * scale
    x1, x2, w = Polynomial.variables(3)
    return NeuralLoop(k, np.zeros((1, 1)), np.zeros(1), [Saturation(-1, 1)], [x1 + 0.1 * x2, 1.05 * x2 + 0.1 * w],
                      ["x1", "x2"], ["sat_u"], name="sat_lqr")


def region() -> list[Polynomial]:
    x1, x2 = Polynomial.variables(2)
    return [1.0 - x1 * x1 / 4.0 - x2 * x2]


@pytest.fixture(scope="module", params=[False, True], ids=["local", "reduced"])
def local_cert(request) -> dict:
    """Step 1 of the two-step method on the saturated loop, serialised with its loop (JSON round trip)."""
    sets = build_loop_sets(sat_loop())
    prog, _ = build_local_sdp(sets, LocalOptions(q=region()), reduced=request.param)
    sol = prog.solve("clarabel")
    assert sol.ok
    return json.loads(json.dumps(certificate_to_dict(prog, sol.x, loop=with_successor(sets) if request.param else sets)))


def _bind(cert: dict, loop: NeuralLoop) -> dict:
    return bind_certificate(cert, loop, region=region(), claimed=[])


def test_genuine_certificate_is_bound(local_cert):
    rep = _bind(local_cert, sat_loop())
    assert rep["ok"], rep["reason"]
    assert rep["loop_max_difference"] == 0.0 and rep["compose_nodes"] == 1 and rep["mul_nodes"] >= 4
    graph = sample_graph(local_cert, sat_loop(), 10_000, seed=3, box=BOX)
    assert graph["ok"] and graph["n_samples"] == 10_000
    assert graph["worst"]["g"]["excess"] < 1.0 and graph["worst"]["xplus"]["excess"] < 1.0


def test_transplanted_certificate_rejected(local_cert):
    other = sat_loop(1.2)  # same plant, another gain
    rep = _bind(local_cert, other)
    assert not rep["ok"] and "differs from the loop's" in rep["reason"] and rep["loop_max_difference"] > 0.1
    graph = sample_graph(local_cert, other, 10_000, seed=3, box=BOX)
    assert not graph["ok"] and "true loop samples violate the certificate's g[" in graph["reason"]


def test_missing_loop_rejected(local_cert):
    cert = {k: v for k, v in local_cert.items() if k != "loop"}
    for rep in (_bind(cert, sat_loop()), sample_graph(cert, sat_loop())):
        assert not rep["ok"] and rep["reason"] == "certificate does not state its loop"


def _changed_g(cert: dict, in_entry: bool, in_tree: bool, delta: float = 0.05) -> dict:
    """One coefficient of g[2] (the graph inequality with the gain) changed in the loop entry and/or the tree."""
    bad = copy.deepcopy(cert)
    g2 = bad["loop"]["g"][2]
    old = copy.deepcopy(g2)
    if in_entry:
        g2["coefficients"][0] += delta
    if in_tree:  # g embedded in xi (reduced) matches too
        assert sum(bump_multiplied(con["expr"], old, delta) for con in bad["constraints"]) > 0
    return bad


@pytest.mark.parametrize("in_entry,in_tree,why", [(True, True, "g[2] differs from the loop's"),
                                                  (True, False, "g[2] differs from the loop's"),
                                                  (False, True, "node decrease")])
def test_changed_constraint_rejected(local_cert, in_entry, in_tree, why):
    rep = _bind(_changed_g(local_cert, in_entry, in_tree), sat_loop())
    assert not rep["ok"] and why in rep["reason"], rep["reason"]


def test_altered_successor_map_rejected(local_cert):
    bad = copy.deepcopy(local_cert)
    bad["loop"]["xplus"][1]["coefficients"][0] *= 1.01
    rep = _bind(bad, sat_loop())
    assert not rep["ok"] and "xplus[1] differs" in rep["reason"]
    graph = sample_graph(bad, sat_loop(), 10_000, seed=4, box=BOX)
    assert not graph["ok"] and "xplus" in graph["reason"] and graph["worst"]["xplus"]["violations"] > 1000


def test_compose_with_another_map_rejected(local_cert):
    bad = copy.deepcopy(local_cert)

    def compose(node):
        if node["op"] == "compose":
            return node
        for child in node.get("terms", []) + ([node["term"]] if "term" in node else []):
            found = compose(child)
            if found:
                return found
        return None

    node = next(n for n in (compose(c["expr"]) for c in bad["constraints"]) if n)
    node["subs"][0]["coefficients"][0] += 0.1
    rep = _bind(bad, sat_loop())
    assert not rep["ok"] and "compose node" in rep["reason"] and "successor map" in rep["reason"]


def test_region_polynomial_must_be_stated(local_cert):
    x1, x2 = Polynomial.variables(2)
    rep = bind_certificate(local_cert, sat_loop(), region=[4.0 - x1 * x1 - x2 * x2], claimed=[])
    assert not rep["ok"] and "mul node" in rep["reason"]


def test_sequential_problem_b_fixed_multipliers():
    """Problem B multiplies its region by A's multipliers frozen with their trees: bound only when the tree proves
    them non-negative (Gram leaves PSD, products of loop inequalities), and the identity check re-proves the
    frozen Gram matrices PSD."""
    x, w = Polynomial.variables(2)
    loop = NeuralLoop(np.array([[1.0]]), np.zeros((1, 1)), np.zeros(1), [Saturation(-1, 1)], [1.5 * x - w], ["x"], ["sat"])
    sets = build_loop_sets(loop)
    z = Polynomial.variables(sets.nz)
    sq = z[0] * z[0]
    a = build_problem_a(sets, 1.0, sq)
    sol_a = a.program.solve("clarabel")
    assert sol_a.ok and check_certificate(a.program, sol_a.x).sound
    point = proven_point(a.program, sol_a.x)
    freeze = lambda m: m.freeze(point, lambda k: a.program.blocks[k].gram(point))  # noqa: E731
    fixed = FixedMultipliers(freeze(a.m_V), freeze(a.m_Q))
    b = build_problem_b(sets, 1.0, fixed, Previous(sq, 1.0))
    sol_b = b.program.solve("clarabel")
    assert sol_b.ok and check_certificate(b.program, sol_b.x).sound
    sq_b = sol_b.value(b.sigma_q)  # B's region: its q = alpha - sigma_q^B multiplies the frozen multipliers
    for sdp, sol, claimed in ((a, sol_a, sq), (b, sol_b, sq_b)):
        cert = json.loads(json.dumps(certificate_to_dict(sdp.program, sol.x, loop=sets)))
        rep = bind_certificate(cert, loop, region=[], claimed=[claimed], label="sequential")
        assert rep["ok"], rep["reason"]
    products = [n for c in cert["constraints"] for n in _nodes(c["expr"]) if n["op"] == "product"]
    assert products  # m_V q and m_Q q
    # a frozen multiplier whose tree uses a polynomial that is not a loop inequality is no loop data
    bad = copy.deepcopy(cert)
    factor = next(n for n in _nodes(bad["constraints"][0]["expr"]) if n["op"] == "product")["factor"]
    family = next(n for n in _nodes(factor) if n["op"] == "gram_times")  # the tau_i g_i of m_V
    family["polys"]["coefficients"][0] *= -1.0
    rep = bind_certificate(bad, loop, region=[], claimed=[sq_b], label="sequential")
    assert not rep["ok"] and "fixed factor" in rep["reason"]
    # a frozen Gram matrix that is not PSD makes the identity unsound in nnsos check
    bad = copy.deepcopy(cert)
    factor = next(n for n in _nodes(bad["constraints"][1]["expr"]) if n["op"] == "product")["factor"]
    gram = next(n for n in _nodes(factor) if n["op"] == "gram")["gram"]
    gram["Q"][0][0] = -1.0
    assert not check_identity(bad["constraints"][1], int(bad["nvars"]), "sequential")["sound"]


def _nodes(node: dict) -> list[dict]:
    """Every node of a serialized tree, factors included."""
    out, stack = [], [node]
    while stack:
        nd = stack.pop()
        out.append(nd)
        stack.extend(nd.get("terms", []) + [nd[k] for k in ("term", "factor") if isinstance(nd.get(k), dict)])
    return out


def test_level_minus_claimed_polynomial_compared_before_cancellation():
    """``alpha - sigma_q`` spelled from a certificate matches the claimed ``sigma_q`` up to the rounding of its own
    coefficients: the cross term ``76.27 z0 z1`` may differ in its last bits (1.4e-14, the rounding of 76 in
    double precision), which the comparison after cancelling (``p + sigma_q`` against a constant, whose only
    magnitudes are that 1.4e-14 and the level) wrongly refused; a difference above rounding is still refused."""
    from nnsos.check.allowed import Allowed

    z0, z1 = Polynomial.variables(2)
    sigma = 99.5101 * z0 * z0 + 76.2656 * z0 * z1 + 72.9239 * z1 * z1
    allowed = Allowed(None, 2, [], [sigma], 2)
    for delta, ok in ((1.42e-14, True), (1e-9, False)):
        spelled = 6.1 - sigma - delta * z0 * z1
        assert (allowed.why_not(spelled) == "") is ok, delta
    assert allowed.why_not(6.1 - 1.01 * sigma) != ""  # another polynomial than c - sigma_q
