"""Multiplier families as one batch: :class:`PolyBatch` arithmetic against plain polynomials, the batched build
against one block per multiplier, and the checks of a ``gram_times`` node (binding, PSD, schema of the file)."""
from __future__ import annotations

import copy
import json
from importlib import resources

import numpy as np
import pytest
from jsonschema import Draft202012Validator

import nnsos.poly.batch as batch_module
from nnsos.analysis.multipliers import sos_times, sos_times_all
from nnsos.check.binding import bind_certificate
from nnsos.check.identity import read_batch, read_gram
from nnsos.check.serialize import batch_to_dict
from nnsos.examples import get_example
from nnsos.poly.batch import PolyBatch
from nnsos.poly.polynomial import Polynomial, monomial_values
from nnsos.problem import run_method
from nnsos.report.writer import write_json
from nnsos.sos.program import SOSProgram

N = 5
EPS = float(np.finfo(float).eps)


def _random_polys(rng: np.random.Generator, count: int, nvars: int = N) -> list[Polynomial]:
    out = []
    for _ in range(count):
        k = int(rng.integers(1, 8))
        out.append(Polynomial.from_terms(rng.integers(0, 3, size=(k, nvars)), rng.normal(size=k), nvars=nvars))
    return out


def _product(polys: list[Polynomial], factors: tuple[int, ...]) -> Polynomial:
    out = Polynomial.constant(polys[0].nvars, 1.0)
    for i in factors:
        out = out * polys[i]
    return out


@pytest.mark.parametrize("chunk", [1 << 23, 40, 7])
def test_products_equal_polynomial_products(monkeypatch, chunk):
    """Vectorised products of 1 to 3 factors, in chunks down to one list at a time, equal the plain products."""
    monkeypatch.setattr(batch_module, "CHUNK_ENTRIES", chunk)
    rng = np.random.default_rng(1)
    polys = _random_polys(rng, 9)
    factors = [(1,), (2, 3), (0, 0), (4, 5, 6), (6,), (8, 1), (3, 3, 3)] * 4
    got = PolyBatch.of(polys, N).products(factors)
    assert len(got) == len(factors)
    for k, f in enumerate(factors):
        want = _product(polys, f)
        assert np.array_equal(got[k].exps, want.exps)
        np.testing.assert_allclose(got[k].coefs, want.coefs, rtol=1e-13, atol=0)


@pytest.mark.parametrize("side", [1, 2, 3])
def test_gram_times_equals_sum_of_multiplier_products(side):
    rng = np.random.default_rng(side)
    polys = _random_polys(rng, 6)
    basis = np.unique(rng.integers(0, 2, size=(side + 3, N)), axis=0)[:side]
    q = rng.normal(size=(6, side, side))
    q = q + q.transpose(0, 2, 1)
    want = Polynomial.zero(N)
    for k, p in enumerate(polys):
        pair = (basis[:, None, :] + basis[None, :, :]).reshape(side * side, N)
        want = want + Polynomial.from_terms(pair, q[k].ravel(), nvars=N) * p
    got = PolyBatch.of(polys, N).gram_times(basis, q)
    assert np.array_equal(got.exps, want.exps)
    np.testing.assert_allclose(got.coefs, want.coefs, rtol=1e-12, atol=1e-14)


def test_agree_is_the_rounding_rule():
    """Equal batches agree (fast path: same monomials); a change far above rounding is found in exactly the
    changed polynomial, also when the monomials differ (merged path)."""
    rng = np.random.default_rng(3)
    polys = _random_polys(rng, 8)
    a = PolyBatch.of(polys, N)
    rel, absolute = 64 * EPS, 8 * EPS
    assert a.agree(PolyBatch.of(polys, N), rel, absolute).all()
    tiny = [p * (1 + 4 * EPS) for p in polys]  # within the relative bound
    assert a.agree(PolyBatch.of(tiny, N), rel, absolute).all()
    changed = list(polys)
    changed[5] = changed[5] + Polynomial.variable(N, 0) ** 5 * 1e-9  # a new monomial
    changed[2] = changed[2] * (1 + 1e-9)  # same monomials, coefficients off
    assert a.agree(PolyBatch.of(changed, N), rel, absolute).tolist() == [True] * 2 + [False] + [True] * 2 + [False] + [True] * 2


def test_values_and_sparse_monomial_values():
    rng = np.random.default_rng(4)
    polys = _random_polys(rng, 7, nvars=12)
    pts = rng.normal(size=(50, 12))
    got = PolyBatch.of(polys, 12).values(pts)
    want = np.stack([p(pts) for p in polys], axis=1)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    exps = rng.integers(0, 4, size=(30, 12)) * (rng.random((30, 12)) < 0.2)
    naive = np.array([[np.prod(pt ** e) for e in exps] for pt in pts])
    np.testing.assert_allclose(monomial_values(exps, pts), naive, rtol=1e-13, atol=0)


def test_stored_batch_is_normalised_on_reading():
    """A stored batch with unsorted, repeated and cancelling terms reads back as the normalised polynomials."""
    polys = _random_polys(np.random.default_rng(5), 4)
    d = batch_to_dict(PolyBatch.of(polys, N))
    back = read_batch(d, "test")
    assert all(back[k] == polys[k] for k in range(4))
    messy = {"nvars": N, "offsets": [0, 3, 3, 5], "monomials": [[0, 0, 0, 0, 1], [1, 0, 0, 0, 0], [1, 0, 0, 0, 0]],
             "index": [2, 0, 1, 1, 2], "coefficients": [1.0, 2.0, 3.0, 1.5, -1.5]}
    got = read_batch(messy, "test")
    x0, x4 = Polynomial.variable(N, 0), Polynomial.variable(N, 4)
    assert got[0] == x4 * 2.0 + x0 * 4.0 and got[1] == Polynomial.zero(N) and got[2] == Polynomial.zero(N)


def test_batched_build_equals_one_block_per_multiplier():
    """``sos_times_all`` builds the same affine polynomial as ``sos_times`` one multiplier at a time (same
    blocks, same offsets), and groups the multipliers by their planned basis."""
    rng = np.random.default_rng(6)
    gs = [p for p in _random_polys(rng, 10) if p.degree <= 3]
    one, many = SOSProgram(N), SOSProgram(N)
    singles = [sos_times(one, g, 4, name=f"s{i}") for i, g in enumerate(gs)]
    batched = sos_times_all(many, gs, 4, [f"s{i}" for i in range(len(gs))])
    assert sorted(b.size for b in one.blocks) == sorted(b.size for b in many.blocks) and one.ndec == many.ndec
    x = rng.normal(size=one.ndec)
    by_name = {b.name: b for b in many.blocks}
    y = np.zeros(many.ndec)  # the same Gram matrices, at the batched program's offsets
    for b in one.blocks:
        y[by_name[b.name].offset: by_name[b.name].offset + b.nsvec] = x[b.offset: b.offset + b.nsvec]
    want = Polynomial.sum_all([t.value(x) for t in singles if t is not None], N)
    got = Polynomial.sum_all([t.value(y) for t in batched], N)
    assert np.array_equal(got.exps, want.exps)
    np.testing.assert_allclose(got.coefs, want.coefs, rtol=1e-12, atol=1e-13)
    evaluated = Polynomial.sum_all([t.expr.evaluate(y, lambda i: many.blocks[i].gram(y)) for t in batched], N)
    np.testing.assert_allclose(evaluated.coefs, got.coefs, rtol=1e-12, atol=1e-13)


def test_batched_free_multipliers_equal_one_product_per_equality():
    """``free_times_all`` builds, for each equality, the free polynomial times it that ``free_poly(...) * h`` does:
    the same coefficient map (the variables of each member contiguous, in the members' order within a group)
    and the same ``p_k * h_k`` nodes, which the checks evaluate to the built polynomial; members whose basis
    is empty (``min_degree`` above what the degree budget leaves) are dropped."""
    from nnsos.analysis.multipliers import free_times_all
    from nnsos.poly.affine import MulExpr
    from nnsos.poly.basis import monomials

    rng = np.random.default_rng(8)
    hs = [p for p in _random_polys(rng, 8) if p.degree <= 3]
    targets = [4 if k % 2 else 3 for k in range(len(hs))]
    prog = SOSProgram(N)
    terms = free_times_all(prog, hs, targets, [f"p{k}" for k in range(len(hs))], min_degree=1)
    x = rng.normal(size=prog.ndec)
    got = Polynomial.sum_all([t.value(x) for t in terms], N)
    want, seen = Polynomial.zero(N), 0
    for term in terms:
        for node in term.expr.terms:
            assert isinstance(node, MulExpr)
            k = next(i for i, h in enumerate(hs) if h is node.poly)
            low, top = max(0, 1 - hs[k].min_degree), targets[k] - hs[k].degree
            assert np.array_equal(node.term.basis, monomials(N, top, low))  # the planned basis
            want = want + Polynomial.from_terms(node.term.basis, x[node.term.index], nvars=N) * hs[k]
            seen += 1
    assert seen == sum(1 for h, t in zip(hs, targets) if t - h.degree >= max(0, 1 - h.min_degree))
    assert np.array_equal(got.exps, want.exps)
    np.testing.assert_allclose(got.coefs, want.coefs, rtol=1e-12, atol=1e-13)
    evaluated = Polynomial.sum_all([t.expr.evaluate(x, lambda i: None) for t in terms], N)
    np.testing.assert_allclose(evaluated.coefs, got.coefs, rtol=1e-12, atol=1e-13)


@pytest.fixture(scope="module")
def msd_global():
    problem = get_example("msd")
    result = run_method(problem, "global")
    assert result.verdict == "GAS", result.reason
    return problem, result


def _family(cert: dict) -> dict:
    con = next(c for c in cert["constraints"] if c["name"] == "decrease")
    stack = [con["expr"]]
    while stack:
        nd = stack.pop()
        if nd["op"] == "gram_times" and nd["factors"] is not None:
            return nd
        stack += nd.get("terms", []) + ([nd["term"]] if "term" in nd else [])
    raise AssertionError("no gram_times family with factor hints")


def test_global_certificate_is_one_family_and_valid(msd_global, tmp_path):
    problem, result = msd_global
    data = write_json(result, problem, tmp_path / "result.json")
    fam = _family(data["certificate"]["decrease"])
    assert len(fam["blocks"]) == len(fam["Q"]) == len(fam["factors"]) >= 10
    schema = json.loads(resources.files("nnsos.report").joinpath("result.schema.json").read_text(encoding="utf-8"))
    Draft202012Validator(schema).validate(data)


def _bind(problem, data: dict) -> dict:
    return bind_certificate(data["certificate"]["decrease"], problem.loop, label="decrease")


def test_binding_checks_every_member(msd_global, tmp_path):
    """The binding accepts the genuine family, accepts a genuine polynomial whose hint is wrong (the hint only
    selects), and rejects a member polynomial that is not a product of loop inequalities (sign flipped)."""
    problem, result = msd_global
    data = write_json(result, problem, tmp_path / "result.json")
    assert _bind(problem, data)["ok"]
    wrong_hint = copy.deepcopy(data)
    fam = _family(wrong_hint["certificate"]["decrease"])
    k = next(i for i, f in enumerate(fam["factors"]) if len(f) == 1)
    fam["factors"][k] = [(fam["factors"][k][0] + 1) % 3]
    assert _bind(problem, wrong_hint)["ok"]
    flipped = copy.deepcopy(data)
    fam = _family(flipped["certificate"]["decrease"])
    lo, hi = fam["polys"]["offsets"][k], fam["polys"]["offsets"][k + 1]
    fam["polys"]["coefficients"][lo:hi] = [-c for c in fam["polys"]["coefficients"][lo:hi]]
    rep = _bind(problem, flipped)
    assert not rep["ok"] and "gram_times node" in rep["reason"] and f"its polynomial {k} is not a loop" in rep["reason"]


def test_level_polynomial_hidden_in_a_family_rejected(msd_global, tmp_path):
    """``c - V`` is allowed as a term of its own (where the templates and ``nnsos check`` read the level c off),
    never as a member of a family: there it would hide a level."""
    problem, result = msd_global
    data = write_json(result, problem, tmp_path / "result.json")
    cert = data["certificate"]["decrease"]
    stack, leaf = [cert["constraints"][0]["expr"]], None
    while stack and leaf is None:
        nd = stack.pop()
        leaf = nd["gram"] if nd["op"] == "gram" and nd["gram"]["block"] == "P" else None
        stack += nd.get("terms", []) + ([nd["term"]] if "term" in nd else [])
    v = Polynomial.from_gram(*read_gram(leaf, cert["nvars"], "P"))
    genuine = bind_certificate(cert, problem.loop, region=[], claimed=[v], label="decrease")
    assert genuine["ok"], genuine["reason"]
    fam = _family(cert)
    polys = read_batch(fam["polys"], "polys")
    members = [polys[k] for k in range(len(polys))]
    members[0] = Polynomial.constant(cert["nvars"], 1.0) - v
    fam["polys"] = batch_to_dict(PolyBatch.of(members, cert["nvars"]))
    rep = bind_certificate(cert, problem.loop, region=[], claimed=[v], label="decrease")
    assert not rep["ok"] and "its polynomial 0 is not a loop constraint or a product of them" in rep["reason"]
