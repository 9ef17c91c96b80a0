"""Local analyses (issue: two-step, reduced, sequential) against known answers."""
from __future__ import annotations

import numpy as np
import pytest

from nnsos.analysis.options import SequentialOptions
from nnsos.analysis.reduced import sg_terms
from nnsos.check.simulation import converged
from nnsos.examples import get_example
from nnsos.models.activations import ReLU, SoftplusApprox
from nnsos.models.loop import NeuralLoop
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import run_method

LOCAL_METHODS = ("local", "reduced", "sequential")


def paper_reduced_example() -> NeuralLoop:
    """u = [lambda_sp(x2), ReLU(x1 - 1)] on a linear plant whose origin is an equilibrium."""
    c_sp = float(np.log(2) ** 2)
    x1, x2, w1, w2 = Polynomial.variables(4)
    u10 = float(np.sqrt(c_sp))
    f = [0.5 * x1 + 0.1 * (w1 - u10), 0.5 * x2 + 0.1 * w2]
    return NeuralLoop(np.array([[0.0, 1.0], [1.0, 0.0]]), np.zeros((2, 2)), np.array([0.0, -1.0]),
                      [SoftplusApprox(c_sp), ReLU()], f, ["x1", "x2"], ["u1", "u2"])


def test_paper_reduced_example_terms():
    sets = build_loop_sets(paper_reduced_example(), redundant=False)
    # g = [u1, u1 - x2, u2, u2 - x1 + 1] (1-based as in the paper): I0 = {3}
    assert [i + 1 for i in sets.I0()] == [3]
    terms = sg_terms(sets.g, sets.h, sets.I0(), degree=2)
    assert sorted(t.label() for t in terms) == ["g1*g3", "g2*g3", "g3"]
    assert all(t.family == 1 for t in terms)


@pytest.mark.parametrize("method", ["reduced", "sequential"])
def test_counterexample_never_certified(method):
    r = run_method(get_example("counterexample"), method)
    assert r.verdict == "not_certified", r.reason


def _inside(result, sets, x):
    return sets.evaluator(result.region, result.region_vars)(x) <= result.region_level


@pytest.fixture(scope="module")
def sat_results():
    prob = get_example("sat_lqr")
    return prob, {m: run_method(prob, m) for m in LOCAL_METHODS}


def test_sat_lqr_certified_regions_inside_true_roa(sat_results):
    prob, results = sat_results
    sets = build_loop_sets(prob.loop)
    rng = np.random.default_rng(7)
    pts = rng.uniform(prob.box[0], prob.box[1], size=(200_000, 2))
    for method, r in results.items():
        assert r.verdict == "LAS", (method, r.reason)
        inside = pts[_inside(r, sets, pts)][:10_000]
        assert inside.shape[0] >= 10_000
        assert np.all(converged(prob.loop, inside)), method


def test_sat_lqr_sequential_at_least_two_step(sat_results):
    prob, results = sat_results
    sets = build_loop_sets(prob.loop)
    pts = np.random.default_rng(3).uniform(prob.box[0], prob.box[1], size=(100_000, 2))
    area = {m: _inside(r, sets, pts).mean() for m, r in results.items()}
    assert area["sequential"] >= area["local"]
    assert results["sequential"].extra["sequential"]["regions_shrunk_points"] == 0


def test_sat1d_regions_inside_exact_roa():
    prob = get_example("sat1d")
    sets = build_loop_sets(prob.loop)
    xs = np.linspace(-3, 3, 60001)[:, None]
    widths = {}
    for method in ("local", "sequential"):
        r = run_method(prob, method)
        assert r.verdict == "LAS", (method, r.reason)
        ins = xs[_inside(r, sets, xs)]
        assert ins.min() > -2.0 and ins.max() < 2.0  # exact region of attraction (-2, 2)
        widths[method] = ins.max() - ins.min()
    assert widths["sequential"] >= widths["local"]
    assert widths["sequential"] > 3.9  # Algorithm 1 reaches almost all of (-2, 2)


def test_sequential_records_iterations():
    r = run_method(get_example("sat1d"), "sequential")
    its = r.extra["sequential"]["iterations"]
    done = [rec for rec in its if rec["alpha_B"] is not None]
    assert done and all(rec["alpha_B"] >= rec["alpha_A"] * (1 - 1e-12) for rec in done)
    alphas = [rec["alpha_B"] for rec in done]
    assert alphas == sorted(alphas)
    # sat1d converges when A can no longer raise the level: that iteration runs no B and keeps alpha^B
    assert "B skipped" in its[-1]["note"] and its[-1]["alpha_A"] == alphas[-1] == r.region_level


def test_parallel_line_search_gives_sequential_result():
    prob = get_example("sat1d")
    runs = {}
    for workers in (1, 2):
        prob.settings.sequential = SequentialOptions(workers=workers)
        r = run_method(prob, "sequential")
        runs[workers] = [(it["alpha_A"], it["alpha_B"]) for it in r.extra["sequential"]["iterations"]]
    assert runs[1] == runs[2]


def test_problem_file_sequential_settings():
    from nnsos.errors import InputError
    from nnsos.io.problem_file import problem_from_dict

    base = {"name": "s", "states": ["x"], "plant": {"dynamics": ["1.5*x - 0.5*u"], "input_saturation": [-1, 1]},
            "controller": {"layers": [{"W": [[1.0]], "b": [0.0], "activation": "identity"}]},
            "analysis": {"method": "sequential", "box": [[-3, 3]], "sequential": {"max_iter": 3, "alpha0": 0.05}}}
    prob = problem_from_dict(base)
    seq = prob.settings.sequential
    assert seq.model_fields_set == {"max_iter", "alpha0"} and (seq.max_iter, seq.alpha0) == (3, 0.05)
    base["analysis"]["sequential"] = {"max_iter": -1}
    with pytest.raises(InputError, match=r"analysis\.sequential\.max_iter"):
        problem_from_dict(base)


@pytest.mark.parametrize("method", ["global", "local", "sequential"])
def test_domain_bounded_enclosure_is_never_certified(method):
    """An enclosure valid only for |v| <= B cannot back a certificate (nothing proves the region stays inside)."""
    from nnsos.models.enclosures import TanhEnclosure
    from nnsos.problem import Problem

    x, w = Polynomial.variables(2)
    loop = NeuralLoop(np.array([[1.0]]), np.zeros((1, 1)), np.zeros(1), [TanhEnclosure(domain_bound=2.0)],
                      [0.5 * x - 0.1 * w], ["x"])
    (xx,) = Polynomial.variables(1)
    res = run_method(Problem("bounded", loop, method, [1.0 - xx * xx], (np.array([-1.0]), np.array([1.0]))), method)
    assert res.verdict == "not_certified" and "domain_bound" in res.reason


def test_bisection_finds_the_threshold_and_stops_on_request():
    from nnsos.analysis.line_search import bisection

    asked: list[float] = []

    def evaluate(points):
        asked.extend(points)
        return [p if p <= 1.3 else None for p in points]  # feasible up to 1.3

    full = bisection(evaluate, 0.5, 1.0, 1e-3, 0.5, workers=2)
    assert 1.3 - 1e-3 <= full <= 1.3
    asked.clear()
    early = bisection(evaluate, 0.5, 1.0, 1e-3, 0.5, workers=1, stop=lambda: len(asked) >= 3)
    assert len(asked) == 3 and early == max(p for p in asked if p <= 1.3)  # best point found before the stop
    assert bisection(evaluate, 0.5, 1.0, 1e-3, 0.5, stop=lambda: True) == 0.5  # nothing asked once stopped
    asked.clear()
    seen: list[float] = []
    seeded = bisection(evaluate, 0.5, 1.0, 1e-3, 0.5, workers=2, known={1.5: None},
                       report=lambda a, ok: seen.append(a))
    assert seeded == full and 1.5 not in asked and seen[0] == 1.5  # a known answer is reported, never asked


def test_bisection_with_a_resolution_stops_within_its_fraction_of_the_gain():
    from nnsos.analysis.line_search import bisection

    asked: list[float] = []

    def evaluate(points, limit=1.3):
        asked.extend(points)
        return [p if p <= limit else None for p in points]

    coarse = bisection(evaluate, 0.5, 1.0, 1e-3, 0.5, resolution=0.125)
    assert 1.3 - 0.125 * (1.3 - 0.5) <= coarse <= 1.3  # within 1/8 of the gain found
    n_coarse = len(asked)
    asked.clear()
    fine = bisection(evaluate, 0.5, 1.0, 1e-3, 0.5)
    assert 1.3 - 1e-3 * 1.3 <= fine <= 1.3 and len(asked) > n_coarse + 3
    asked.clear()
    # no gain above the start: the search resolves to rel_tol, as Algorithm 1's convergence test needs
    none = bisection(lambda pts: evaluate(pts, limit=0.5), 0.5, 1.0, 1e-3, "start", resolution=0.125)
    assert none == "start" and min(asked) - 0.5 <= 1e-3 * 0.5
    asked.clear()
    # resolution 1 (Algorithm 1's backtracking): the first feasible level of 0.5 + 1, 0.5 + 1/2, ...
    assert bisection(evaluate, 0.5, 1.0, 1e-3, 0.5, resolution=1.0) == 1.0 and asked == [1.5, 1.0]


def test_pair_products_family_stays_sound():
    from dataclasses import replace as dc_replace

    from nnsos.analysis.sequential_sdp import FAMILIES

    families = {"families": FAMILIES + ("g_pairs",), "workers": 1, "max_iter": 3}
    ce = get_example("counterexample")
    assert run_method(dc_replace(ce, settings=ce.settings.updated(sequential=families)), "sequential").verdict == "not_certified"
    prob = get_example("sat_lqr")
    res = run_method(dc_replace(prob, settings=prob.settings.updated(sequential=families)), "sequential")
    assert res.verdict == "LAS", res.reason
    import re

    assert any(re.fullmatch(r"sigma_g\d+g\d+", b.name) for b in res.proofs[0].program.blocks)  # pair multipliers
    sets = build_loop_sets(prob.loop)
    pts = np.random.default_rng(5).uniform(prob.box[0], prob.box[1], size=(100_000, 2))
    inside = pts[_inside(res, sets, pts)][:5_000]
    assert np.all(converged(prob.loop, inside))
