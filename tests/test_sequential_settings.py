"""Algorithm 1: its initial ellipse (``initial_P``), pruning of pair multipliers (``pairs_keep``) and its loop."""
from __future__ import annotations

import re
from dataclasses import replace as dc_replace

import numpy as np
import pytest

from nnsos.analysis.initial import initial_sigma_q, inscribed_lyapunov_P
from nnsos.analysis.sequential_sdp import FAMILIES, SDPShape, build_problem_a
from nnsos.errors import InputError
from nnsos.examples import get_example
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.problem import run_method

SQUARE = np.array([[1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], [0.0, 1.0, 1.0], [0.0, -1.0, 1.0]])  # |x_i| <= 1


def _inside(p: np.ndarray, halfspaces: np.ndarray) -> bool:
    """The ellipse ``x^T P x <= 1`` lies in every half-space: ``a^T P^{-1} a <= b^2``."""
    x = np.linalg.inv(p)
    return bool(np.all(np.einsum("ij,jk,ik->i", halfspaces[:, :2], x, halfspaces[:, :2]) <= halfspaces[:, 2] ** 2 + 1e-9))


def test_inscribed_ellipse_of_a_square_is_the_disc_when_dynamics_allow_it():
    p = inscribed_lyapunov_P(0.5 * np.eye(2), SQUARE)  # every P is a Lyapunov matrix of 0.5 I
    assert np.allclose(p, np.eye(2), atol=1e-3)


def test_inscribed_ellipse_obeys_the_lyapunov_inequality():
    a = np.array([[0.5, 1.0], [0.0, 0.5]])
    assert np.linalg.eigvalsh(np.eye(2) - a.T @ a)[0] < 0  # the disc is not invariant for x+ = A x
    p = inscribed_lyapunov_P(a, SQUARE)
    assert np.linalg.eigvalsh(p - a.T @ p @ a)[0] > 0 and _inside(p, SQUARE)
    # at least as large as the paper's choice (P - A^T P A = I) scaled to fit the square
    import scipy.linalg as la

    p_id = la.solve_discrete_lyapunov(a.T, np.eye(2))
    p_id = p_id * max(float(h[:2] @ np.linalg.inv(p_id) @ h[:2]) for h in SQUARE)
    assert _inside(p_id, SQUARE) and np.linalg.det(p) < np.linalg.det(p_id) * 0.99
    with pytest.raises(InputError, match="origin inside"):
        inscribed_lyapunov_P(a, SQUARE * np.array([1.0, 1.0, -1.0]))


def test_initial_P_must_meet_the_ensure_clause():
    prob = get_example("sat_lqr")
    sets = build_loop_sets(prob.loop)
    a = sets.loop.linearization()
    bad = np.diag([1.0, 1e-4])
    assert np.linalg.eigvalsh(bad - a.T @ bad @ a)[0] < 0
    with pytest.raises(InputError, match=r"initial_P must be a symmetric 2x2 matrix with P - A_lin\^T P A_lin"):
        initial_sigma_q(sets, bad)
    with pytest.raises(InputError, match="initial_P must be a symmetric 2x2"):
        initial_sigma_q(sets, np.eye(3))
    with pytest.raises(InputError, match="initial_P"):
        run_method(dc_replace(prob, settings=prob.settings.updated(sequential={"initial_P": bad})), "sequential")


def test_initial_P_starts_algorithm_1_from_that_ellipse():
    prob = get_example("sat_lqr")
    sets = build_loop_sets(prob.loop)
    p0 = inscribed_lyapunov_P(sets.loop.linearization(), SQUARE)
    sq, _ = initial_sigma_q(sets, p0)
    assert np.allclose([sq.coefficient(e + [0] * (sets.nz - 2)) for e in ([2, 0], [1, 1], [0, 2])],
                       [p0[0, 0], 2 * p0[0, 1], p0[1, 1]])
    res = run_method(dc_replace(prob, settings=prob.settings.updated(sequential={"initial_P": p0, "max_iter": 3})),
                     "sequential")
    assert res.verdict == "LAS", res.reason
    assert res.extra["sequential"]["regions_shrunk_points"] == 0 and res.checks["simulation_violations"] == 0


def _sat_lqr_relu_pair():
    """The ``sat_lqr`` loop with its saturation as two ReLU neurons (4 linear inequalities, 6 pair products)."""
    from nnsos.examples.saturated import lqr_gain
    from nnsos.models.builders import feedforward_loop
    from nnsos.models.networks import FeedForward, Layer
    from nnsos.poly.polynomial import Polynomial

    x1, x2, u = Polynomial.variables(3)
    net = FeedForward([Layer.build("k", lqr_gain(), np.zeros(1), "identity")])
    loop = feedforward_loop([x1 + x2 * 0.1, x2 * 1.05 + u * 0.1], net, ["x1", "x2"], saturation=(-1.0, 1.0),
                            saturation_form="relu_pair")
    return dc_replace(get_example("sat_lqr"), loop=loop)


def test_pair_pruning_keeps_the_largest_multipliers_and_stays_sound():
    prob = _sat_lqr_relu_pair()
    sets = build_loop_sets(prob.loop)
    sq, _ = initial_sigma_q(sets)
    fam = frozenset(FAMILIES + ("g_pairs",))
    full = build_problem_a(sets, 0.1, sq, SDPShape(families=fam))
    assert len(full.pair_blocks) > 2
    some = sorted(full.pair_blocks)[:2]
    part = build_problem_a(sets, 0.1, sq, SDPShape(families=fam), pairs=frozenset(some))
    assert sorted(part.pair_blocks) == some
    names = {b.name for b in part.program.blocks if re.fullmatch(r"(sigma|mu)_g\d+g\d+", b.name)}
    assert names == {f"{k}_g{i}g{j}" for k in ("sigma", "mu") for i, j in some}
    settings = {"families": FAMILIES + ("g_pairs",), "pairs_keep": 1, "max_iter": 3, "workers": 1}
    res = run_method(dc_replace(prob, settings=prob.settings.updated(sequential=settings)), "sequential")
    assert res.verdict == "LAS", res.reason
    kept = [b.name for b in res.proofs[0].program.blocks if re.fullmatch(r"(sigma|mu)_g\d+g\d+", b.name)]
    assert 1 <= len(kept) <= 2, kept  # one product left, in the decrease and/or invariance identity
    ce = get_example("counterexample")
    assert run_method(dc_replace(ce, settings=ce.settings.updated(sequential=settings)), "sequential").verdict == "not_certified"


def test_active_pairs_ranks_by_gram_trace():
    from nnsos.analysis.sequential import SequentialOptions, attempt
    from nnsos.analysis.sequential_specs import ProblemA

    prob = _sat_lqr_relu_pair()
    sets = build_loop_sets(prob.loop)
    sq, _ = initial_sigma_q(sets)
    opts = SequentialOptions(families=FAMILIES + ("g_pairs",))
    step, key, _ = attempt(sets, opts, "clarabel", {}, ProblemA(sq), 0.1)
    assert step is not None, key
    blocks = step.sdp.program.blocks
    trace = {ij: max(float(np.trace(blocks[k].gram(step.point))) for k in ids)
             for ij, ids in step.sdp.pair_blocks.items()}
    top = sorted(trace, key=trace.__getitem__, reverse=True)[:3]
    assert step.active_pairs(3) == frozenset(top)
    assert step.active_pairs(None) is None



class _Step:
    """Stand-in for a certified step: only what Algorithm 1's loop reads."""

    def __init__(self, problem: str, alpha: float, sigma: str) -> None:
        from types import SimpleNamespace

        self.problem, self.alpha, self._sigma = problem, alpha, sigma
        self.sdp = SimpleNamespace(m_V=None, m_Q=None, m_box=[], program=SimpleNamespace(sizes=dict))

    def sigma_q(self) -> str:
        return self._sigma

    def value(self, expr):
        return expr

    def frozen(self, expr):
        return expr

    def active_pairs(self, keep):
        return None


def _oracle_run(line_search: str = "paper"):
    """Algorithm 1's loop on an oracle: A is feasible up to 1 for the initial ``sigma_q`` and up to 1.5 for B's,
    B up to 1.5, so iteration 2's A finds no level above alpha^B_1 (with the paper's line searches)."""
    from nnsos.analysis.line_search import Evaluator
    from nnsos.analysis.sequential import SequentialOptions, Trace, iterate, Runner

    asked: list[tuple[str, list[float]]] = []

    class Oracle(Runner):
        def prepare(self, spec):  # an oracle builds no program
            return spec

        def many(self, spec, alphas):
            kind = spec.kind
            asked.append((kind, list(alphas)))
            self.trace.sdps += len(alphas)
            limit = 1.0 if kind == "A" and spec.sigma_q == "x'Px" else 1.5
            return [_Step(kind, a, spec.sigma_q if kind == "A" else "B") if a <= limit else None for a in alphas]

    opts = SequentialOptions(workers=1, line_search=line_search)
    trace = Trace()
    run = Oracle(None, opts, "none", {}, trace, Evaluator(1), lambda s: None)
    best, trace, msg = iterate(run, "x'Px", opts, trace, lambda s: None)
    return best, trace, msg, asked


def test_alpha0_check_runs_beside_the_first_line_search_point():
    _, _, _, asked = _oracle_run()
    assert asked[0] == ("A", [0.1, 1.1])  # the ENSURE check at alpha_0 and alpha_0 + Delta in one call
    assert sum(1.1 in pts for kind, pts in asked if kind == "A") == 1  # the search does not ask 1.1 again


def test_algorithm_1_stops_when_problem_a_cannot_raise_the_level():
    best, trace, msg, asked = _oracle_run()
    last_b = max(i for i, (kind, _) in enumerate(asked) if kind == "B")
    assert all(kind == "A" and min(pts) > 1.5 for kind, pts in asked[last_b + 1:])  # iteration 2: A only, above 1.5
    assert best.problem == "B" and 1.5 * (1 - 1e-3) <= best.alpha <= 1.5
    recs = trace.iterations
    assert [r["iteration"] for r in recs] == [1, 2] and msg.startswith("2 iterations")
    assert recs[1]["alpha_A"] == recs[0]["alpha_B"] == best.alpha and recs[1]["alpha_B"] is None
    assert "B skipped" in recs[1]["note"]


def _contracting_run(line_search: str):
    """Algorithm 1 on an oracle that gains slowly, as on real networks: each problem is feasible up to half-way
    from its start (A: the level its ``sigma_q`` came from; B: A's level) to 2, so the levels converge to 2."""
    from nnsos.analysis.line_search import Evaluator
    from nnsos.analysis.sequential import SequentialOptions, Trace, iterate, Runner

    class Oracle(Runner):
        def prepare(self, spec):  # an oracle builds no program
            return spec

        def many(self, spec, alphas):
            self.trace.sdps += len(alphas)
            start = spec.sigma_q if spec.kind == "A" else spec.previous.alpha
            limit = start + 0.5 * (2.0 - start)
            return [(_Step("A", a, spec.sigma_q) if spec.kind == "A" else _Step("B", a, a)) if a <= limit else None
                    for a in alphas]

    opts = SequentialOptions(workers=1, line_search=line_search, max_iter=50)
    trace = Trace()
    run = Oracle(None, opts, "none", {}, trace, Evaluator(1), lambda s: None)
    best, trace, _ = iterate(run, 0.1, opts, trace, lambda s: None)
    return best, trace


def test_adaptive_line_searches_need_fewer_sdps_and_end_at_the_same_level():
    paper, paper_trace = _contracting_run("paper")
    best, trace = _contracting_run("adaptive")
    # each search takes the first feasible level of its halving and the next iteration resumes from there; the test
    # (alpha^B changing by less than rel_tol) still ends both within a few rel_tol of the limit 2
    assert 2.0 * (1 - 5e-3) <= paper.alpha <= 2.0 and 2.0 * (1 - 5e-3) <= best.alpha <= 2.0
    assert trace.sdps < 0.5 * paper_trace.sdps  # measured 35 against 116
